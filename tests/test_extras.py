"""The optional extras: a command whose extra is missing says which, and how to install it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from emulator.cli import main
from protocol.extras import EXTRAS, MissingExtraError, require

ROOT = Path(__file__).resolve().parents[1]


def test_an_installed_module_is_returned() -> None:
    assert require("numpy", "view").__name__ == "numpy"


def test_a_missing_module_names_its_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "gtsam", None)  # import gtsam now raises ImportError
    with pytest.raises(MissingExtraError) as info:
        require("gtsam", "coop")
    text = str(info.value)
    assert "the factor-graph smoother (coop_smoother) needs gtsam, which is not installed" in text
    assert "pip install 'telemetric-sitl[coop]'" in text


@pytest.mark.parametrize("extra", sorted(EXTRAS))
def test_every_extra_is_declared_in_pyproject(extra: str) -> None:
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert extra in declared["optional-dependencies"]


def test_the_demo_lock_holds_no_extra() -> None:
    """make demo installs requirements.lock alone: none of the extras' packages."""
    lock = (ROOT / "requirements.lock").read_text().lower()
    pinned = {ln.split("==")[0].strip() for ln in lock.splitlines() if "==" in ln}
    heavy = {"rerun-sdk", "gtsam", "dask", "distributed", "pyarrow", "mavproxy", "playwright"}
    assert not pinned & heavy
    extras = (ROOT / "requirements-extras.lock").read_text().lower()
    assert "\nvtk==" not in extras and "\nopencv-python==" not in extras


def test_campaign_without_dask_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    grid = ROOT / "docs" / "examples" / "campaign.toml"
    assert main(["campaign", str(grid), "--out", str(tmp_path / "c"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "tsitl: error: `tsitl campaign`" in err and "telemetric-sitl[campaign]" in err
