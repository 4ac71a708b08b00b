"""Every UAV's GNSS in the nodes: a jammed member dead-reckons and says so in its beacon,
a GCS sees the loss, and the shipped gnss-jammed scenario over UDP is the in-memory run."""

from __future__ import annotations

import dataclasses
import itertools
import json
import threading
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.cli import main
from emulator.devices.config import SensorsConfig
from emulator.devices.fault_plan import GnssJammer
from emulator.models.inertial import InertialConfig
from emulator.node import NodeConfig, make_node
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from protocol.codec import Decoder
from protocol.dialect import Dialect
from protocol.events import Beacon, Other, Truth
from protocol.ports import Peers
from tests.conftest import free_base_port, gcs_port

JAMMED = DEFAULT_SCENARIO.parent / "gnss-jammed.toml"
INS = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)


class Gcs:
    """pymavlink's mavutil on a GCS output, read by a thread: which sysid sent what, and
    each one's SYS_STATUS GPS health in order."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=254, dialect="telemetric"
        )
        self.seen: set[tuple[int, str]] = set()
        self.gps_health: dict[int, list[bool]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            sysid, name = msg.get_srcSystem(), msg.get_type()
            self.seen.add((sysid, name))
            if name == "SYS_STATUS":
                ok = bool(msg.onboard_control_sensors_health & 32)
                self.gps_health.setdefault(sysid, []).append(ok)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.conn.close()


def beacons(
    scenario: Scenario, flight: FormationFlight, dialect: Dialect, sysid: int, seconds: float
) -> list[tuple[Beacon, Truth, bool]]:
    """A member's beacons, their truth sidecars and its SYS_STATUS GPS health, frame by frame."""
    node = make_node(NodeConfig(scenario, sysid, start_s=0.0, duration_s=seconds), flight,
                     dialect, Peers.layout(scenario.sysids))  # fmt: skip
    out: list[tuple[Beacon, Truth, bool]] = []
    gps_ok = True
    decoder = Decoder(dialect)
    while (t := node.next_timer()) is not None:
        node.handle_timer(t)
        for addr, data in node.datagrams_to_send():
            if addr[1] != Peers.layout(scenario.sysids).ground[1]:
                continue
            events = decoder.decode(data)
            for e in events:
                if isinstance(e, Other) and e.msg.get_type() == "SYS_STATUS":
                    gps_ok = bool(e.msg.onboard_control_sensors_health & 32)
            b = next((e for e in events if isinstance(e, Beacon)), None)
            tr = next((e for e in events if isinstance(e, Truth)), None)
            if b is not None and tr is not None:
                out.append((b, tr, gps_ok))
    return out


def test_a_jammed_member_reports_its_dead_reckoning_with_a_growing_covariance(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    jam = GnssJammer(carrier_sysid=1, radius_m=5000.0, sysids=(3,), start_s=2.0, end_s=6.0)
    sc = dataclasses.replace(paper, faults=(jam,), sensors=SensorsConfig(inertial=INS))
    rows = beacons(sc, flight, dialect, 3, 8.0)
    assert len(rows) == 80
    flags = [b.gnss_denied for b, _, _ in rows]
    assert flags == [False] * 20 + [True] * 40 + [False] * 20
    denied = [b for b, _, _ in rows if b.gnss_denied]
    sig = [b.accuracy_m for b in denied]
    assert sig[0] > paper.navigation.k and all(a < b for a, b in itertools.pairwise(sig))
    for b, s in zip(denied, sig, strict=True):  # float32 on the wire
        assert b.covariance_m2 == pytest.approx((s * s, 0.0, 0.0, s * s, 0.0, s * s), rel=1e-6)
    # never truth: the last fix's error, then the inertial drift on top of it
    last_fix = np.subtract(rows[19][0].position, rows[19][1].position)
    first_dr = np.subtract(rows[20][0].position, rows[20][1].position)
    assert np.linalg.norm(first_dr - last_fix) < 0.01 and np.linalg.norm(first_dr) > 0.0
    assert all(b.covariance_m2 is None and b.accuracy_m == pytest.approx(paper.navigation.k)
               for b, _, _ in rows if not b.gnss_denied)  # fmt: skip
    # a GCS sees the GPS sensor unhealthy while it is jammed (SYS_STATUS once a second)
    assert [ok for _, _, ok in rows[::10]] == [True, True, False, False, False, False, True, True]


def test_the_shipped_scenario_jams_three_members_for_two_minutes() -> None:
    sc = load_scenario(JAMMED)
    (jam,) = sc.faults
    assert isinstance(jam, GnssJammer) and jam.sysids == (3, 4, 5)
    assert (jam.start_s, jam.end_s) == (20.0, 140.0) and jam.power_dbm == 40.0


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_gnss_jammed_scenario_over_udp_in_lockstep_is_the_in_memory_run(
    tmp_path: Path,
) -> None:
    common = ["--scenario", str(JAMMED), "--start", "10", "--duration", "20"]
    assert main(["simulate", *common, "--run-dir", str(tmp_path / "memory")]) == 0
    port = free_base_port()
    argv = ["up", *common, "--run-dir", str(tmp_path / "udp"), "--base-port", str(port)]
    argv += ["--gcs", f"127.0.0.1:{gcs_port(port)}", "--no-progress", "--lockstep"]
    gcs = Gcs(gcs_port(port))  # pymavlink's mavutil on the GCS output, all along
    try:
        assert main(argv) == 0
    finally:
        gcs.close()
    # every vehicle's GPS_RAW_INT: the leader's telemetric fix, each member's own
    assert {s for s, name in gcs.seen if name == "GPS_RAW_INT"} == {1, 2, 3, 4, 5}
    assert {s for s, name in gcs.seen if name == "TELEMETRIC_FIX"} == {1, 2, 3, 4, 5}
    # and a jammed member's GPS sensor unhealthy, a clean one's healthy, after 20 s
    assert gcs.gps_health[3][-1] is False and gcs.gps_health[2][-1] is True
    memory, udp = (json.loads((tmp_path / r / "summary.json").read_text())
                   for r in ("memory", "udp"))  # fmt: skip
    assert udp["lost_slots"] == 0 and udp["digest"] == memory["digest"]
    (window,) = udp["fault_windows"]
    assert window["kind"] == "gnss_jammer" and window["sysids"] == [3, 4, 5]
    assert window["frames"] == 100  # 20 s to 30 s of the run
    # the ground stores every member's navigation: the jammed ones' dead reckoning
    members = udp["members"]
    assert members == memory["members"]
    assert [members[s]["gnss_denied_frames"] for s in ("2", "3", "4", "5")] == [0, 100, 100, 100]
    assert members["3"]["error_h_rms_denied_m"] > 0.0 and members["3"]["within_3sigma_h"] > 0.95
    assert (tmp_path / "udp" / "members.png").stat().st_size > 0
