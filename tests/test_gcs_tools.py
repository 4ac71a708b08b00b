"""Real third-party ground stations over UDP: MAVProxy and MAVSDK see what a user would."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from emulator.cli import main
from tests.conftest import free_base_port, free_udp_port, gcs_port
from tests.mavproxy_driver import MavProxy

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

SIM_JAM_LOSS = 0.25


def summary(run_dir: Path) -> dict[str, Any]:
    return dict(json.loads((run_dir / "summary.json").read_text()))


class Listener:
    """pymavlink's mavutil on a GCS output, read all along by a thread (a socket left
    unread fills and drops what comes next), keeping the PARAM_VALUEs."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
        self.params: list[tuple[int, str, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() == "PARAM_VALUE":
                self.params.append((msg.get_srcSystem(), msg.param_id, float(msg.param_value)))

    def wait_param(self, sysid: int, name: str, value: float, timeout: float) -> None:
        """Until PARAM_VALUE ``name`` = ``value`` has come from ``sysid``."""
        deadline = time.time() + timeout
        while (sysid, name, value) not in self.params:
            if time.time() > deadline:
                raise AssertionError(f"no PARAM_VALUE {name} = {value} from {sysid} in {timeout} s")
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.conn.close()


def test_mavproxy_sees_five_healthy_vehicles_and_records_a_replayable_flight(
    tmp_path: Path,
) -> None:
    """MAVProxy on one GCS output, pymavlink's mavutil on a second (``--out`` twice):
    MAVProxy detects vehicles 1-5 in mode AUTO with no fence alarm, fetches sysid 3's
    parameters through PARAM_REQUEST_LIST after the FTP NAK, sets SIM_JAM_LOSS (the
    answer reaches both outputs), counts no lost packet, and its own tlog, recorded with
    --forward-ranging, replays to the digest of the run's flight.tlog."""
    base = free_base_port()
    second = free_udp_port()
    listener = Listener(second)
    mp = MavProxy(gcs_port(base), tmp_path, logfile=tmp_path / "mavproxy.tlog")
    # its link and its log open before the run starts (seconds, on a busy machine): its
    # recording must hold the run's first frame too
    mp.expect(r"Telemetry log:", timeout=60.0)
    run_dir = tmp_path / "run"
    argv = ["up", "--run-dir", str(run_dir), "--base-port", str(base), "--no-progress"]
    argv += ["--out", f"127.0.0.1:{gcs_port(base)}", "--out", f"127.0.0.1:{second}"]
    argv += ["--forward-ranging", "--duration", "30", "--speedup", "1"]
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(main(argv)), daemon=True)
    thread.start()
    try:
        mp.wait_for_vehicles({1, 2, 3, 4, 5}, timeout=60.0)
        # the run is signed by default: MAVProxy gets its passphrase to steer it
        mp.send("module load signing")
        mp.send(f"signing key {(run_dir / 'signing.key').read_text().strip()}")
        mp.expect(r"Setup signing key", timeout=10.0)
        mp.send("vehicle 3")
        mp.expect(r"Set vehicle 3", timeout=10.0)
        # MAVProxy fetches by itself on selecting a vehicle, and pymavlink sends one
        # PARAM_REQUEST_LIST a link in 2 s at most: a fetch sooner waits for a retry
        time.sleep(4.0)
        sent = mp.send("param fetch")
        got, _ = mp.expect(r"Received 5 parameters", timeout=15.0, after=sent)
        fetch_s = got - sent
        assert mp.seen(r"Requested parameter list")  # the FTP NAK came at once: the list
        mp.send(f"param set SIM_JAM_LOSS {SIM_JAM_LOSS}")
        listener.wait_param(3, "SIM_JAM_LOSS", SIM_JAM_LOSS, 10.0)  # on the second output
        time.sleep(1.0)
        mp.send("param set SIM_JAM_LOSS 0")
        listener.wait_param(3, "SIM_JAM_LOSS", 0.0, 10.0)
        time.sleep(2.0)
        packets, lost, loss = mp.link()
        print(f"MAVProxy: param fetch {fetch_s * 1000:.0f} ms, {packets} packets, {loss}% loss")
        assert packets > 200 and lost == 0 and loss == 0.0  # ~60 a second
        assert mp.seen(r"Mode AUTO") and not mp.seen(r"fence breach")
        thread.join(timeout=120.0)
    finally:
        mp.close()
        listener.close()
    assert result == [0]
    assert listener.conn.mav_loss == 0 and listener.conn.mav_count > 1000
    kinds = [(w["kind"], w["sysids"]) for w in summary(run_dir)["fault_windows"]]
    assert (f"runtime SIM_JAM_LOSS {SIM_JAM_LOSS:g}", [3]) in kinds
    assert_replays_alike(run_dir, tmp_path / "mavproxy.tlog", tmp_path, frames=300)


def assert_replays_alike(run_dir: Path, tlog: Path, tmp_path: Path, frames: int) -> None:
    """A GCS's recording of the run and the ground's own replay to one digest."""
    assert main(["replay", str(run_dir), "--run-dir", str(tmp_path / "own")]) == 0
    theirs = ["replay", str(run_dir), "--tlog", str(tlog), "--run-dir", str(tmp_path / "theirs")]
    assert main(theirs) == 0
    got, own = summary(tmp_path / "theirs"), summary(tmp_path / "own")
    assert got["frames"] == own["frames"] == frames
    assert got["digest"] == own["digest"]


@contextmanager
def flying_with_mavsdk(
    run_dir: Path, duration: str, speedup: str, *more: str
) -> Iterator[dict[int, Any]]:
    """A run with MAVSDK (its own C++ core) as the GCS: its systems by sysid once it has
    found all five; the run must end with exit 0. MAVSDK-Python has no signing API: in
    the default signed run it reads, and its commands are DENIED."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    base = free_base_port()
    argv = ["up", "--run-dir", str(run_dir), "--base-port", str(base), "--no-progress"]
    argv += ["--out", f"127.0.0.1:{gcs_port(base)}", "--duration", duration, "--speedup", speedup]
    argv += list(more)
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(main(argv)), daemon=True)
    gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert int(gcs.add_any_connection(f"udpin://127.0.0.1:{gcs_port(base)}")) == 0  # SUCCESS
    thread.start()
    try:
        deadline = time.time() + 60.0
        while time.time() < deadline and len(gcs.get_systems() or []) < 5:
            time.sleep(0.2)
        systems = {s.get_system_id(): s for s in gcs.get_systems()}
        assert sorted(systems) == [1, 2, 3, 4, 5]
        yield systems
    finally:
        thread.join(timeout=120.0)
        gcs.destroy()
    assert result == [0]


def test_mavsdk_discovers_five_systems_near_sliac(tmp_path: Path) -> None:
    """MAVSDK, without the key, finds the five systems of a signed run and reads each
    one's position (the paper's start near Sliač at 1850 m); its command is DENIED."""
    from mavsdk.plugins.failure import (
        Failure,
        FailureError,
        FailureResult,
        FailureType,
        FailureUnit,
    )
    from mavsdk.plugins.telemetry import Telemetry

    with flying_with_mavsdk(tmp_path / "run", "20", "1") as systems:
        telemetry = {sysid: Telemetry(system) for sysid, system in systems.items()}
        time.sleep(2.0)  # the plugins keep what comes from now: a few GLOBAL_POSITION_INT
        positions = {sysid: t.position() for sysid, t in telemetry.items()}
        with pytest.raises(FailureError) as denied:
            Failure(systems[3]).inject(FailureUnit.SYSTEM_MAVLINK_SIGNAL, FailureType.OFF, 0)
        assert denied.value.result == FailureResult.DENIED
    for sysid, p in positions.items():
        assert 48.5 < p.latitude_deg < 48.75 and 19.0 < p.longitude_deg < 20.0, sysid
        assert p.absolute_altitude_m == pytest.approx(1850.0, abs=60.0), sysid


def test_mavsdk_injects_and_clears_a_link_failure(tmp_path: Path) -> None:
    """MAVSDK's Failure plugin silences member 3's link and clears it in an unsigned run
    (--no-signing: MAVSDK-Python cannot sign); MAVSDK keeps the OFF member connected."""
    from mavsdk.plugins.failure import Failure, FailureType, FailureUnit

    with flying_with_mavsdk(tmp_path / "run", "30", "2", "--no-signing") as systems:
        member = systems[3]
        failure = Failure(member)
        failure.inject(FailureUnit.SYSTEM_MAVLINK_SIGNAL, FailureType.OFF, 0)  # raises if not
        time.sleep(4.0)  # longer than MAVSDK's heartbeat timeout
        assert member.is_connected()  # the telemetry link stayed up
        failure.inject(FailureUnit.SYSTEM_MAVLINK_SIGNAL, FailureType.OK, 0)
    [window] = [
        w for w in summary(tmp_path / "run")["fault_windows"] if w["kind"] == "runtime link off"
    ]
    assert window["sysids"] == [3] and 3.5 < window["end_s"] - window["start_s"] < 20.0
