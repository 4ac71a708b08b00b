"""The reference digests: the shipped file, its loader's errors and `tsitl verify`'s verdicts."""

from __future__ import annotations

from pathlib import Path

import pytest

from emulator.cli import main
from emulator.modes import verify
from emulator.plan.scenario import shipped_scenarios
from emulator.truth.config import ConfigError


def test_the_file_covers_every_shipped_scenario_and_the_whole_paper_flight() -> None:
    refs = verify.load_references()
    quick = {r.scenario for r in refs if r.duration_s == verify.QUICK_DURATION_S}
    assert quick == set(shipped_scenarios())
    assert [r.scenario for r in refs if r.duration_s is None] == ["paper.toml"]
    assert len({r.digest for r in refs}) == len(refs)  # no entry copied from another
    text = verify.REFERENCE_FILE.read_text()
    for r in refs:  # the file says how each digest is made
        assert f'command = "{r.command}"' in text


def _file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "refs.toml"
    path.write_text(body)
    return path


@pytest.mark.parametrize(
    ("body", "names"),
    [
        ("", "run"),
        ('[[run]]\nscenario = "nope.toml"\ndigest = "' + "0" * 64 + '"\n', "run[0].scenario"),
        ('[[run]]\nscenario = "paper.toml"\ndigest = "abc"\n', "run[0].digest"),
        (
            '[[run]]\nscenario = "paper.toml"\nduration_s = "long"\ndigest = "' + "0" * 64 + '"\n',
            "run[0].duration_s",
        ),
    ],
)
def test_a_malformed_reference_names_its_field(tmp_path: Path, body: str, names: str) -> None:
    with pytest.raises(ConfigError) as exc:
        verify.load_references(_file(tmp_path, body))
    assert names in str(exc.value)


@pytest.mark.slow
def test_verify_says_match_and_differ_with_both_values(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    right = verify.digest_of("paper.toml", 2.0)
    assert right == verify.digest_of("paper.toml", 2.0)  # a re-run: the same bits
    wrong = "f" * 64
    good = _file(
        tmp_path, f'[[run]]\nscenario = "paper.toml"\nduration_s = 2\ndigest = "{right}"\n'
    )
    assert main(["verify", "--file", str(good), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "MATCH  paper.toml 2 s" in out and right[:16] in out and "all 1 MATCH" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace(right, wrong))
    assert main(["verify", "--file", str(bad), "--workers", "1"]) == 1
    out = capsys.readouterr().out
    assert "DIFFER paper.toml 2 s" in out
    assert f"reference {wrong[:16]}, this machine {right[:16]}" in out


def test_version_names_the_numerical_stack(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in ("python", "numpy", "scipy", "pymavlink", "pymap3d", "blas"):
        assert any(line.split()[0] == name for line in out.splitlines()), out
