"""`tsitl up --mavproxy`: MAVProxy started the way sim_vehicle.py does, the dialect
loaded from the project's generated file (nothing installed into MAVProxy's place)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from emulator.processes.mavproxy import BOOT, MavProxyLaunch, _interpreter, find_mavproxy
from ground.core.tlog import read_tlog
from protocol.codec import Decoder
from protocol.dialect import dialect_module_path, load_dialect
from protocol.events import FixReport, Heartbeat
from tests.conftest import free_base_port, gcs_port


def test_the_command_is_mavproxys_own_under_its_own_python(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    script = tmp_path / "mavproxy.py"
    script.write_text(f"#!{sys.executable}\nprint('hello')\n")
    plan = MavProxyLaunch(script, ("127.0.0.1", 14550), tmp_path, key_hex="ab" * 32, console=True)
    cmd = plan.command()
    assert cmd[:4] == [sys.executable, str(BOOT), str(dialect_module_path()), str(script)]
    assert cmd[cmd.index("--master") + 1] == "udpin:127.0.0.1:14550"
    assert cmd[cmd.index("--logfile") + 1] == str(tmp_path / "mavproxy.tlog")
    assert f"signing key {'ab' * 32}" in cmd[cmd.index("--cmd") + 1]
    assert "--console" in cmd and "--map" not in cmd
    # a relative run directory: MAVProxy runs inside it and would nest a relative path
    monkeypatch.chdir(tmp_path)
    relative = MavProxyLaunch(script, ("127.0.0.1", 14550), Path("runs/x")).command()
    assert relative[relative.index("--logfile") + 1] == str(tmp_path / "runs/x/mavproxy.tlog")
    assert relative[relative.index("--state-basedir") + 1] == str(tmp_path / "runs/x/mavproxy")
    env_script = tmp_path / "env.py"
    env_script.write_text("#!/usr/bin/env python3\n")
    assert Path(_interpreter(env_script)).name.startswith("python3")


@pytest.mark.slow
def test_the_boot_gives_mavproxy_the_dialect_from_the_file(tmp_path: Path) -> None:
    """A stand-in for MAVProxy's script asks pymavlink for the dialect by name, as
    MAVProxy's --dialect does: it gets the project's generated module."""
    fake = tmp_path / "mavproxy.py"
    fake.write_text(
        "import sys\n"
        "from pymavlink import mavutil\n"
        "mavutil.set_dialect('telemetric')\n"
        "print('FILE', mavutil.mavlink.__file__)\n"
        "print('ARGS', sys.argv[1:])\n"
        "print('FIX', mavutil.mavlink.MAVLINK_MSG_ID_TELEMETRIC_FIX)\n"
    )
    out = subprocess.run(
        [sys.executable, str(BOOT), str(dialect_module_path()), str(fake), "--x", "1"],
        capture_output=True, text=True, timeout=120, check=True,
    ).stdout  # fmt: skip
    assert f"FILE {dialect_module_path()}" in out
    assert "ARGS ['--x', '1']" in out
    assert f"FIX {load_dialect().MAVLINK_MSG_ID_TELEMETRIC_FIX}" in out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_up_with_mavproxy_sees_every_vehicle_and_records_the_fixes(tmp_path: Path) -> None:
    if find_mavproxy() is None:
        pytest.skip("MAVProxy is not installed (the test extra)")
    base = free_base_port()
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--mavproxy", "--duration", "8"]
    cmd += ["--speedup", "2", "--run-dir", str(run_dir), "--base-port", str(base)]
    cmd += ["--out", f"127.0.0.1:{gcs_port(base)}"]
    # MAVProxy reads its console from stdin: a pipe kept open, as a terminal would be
    up = subprocess.Popen(
        cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    assert up.stdout is not None and up.stdin is not None
    try:
        out = up.stdout.read()  # to the end of the run (stdin stays open meanwhile)
        assert up.wait(timeout=240) == 0, out
    finally:
        up.stdin.close()
        if up.poll() is None:
            up.kill()
    assert "with the telemetric dialect from" in out and str(dialect_module_path()) in out
    for sysid in (1, 2, 3, 4, 5):
        assert f"Detected vehicle {sysid}:1" in out, out
    assert "Setup signing key" in out  # the run is signed: MAVProxy has its key
    decoder = Decoder(load_dialect())
    events = [ev for _, raw in read_tlog(run_dir / "mavproxy.tlog") for ev in decoder.decode(raw)]
    # the five UAVs, and MAVProxy itself (its own heartbeat, system 255)
    assert {ev.sysid for ev in events if isinstance(ev, Heartbeat)} == {1, 2, 3, 4, 5, 255}
    assert sum(isinstance(ev, FixReport) for ev in events) >= 50
