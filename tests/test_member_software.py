"""emulator/node/member_software.py: a member's flight software and its own estimator, in
memory over the whole formation (its radio: tests/test_member_radio.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.coop.ci import MemberFilter
from emulator.coop.dead_reckoning import DeadReckoning
from emulator.devices.config import NavigationConfig, SensorsConfig
from emulator.devices.fault_plan import GnssJammer
from emulator.models.inertial import InertialConfig
from emulator.node import MemberNode
from emulator.node.member_software import BEACON_AGE_FRAMES
from protocol.dialect import Dialect
from tests.helpers import fly

INS = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)


def cooperative(paper: Scenario, *faults: GnssJammer) -> Scenario:
    nav = NavigationConfig(k=0.5, model="white", cooperative="coop_ci")
    return dataclasses.replace(paper, navigation=nav, sensors=SensorsConfig(inertial=INS),
                               faults=faults)  # fmt: skip


def test_a_step_uses_the_beacons_two_frames_back_and_keeps_nothing_older(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(cooperative(paper), flight, dialect, start=0.0, duration=0.35, k=0.5, model="white")
    member = run.uavs[3]
    assert isinstance(member, MemberNode) and isinstance(member.fsw.estimator, MemberFilter)
    fsw = member.fsw
    assert fsw.used == 3 and min(fsw._heard) >= 3 - BEACON_AGE_FRAMES


@pytest.mark.slow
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
    assert isinstance(member, MemberNode) and isinstance(member.fsw.estimator, DeadReckoning)
    assert not member.fsw.cooperative
    rows = run.ground.take_member_rows()
    assert rows and all(math.isnan(r.fix_err_e_m) for r in rows)


@pytest.mark.parametrize(
    ("value", "why"),
    [("ci", "expected one of coop_smoother, coop_ci"), ("COOP_CI", "expected one of"),
     ("coop_smoother", "no member's own estimator"), ("no.such:Filter", "cannot import no")],
)  # fmt: skip
def test_an_unknown_cooperative_method_is_named(paper: Scenario, value: str, why: str) -> None:
    from emulator.truth.config import ConfigError

    with pytest.raises(ConfigError, match=f"navigation.cooperative: cooperative method.*{why}"):
        dataclasses.replace(paper, navigation=NavigationConfig(k=0.5, cooperative=value))
