"""The command line's manners: suggestions, defaults in --help, Ctrl-C twice, the table."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from emulator.cli import main
from tests.conftest import free_base_port


def _error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    return capsys.readouterr().err


def test_a_misspelled_subcommand_gets_the_nearest(capsys: pytest.CaptureFixture[str]) -> None:
    assert "(did you mean up?)" in _error(["upp"], capsys)
    assert "(did you mean simulate?)" in _error(["simulte"], capsys)
    assert "did you mean" not in _error(["xyzzy"], capsys)


def test_a_misspelled_flag_gets_its_subcommands_nearest(
    capsys: pytest.CaptureFixture[str],
) -> None:
    err = _error(["up", "--speedpu", "3"], capsys)
    assert err.startswith("usage: tsitl up") and "(did you mean --speedup?)" in err
    assert "(did you mean --processes?)" in _error(["simulate", "--procesess", "2"], capsys)
    assert "(did you mean --quick?)" in _error(["verify", "--quik"], capsys)
    # a choice of a flag too
    assert "(did you mean white?)" in _error(["simulate", "--model", "whit"], capsys)


def test_help_shows_each_default(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["up", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "sim seconds per wall second (default: 1.0)" in out
    assert "show the live table (default: on)" in out
    assert "(default: 0)" in out  # --view-port: a free one
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "Monte Carlo draws per k (default: 20)" in out  # said once, not twice
    assert "(default: 20) (default" not in out


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_ctrl_c_twice_stops_cleanly_and_writes_one_summary(tmp_path: Path) -> None:
    """Ctrl-C in a terminal goes to the whole process group, as here, twice."""
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--duration", "60", "--speedup", "1"]
    cmd += ["--run-dir", str(run_dir), "--base-port", str(free_base_port())]
    up = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    assert up.stdout is not None
    lines = []
    for line in up.stdout:  # until the flight has begun
        lines.append(line)
        if "processes ready" in line:
            break
    time.sleep(2.0)
    os.killpg(up.pid, signal.SIGINT)
    time.sleep(0.2)
    os.killpg(up.pid, signal.SIGINT)
    out = "".join(lines) + up.stdout.read()
    assert up.wait(timeout=60) == 128 + signal.SIGINT
    assert "Traceback" not in out and "Broken pipe" not in out, out
    assert out.count("summary: frames") == 1 and "incomplete:" in out
    for log in (run_dir / "logs").glob("*.log"):
        text = log.read_text()
        assert "Traceback" not in text and "BrokenPipe" not in text, (log, text)
    assert (run_dir / "summary.json").exists()


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_the_final_table_fits_without_a_terminal(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--duration", "2", "--lockstep"]
    cmd += ["--run-dir", str(tmp_path / "run"), "--base-port", str(free_base_port())]
    out = subprocess.run(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=150, check=True
    ).stdout
    assert "availability" in out and "…" not in out  # no column cut
    assert "┘\n" in out and "┘summary" not in out  # the table's last line ends


def test_a_long_paced_run_says_how_to_shorten_it() -> None:
    from emulator.processes.up import _pace

    # the whole paper flight at speedup 1: 19 minutes, and the way out is named
    assert _pace(1.0, 1125.0) == (
        "at speedup 1 (~1125 s after start-up, 19 min: --lockstep or --duration S for less)"
    )
    assert _pace(25.0, 1125.0) == "at speedup 25 (~45 s after start-up)"


def test_the_demo_says_its_reference_verdict_for_the_shipped_flight_only() -> None:
    """`tsitl demo`'s --scenario defaults to the shipped paper flight, named or not: its
    digest is compared with the reference; another scenario's is not."""
    from emulator.cli.demo import flies_the_reference
    from emulator.cli.options import DemoOptions
    from emulator.plan.scenario import DEFAULT_SCENARIO

    assert flies_the_reference(DemoOptions().scenario) and flies_the_reference(None)
    assert flies_the_reference(DEFAULT_SCENARIO.parent / "." / DEFAULT_SCENARIO.name)
    assert not flies_the_reference(DEFAULT_SCENARIO.with_name("two-way-ekf.toml"))
