"""The package installs as a wheel (not editable) and runs from an empty directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def test_the_wheel_installs_and_flies_from_an_empty_directory(tmp_path: Path) -> None:
    wheels, site, empty = tmp_path / "wheels", tmp_path / "site", tmp_path / "empty"
    empty.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(ROOT)], check=True)
    [wheel] = wheels.glob("telemetric_sitl-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    # the wheel's own modules first on the path (its dependencies come from this venv)
    env = {**os.environ, "PYTHONPATH": str(site), "TSITL_CACHE_DIR": str(tmp_path / "cache")}
    where = subprocess.run(
        [sys.executable, "-c", "import emulator, emulator.plan.scenario as s; "
         "print(emulator.__file__); print(s.DEFAULT_SCENARIO)"],
        cwd=empty, env=env, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert all(line.startswith(str(site)) for line in where), where
    run = subprocess.run(
        [sys.executable, "-m", "emulator.cli", "simulate", "--duration", "10"],
        cwd=empty, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "summary: frames 100, fixes 100, lost_slots 0, availability 100.0%" in run.stdout
    assert (empty / "runs" / "latest" / "summary.json").exists()
