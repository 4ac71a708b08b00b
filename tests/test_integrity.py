"""Integrity: the chi-square residual test, the exclusion of one member, the faults it finds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.devices.config import ClockConfig, RangingConfig
from emulator.devices.fault_plan import ClockPpm, FalsePosition, Fault, Meaconer
from emulator.fix.config import FixConfig
from emulator.fix.snapshot.integrity import raim
from emulator.plan.scenario import load_scenario
from emulator.study import navigation as nav
from emulator.study import navigation_checks as checks
from emulator.truth.config import ConfigError
from protocol.dialect import Dialect
from protocol.ranging import RangingMode
from protocol.status import FixStatus, usable
from tests.helpers import fly


def two_way_epochs(flight: FormationFlight, epochs: int, k: float, seed: int = 3):  # type: ignore[no-untyped-def]
    t = flight.times(1.0)[:epochs]
    truth = flight.states(t)
    leader, members = truth.position[:, 0], truth.position[:, 1:]
    rng = np.random.default_rng(seed)
    reported = members + k * rng.standard_normal(members.shape)
    dist = np.linalg.norm(members - leader[:, None], axis=-1)
    baro = truth.geodetic[:, 0, 2] + rng.standard_normal(len(t))
    start = np.concatenate([reported.mean(axis=1), np.zeros((len(t), 1))], axis=-1)
    return truth, reported, dist, baro, start


def test_false_alarms_match_the_configured_probability(flight: FormationFlight) -> None:
    """Fault-free two-way + baro (dof 2): the alarm rate is the chi-square tail's."""
    _, reported, dist, baro, start = two_way_epochs(flight, 1125, 0.5)
    rates = []
    for p_fa in (0.05, 0.01):
        res = raim(
            reported, dist, baro, sigma_range_m=0.5, sigma_height_m=1.0, start=start,
            with_bias=False, false_alarm=p_fa,
        )  # fmt: skip
        assert res.dof == 2
        rates.append(float(res.alarm.mean()))
        # 1125 epochs: the binomial's 4-sigma band
        assert abs(rates[-1] - p_fa) < 4 * math.sqrt(p_fa * (1 - p_fa) / 1125)
    assert rates[0] > rates[1]


def test_a_ten_sigma_range_fault_is_detected_and_its_member_excluded(
    flight: FormationFlight,
) -> None:
    truth, reported, dist, baro, start = two_way_epochs(flight, 300, 0.5)
    bad = dist.copy()
    bad[:, 2] += 5.0  # 10 sigma on member 3
    res = raim(
        reported, bad, baro, sigma_range_m=0.5, sigma_height_m=1.0, start=start,
        with_bias=False,
    )  # fmt: skip
    assert res.alarm.mean() == 1.0
    # the paper's formation: members all behind, one bad range is not always located
    assert 0.3 < (res.excluded == 2).mean() < 1.0
    excluded = res.excluded == 2
    err = np.linalg.norm(res.fix.position[excluded] - truth.position[excluded, 0], axis=-1)
    assert np.sqrt(np.mean(err**2)) < 3.0  # back near the bound once it is out


def test_no_redundancy_is_an_error() -> None:
    with pytest.raises(ValueError, match="no redundancy"):
        raim(
            np.zeros((3, 3)), np.ones(3), 0.0, sigma_range_m=1.0, sigma_height_m=math.inf,
            start=np.zeros(4), with_bias=False,
        )  # fmt: skip
    with pytest.raises(ValueError, match="false_alarm"):
        raim(
            np.zeros((4, 3)), np.ones(4), 0.0, sigma_range_m=1.0, sigma_height_m=1.0,
            start=np.zeros(4), with_bias=False, false_alarm=0.0,
        )  # fmt: skip


@pytest.mark.slow
def test_study_rates_leader_centred(flight: FormationFlight) -> None:
    """The study's integrity figures on a short piece: false alarms near 1e-3, detection."""
    from emulator.plan.scenario import DEFAULT_SCENARIO

    lc = FormationFlight(load_scenario(DEFAULT_SCENARIO.parent / "leader-centred.toml"))
    t = lc.times(1.0)[:300]
    d = nav.draw(lc.states(t), nav.Setup(seeds=10), 0.5, "white")
    config = next(c for c in nav.CONFIGURATIONS if c.formation == "leader-centred")
    rates = checks.integrity_rates(d, config, nav.Setup(seeds=10))
    assert {r.fault for r in rates} == {"meaconer", "false position"}
    for r in rates:
        assert r.dof == 1 and math.isnan(r.correct_exclusion_rate)  # dof 1: no exclusion
        assert r.false_alarm_rate < 0.01
        assert r.detection_rate > 0.9


