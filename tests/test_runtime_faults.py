"""Runtime faults over MAVLink with a real mavutil client, through the ground's GCS link."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from emulator.cli import main
from protocol.signing import load_key
from tests.conftest import free_base_port, gcs_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def wait_for(conn: Any, kind: str, sysid: int, timeout: float = 10.0, **match: Any) -> Any:
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is None or msg.get_srcSystem() != sysid:
            continue
        if all(getattr(msg, k) == v for k, v in match.items()):
            return msg
    raise AssertionError(f"no {kind} {match} from sysid {sysid} within {timeout} s")


def test_runtime_faults_with_mavutil(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: PLR0915 - one end-to-end run, step by step
    from pymavlink import mavutil

    base = free_base_port()
    gcs = gcs_port(base)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255)
    result: list[int] = []
    run_dir = tmp_path / "rt"

    def run() -> None:
        argv = ["up", "--run-dir", str(run_dir), "--base-port", str(base), "--no-progress"]
        argv += ["--gcs", f"127.0.0.1:{gcs}", "--duration", "60", "--speedup", "3"]
        result.append(main(argv))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        wait_for(conn, "HEARTBEAT", 3, timeout=60.0)  # the run is live and the ground forwards
        # signed by default: a GCS steers it with the run's key (README, "Signing")
        key = run_dir / "signing.key"
        conn.setup_signing(load_key(key), sign_outgoing=True)
        mav = conn.mav
        mav.param_request_list_send(3, 1)
        names = set()
        deadline = time.time() + 10.0
        while len(names) < 5 and time.time() < deadline:
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == 3:
                names.add(msg.param_id)
        assert names == {
            "SIM_CLK_PPM",
            "SIM_CLK_STEP",
            "SIM_JAM_LOSS",
            "SIM_JAM_NOISE",
            "SIM_NAV_K",
        }
        # jam member 3's link completely: its beacons stop reaching the leader
        mav.param_set_send(3, 1, b"SIM_JAM_LOSS", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(conn, "PARAM_VALUE", 3, param_id="SIM_JAM_LOSS").param_value == 1.0
        # a negative probability is refused: the old value comes back
        mav.param_set_send(3, 1, b"SIM_JAM_LOSS", -0.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(conn, "PARAM_VALUE", 3, param_id="SIM_JAM_LOSS").param_value == 1.0
        # an unknown failure unit, and an unsupported failure type: denied
        mav.command_long_send(3, 1, 420, 0, 999, 1, 0, 0, 0, 0, 0)
        assert wait_for(conn, "COMMAND_ACK", 3).result == mavutil.mavlink.MAV_RESULT_DENIED
        mav.command_long_send(3, 1, 420, 0, 105, 2, 0, 0, 0, 0, 0)  # STUCK
        assert wait_for(conn, "COMMAND_ACK", 3).result == mavutil.mavlink.MAV_RESULT_DENIED
        time.sleep(1.5)
        mav.param_set_send(3, 1, b"SIM_JAM_LOSS", 0.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(conn, "PARAM_VALUE", 3, param_id="SIM_JAM_LOSS").param_value == 0.0
        # FAILURE_TYPE_OFF on member 4, accepted, then OK clears it; six times: every ACK
        # comes, and an OFF member still sends its HEARTBEAT (a GCS keeps it, can clear it)
        for _ in range(6):
            mav.command_long_send(4, 1, 420, 0, 105, 1, 0, 0, 0, 0, 0)
            assert wait_for(conn, "COMMAND_ACK", 4).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            assert wait_for(conn, "HEARTBEAT", 4, timeout=2.0) is not None
            mav.command_long_send(4, 1, 420, 0, 105, 0, 0, 0, 0, 0, 0)
            assert wait_for(conn, "COMMAND_ACK", 4).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        # `tsitl fault`, directly to the leader's port
        assert (
            main(["fault", "--sysid", "1", "--via", "direct", "--base-port", str(base), "params"])
            == 0
        )
        assert "SIM_CLK_PPM = 0" in capsys.readouterr().out
        fault = ["fault", "--sysid", "2", "--base-port", str(base)]
        # without the key: read-only, the command DENIED and the way named
        assert main([*fault, "link", "intermittent"]) == 1
        assert "DENIED (a signed run takes signed commands" in capsys.readouterr().out
        fault += ["--signing-key", str(key)]
        assert main([*fault, "link", "intermittent"]) == 0
        assert "ACCEPTED" in capsys.readouterr().out
        assert main([*fault, "link", "ok"]) == 0
        capsys.readouterr()
        # an out-of-range value: the UAV keeps its own and `tsitl fault` says so, exit 1
        bad = [*fault, "set", "SIM_JAM_LOSS", "-0.5"]
        assert main(bad) == 1
        assert "refused SIM_JAM_LOSS = -0.5 (allowed 0..1)" in capsys.readouterr().out
    finally:
        thread.join(timeout=120.0)
        conn.close()
    assert result == [0]
    summary = json.loads((run_dir / "summary.json").read_text())
    # the jammed and silenced seconds lost frames; the rest flew clean
    assert summary["lost_slots"] > 0
    # the runtime faults routed through the ground are in the summary, in sim time
    runtime = [w for w in summary["fault_windows"] if str(w["index"]).startswith("runtime")]
    kinds = [(w["kind"], w["sysids"]) for w in runtime]
    assert ("runtime SIM_JAM_LOSS 1", [3]) in kinds and kinds.count(("runtime link off", [4])) == 6
    assert all(0.0 <= w["start_s"] <= w["end_s"] <= 60.0 for w in runtime)
    assert 0.5 < summary["availability"] < 1.0
