"""emulator/node/member_radio.py: a member's radio, truth in, what it heard out."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from emulator import FormationFlight, Scenario
from emulator.devices.config import NavigationConfig, SensorsConfig
from emulator.devices.fault_plan import Loss
from emulator.models.inertial import InertialConfig
from emulator.node import MemberNode
from protocol.dialect import Dialect
from protocol.events import Beacon, Truth
from tests.helpers import fly

INS = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)


def cooperative(paper: Scenario) -> Scenario:
    nav = NavigationConfig(k=0.5, model="white", cooperative="coop_ci")
    return dataclasses.replace(paper, navigation=nav, sensors=SensorsConfig(inertial=INS))


def test_the_radio_measures_the_range_at_the_senders_time(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(cooperative(paper), flight, dialect, start=0.0, duration=0.35, k=0.5, model="white")
    member = run.uavs[3]
    assert isinstance(member, MemberNode)
    radio = member.radio
    # hear one by hand: the range is the separation at the sender's send time
    t = 0.5
    st = flight.states([t])
    p2 = st.position[0, 1]
    beacon = Beacon(2, 5, 1, round(t * 1e12), tuple(p2), 0.5)  # type: ignore[arg-type]
    truth = Truth(2, 5, round(t * 1e12), 0.0, tuple(p2), tuple(st.velocity[0, 1]), 0.0)  # type: ignore[arg-type]
    heard = radio.hear(beacon, truth)
    assert heard is not None and (heard.sysid, heard.frame) == (2, 5)
    true_range = float(np.linalg.norm(st.position[0, 2] - p2))
    assert abs(heard.range_m - true_range) < 5.0 * math.sqrt(heard.range_var_m2) + 1e-6
    assert 0.005 < math.sqrt(heard.range_var_m2) < 0.02  # the link budget's centimetre
    np.testing.assert_allclose(heard.covariance, 0.25 * np.eye(3))
    # its own beacon is not a range
    own = Beacon(3, 6, 2, 10**12, tuple(p2), 0.5)  # type: ignore[arg-type]
    assert radio.hear(own, dataclasses.replace(truth, sysid=3, frame=6)) is None


def test_the_channel_acts_on_the_links_between_members(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    sc = dataclasses.replace(cooperative(paper), faults=(Loss(probability=1.0, sysids=(2,)),))
    run = fly(sc, flight, dialect, start=0.0, duration=1.0, k=0.5, model="white")
    for sysid in (3, 4, 5):
        member = run.uavs[sysid]
        assert isinstance(member, MemberNode)
        assert member.radio.lost == 10  # member 2's ten beacons, all lost
        assert member.fsw.used == 2  # the two other members only
