"""emulator/node/coop_nav.py: a member's ranging radio and its cooperative flight software,
in memory over the whole formation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.devices.config import InertialConfig, NavigationConfig, SensorsConfig
from emulator.devices.fault_plan import GnssJammer
from emulator.node import MemberNode
from emulator.node.coop_nav import BEACON_AGE_FRAMES
from protocol.dialect import Dialect
from protocol.events import Beacon, Truth
from tests.helpers import fly

INS = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)


def cooperative(paper: Scenario, *faults: GnssJammer) -> Scenario:
    nav = NavigationConfig(k=0.5, model="white", cooperative="coop_ci")
    return dataclasses.replace(paper, navigation=nav, sensors=SensorsConfig(inertial=INS),
                               faults=faults)  # fmt: skip


def test_the_radio_measures_the_range_at_the_senders_time(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(cooperative(paper), flight, dialect, start=0.0, duration=0.35, k=0.5, model="white")
    member = run.uavs[3]
    assert isinstance(member, MemberNode) and member._coop is not None
    nav = member._coop
    # the heard beacons two frames back were used, and nothing older is kept
    assert nav.used == 3 and min(nav._heard) >= 3 - BEACON_AGE_FRAMES
    # hear one more by hand: the range is the separation at the sender's send time
    t = 0.5
    st = flight.states([t])
    p2 = st.position[0, 1]
    beacon = Beacon(2, 5, 1, round(t * 1e12), tuple(p2), 0.5)  # type: ignore[arg-type]
    truth = Truth(2, 5, round(t * 1e12), 0.0, tuple(p2), tuple(st.velocity[0, 1]), 0.0)  # type: ignore[arg-type]
    nav.hear(beacon, truth)
    heard = nav._heard[5][2]
    true_range = float(np.linalg.norm(st.position[0, 2] - p2))
    assert abs(heard.range_m - true_range) < 5.0 * math.sqrt(heard.range_var_m2) + 1e-6
    assert 0.005 < math.sqrt(heard.range_var_m2) < 0.02  # the link budget's centimetre
    np.testing.assert_allclose(heard.covariance, 0.25 * np.eye(3))
    # its own beacon is not a range
    nav.hear(Beacon(3, 6, 2, 10**12, tuple(p2), 0.5), dataclasses.replace(truth, sysid=3, frame=6))  # type: ignore[arg-type]
    assert 6 not in nav._heard


def test_jammed_members_report_their_cooperative_fix_within_its_sigma(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    jam = GnssJammer(carrier_sysid=1, radius_m=5000.0, sysids=(3, 4, 5), start_s=2.0)
    run = fly(cooperative(paper, jam), flight, dialect, start=0.0, duration=20.0, k=0.5,
              model="white")  # fmt: skip
    rows = run.ground.take_member_rows()
    assert {r.sysid for r in rows} == {2, 3, 4, 5}
    for sysid in (3, 4, 5):
        mine = [r for r in rows if r.sysid == sysid and r.t_s > 5.0]
        assert mine and all(r.gnss_denied for r in mine)
        h = np.array([math.hypot(r.err_e_m, r.err_n_m) for r in mine])
        sig = np.array([r.sigma_m for r in mine])
        # the beacon carries the cooperative fix (never truth) and a sigma that holds it
        assert np.all(h > 0.0) and np.mean(h <= 3.0 * math.sqrt(2.0) * sig) > 0.95
        # its TELEMETRIC_FIX is what its beacon reports (the same fix)
        fix_h = np.array([math.hypot(r.fix_err_e_m, r.fix_err_n_m) for r in mine])
        np.testing.assert_allclose(fix_h, h, atol=1e-3)
    # the one member with GNSS: its filter averages its fixes with the ranges
    clean = [r for r in rows if r.sysid == 2 and r.t_s > 5.0]
    fix = np.array([math.hypot(r.fix_err_e_m, r.fix_err_n_m) for r in clean])
    gnss = np.array([math.hypot(r.err_e_m, r.err_n_m) for r in clean])
    assert float(np.sqrt(np.mean(fix**2))) < 0.5 * float(np.sqrt(np.mean(gnss**2)))
    assert len(run.rows) >= 199  # the leader's fixes go on as before


def test_without_cooperation_nothing_extra_goes_on_the_air(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(paper, flight, dialect, start=0.0, duration=1.0)
    member = run.uavs[3]
    assert isinstance(member, MemberNode) and member._coop is None
    rows = run.ground.take_member_rows()
    assert rows and all(math.isnan(r.fix_err_e_m) for r in rows)


@pytest.mark.parametrize("value", ["ci", "COOP_CI"])
def test_an_unknown_cooperative_method_is_named(value: str) -> None:
    from emulator.truth.config import ConfigError, build

    with pytest.raises(ConfigError, match="cooperative"):
        build(NavigationConfig, {"k": 0.5, "cooperative": value}, source="s.toml")


def test_the_channel_acts_on_the_links_between_members(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    from emulator.devices.fault_plan import Loss

    sc = dataclasses.replace(cooperative(paper), faults=(Loss(probability=1.0, sysids=(2,)),))
    run = fly(sc, flight, dialect, start=0.0, duration=1.0, k=0.5, model="white")
    for sysid in (3, 4, 5):
        nav = run.uavs[sysid]._coop  # type: ignore[union-attr]
        assert nav is not None and nav.lost == 10  # member 2's ten beacons, all lost
        assert nav.used == 2  # the two other members only