def test_fault_kinds_name_their_fields() -> None:
    with pytest.raises(ConfigError, match="sysids"):
        Meaconer(delay_ns=10.0)
    with pytest.raises(TypeError, match="delay_ns"):
        Meaconer(sysids=(2,))
    with pytest.raises(ConfigError, match="offset_m"):
        FalsePosition(sysids=(2,))
    f = FalsePosition(sysids=(2,), start_s=10.0, offset_m=(1.0, 0.0, 0.0),
                    ramp_mps=(0.0, 2.0, 0.0))  # fmt: skip
    assert f.position_offset_m(12.0) == pytest.approx([1.0, 4.0, 0.0])
    assert f.position_offset_m(9.0) == pytest.approx([0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="false_alarm"):
        FixConfig(false_alarm=1.0)


def two_way(paper: Scenario, *faults: Fault, method: str = "wls_baro") -> Scenario:
    return dataclasses.replace(
        paper, leader_clock=ClockConfig(), ranging=RangingConfig(RangingMode.TWO_WAY),
        fix=FixConfig(method=method), faults=faults,
    )  # fmt: skip


def line_of_sight(flight: FormationFlight, t_s: float, index: int) -> tuple[float, ...]:
    """The unit vector (ECEF) from the leader to member ``index`` at ``t_s``."""
    p = flight.states([t_s]).position[0]
    u = (p[index] - p[0]) / np.linalg.norm(p[index] - p[0])
    return tuple(float(x) for x in u)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["meaconer", "false_position"])
def test_flown_faults_are_flagged_never_silently_used(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, kind: str
) -> None:
    """Two-way + baro, k 0.5 white, a 12-sigma fault on member 3 from 102 s: before
    it few flags; during it nearly every fix flagged EXCLUDED (a member left out) or
    INTEGRITY (not used). A meaconer's delay of 40 ns (12 m) is half a round trip:
    6 m of range, as the false position's 6 m along the line of sight."""
    if kind == "meaconer":
        fault = Meaconer(start_s=102.0, sysids=(4,), delay_ns=40.0)
    else:
        offset = tuple(6.0 * x for x in line_of_sight(flight, 103.0, 3))
        fault = FalsePosition(start_s=102.0, sysids=(4,), offset_m=offset)  # type: ignore[arg-type]
    run = fly(
        two_way(paper, fault), flight, dialect, start=100.0, duration=8.0, k=0.5,
        model="white", method="wls_baro",
    )  # fmt: skip
    before = [r for r in run.rows if r.t_s < 102.0 and r.available]
    during = [r for r in run.rows if r.t_s >= 102.2 and r.available]
    flagged = FixStatus.EXCLUDED | FixStatus.INTEGRITY
    assert sum(bool(r.status & flagged) for r in before) <= 1
    hit = [bool(r.status & flagged) for r in during]
    assert np.mean(hit) > 0.95
    for r in during:
        if r.status & FixStatus.INTEGRITY:
            assert not usable(r.status)
        elif r.status & FixStatus.EXCLUDED:
            assert usable(r.status)


@pytest.mark.parametrize("method", ["wls_baro", "ekf"])
def test_both_gives_the_clock_and_finds_a_meaconer(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, method: str
) -> None:
    """``[ranging] mode = "both"``, k 0.5 white, the leader's clock 10 ppm fast: the
    clock bias from one-way minus two-way ranges to millimetres (the navigation error
    cancels); a 40 ns meaconer on member 3 from 103 s is left out of every fix."""
    faults = (
        ClockPpm(start_s=0.0, ppm=10.0),
        Meaconer(start_s=103.0, sysids=(3,), delay_ns=40.0),
    )
    sc = dataclasses.replace(
        two_way(paper, *faults, method=method), ranging=RangingConfig(RangingMode.BOTH)
    )
    run = fly(sc, flight, dialect, start=100.0, duration=6.0, k=0.5, model="white", method=method)
    ok = [r for r in run.rows if r.available]
    assert len(ok) >= 59
    bias_err = np.array([r.bias_err_m for r in ok])
    assert np.sqrt(np.mean(bias_err**2)) < 0.01
    after = [r for r in ok if r.t_s >= 103.1]
    assert np.mean([bool(r.status & FixStatus.EXCLUDED) for r in after]) > 0.95
    before = [r for r in ok if r.t_s < 103.0]
    assert np.mean([bool(r.status & FixStatus.EXCLUDED) for r in before]) < 0.05
    h = np.hypot([r.err_e_m for r in after], [r.err_n_m for r in after])
    assert np.sqrt(np.mean(h**2)) < (0.7 if method == "wls_baro" else 0.4)  # near the bound
