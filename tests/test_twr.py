"""Two-way ranging: DS-TWR cancels the clocks; flown, it makes the paper's formation usable."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.devices.config import ClockConfig, RangingConfig
from emulator.devices.fault_plan import ClockPpm, ClockStep
from emulator.fix.config import FixConfig
from emulator.fix.snapshot.bounds import Configuration, enu_sigma
from emulator.node.radio import RangeMeasurement
from emulator.node.twr import ds_twr_range_m
from protocol.dialect import Dialect
from protocol.ranging import RangingMode
from protocol.status import FixStatus
from protocol.timebase import Instant
from protocol.units import C_MPS
from tests.helpers import fly

D_M = 600.0


def exchange(leader_ppm: float, member_ppm: float, offset_s: float = 3e-3) -> tuple[float, float]:
    """One exchange over frames f and f + 1 (member slot 60 ms after the leader's).

    Returns the double-sided range and, from the same timestamps, the single-sided
    one ((T_round1 - T_reply1) / 2, what one exchange alone would give).
    """
    tof = D_M / C_MPS

    def leader(t: float) -> Instant:  # what the leader's clock reads at true time t
        return Instant.from_seconds(t * (1 + leader_ppm * 1e-6))

    def member(t: float) -> Instant:
        return Instant.from_seconds(offset_s + t * (1 + member_ppm * 1e-6))

    t1, t5 = 0.001, 0.101  # the leader's slots, true time
    t3 = 0.061  # the member's slot
    this = RangeMeasurement(2, 0, member(t3).ps, leader(t3 + tof), (0, 0, 0), 0.0, member(t1 + tof))
    # the member sends when its clock reads a whole picosecond: near enough for this test
    following = RangeMeasurement(2, 1, member(t3 + 0.1).ps, leader(t3 + 0.1 + tof), (0, 0, 0))
    following = dataclasses.replace(following, t_rx_leader=member(t5 + tof))
    r = ds_twr_range_m(leader(t1), this, leader(t5), following)
    assert r is not None and this.t_rx_leader is not None
    round1 = this.t_rx.minus(leader(t1))
    reply1 = Instant(this.t_tx_ps).minus(this.t_rx_leader)
    return r, C_MPS * (round1 - reply1) / 2


@pytest.mark.parametrize("ppm", [0.0, 1.0, 10.0, -10.0])
def test_ds_twr_cancels_clock_offsets_and_drift(ppm: float) -> None:
    double, _ = exchange(ppm, -ppm)
    assert double == pytest.approx(D_M, abs=1e-3)  # a millimetre at 10 ppm


def test_single_sided_would_not() -> None:
    _, single = exchange(1.0, -1.0)  # 2 ppm between the clocks, a 60 ms reply
    assert abs(single - D_M) > 8.0  # metres: why the double-sided formula
    _, still = exchange(0.0, 0.0)
    assert still == pytest.approx(D_M, abs=1e-3)  # without drift the two agree


def two_way(scenario: Scenario) -> Scenario:
    ideal = dataclasses.replace(scenario, leader_clock=ClockConfig())
    return dataclasses.replace(
        ideal, ranging=RangingConfig(RangingMode.TWO_WAY), fix=FixConfig(method="wls_baro")
    )


@pytest.mark.slow
def test_the_paper_formation_with_two_way_and_baro_is_exact(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(two_way(paper), flight, dialect, start=100.0, duration=10.0, method="wls_baro")
    ok = [r for r in run.rows if r.available]
    assert len(ok) == 99  # the run's last frame has no next frame: no two-way range
    horizontal = np.hypot([r.err_e_m for r in ok], [r.err_n_m for r in ok])
    assert np.sqrt(np.mean(horizontal**2)) < 0.01  # exact ranges: millimetres (the baro: 1 m up)


@pytest.mark.slow
def test_two_way_reaches_its_bound_and_ignores_the_leader_clock(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    fault = ClockPpm(start_s=0.0, ppm=10.0)
    scenario = dataclasses.replace(two_way(paper), faults=(fault,))
    run = fly(
        scenario, flight, dialect, start=100.0, duration=15.0, k=0.5, model="white",
        method="wls_baro",
    )  # fmt: skip
    ok = [r for r in run.rows if r.available]
    err = np.array([(r.err_e_m, r.err_n_m) for r in ok])
    truth = flight.states(np.array([r.t_s for r in ok]))
    bound = enu_sigma(
        truth.position[:, 1:], truth.position[:, 0], Configuration("two_way", 1.0), 0.5
    )
    expected = np.sqrt(np.mean(bound[:, :2] ** 2, axis=0))
    assert np.sqrt(np.mean(err**2, axis=0)) == pytest.approx(expected, rel=0.1)


def test_a_clock_step_spoils_only_the_exchanges_across_it(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    """A 1 us step of the leader's clock at 102.05 s: DS-TWR cancels offsets, not a step
    inside an exchange; the frames whose rounds span it are off (and flagged by the
    residual test), every other frame is exact (k = 0)."""
    fault = ClockStep(start_s=102.05, step_s=1e-6)
    scenario = dataclasses.replace(two_way(paper), faults=(fault,))
    run = fly(scenario, flight, dialect, start=100.0, duration=5.0, method="wls_baro")
    ok = [r for r in run.rows if r.available]
    bad = [r for r in ok if np.hypot(r.err_e_m, r.err_n_m) > 0.01]
    assert all(101.9 < r.t_s < 102.3 for r in bad)  # the exchanges across the step only
    assert len(ok) >= 46  # of 49 frames with a next frame
    flagged = [r for r in run.rows if r.status & (FixStatus.INTEGRITY | FixStatus.EXCLUDED)]
    assert all(101.9 < r.t_s < 102.3 for r in flagged)
