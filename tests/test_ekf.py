"""The tracking filter (emulator.fix.filter.ekf): exact data, consistency, clock jumps, the gate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from emulator import FormationFlight
from emulator.devices.config import ClockConfig
from emulator.fix.filter.ekf import Ekf, EkfConfig
from emulator.models.inertial import InertialConfig
from emulator.study import navigation as nav
from emulator.study import navigation_score as score_mod
from emulator.truth.trajectory import FlightTruth


def piece(flight: FormationFlight, t0: float, seconds: float, rate: float = 10.0) -> FlightTruth:
    t = flight.times(rate)
    return flight.states(t[(t >= t0) & (t < t0 + seconds)])


EXACT = InertialConfig()  # exact inertial velocity


@pytest.mark.slow
def test_exact_data_tracks_the_truth_to_a_micrometre(flight: FormationFlight) -> None:
    """Exact ranges, baro and velocity, the filter started at the truth: it stays there."""
    truth = piece(flight, 100.0, 20.0)
    setup = nav.Setup(seeds=2, baro_sigma_m=1e-3, inertial=EXACT)
    d = nav.draw(truth, setup, 0.0, "white")
    d = dataclasses.replace(d, baro_m=np.broadcast_to(truth.geodetic[:, 0, 2], d.baro_m.shape))
    cfg = setup.ekf()
    leader = truth.position[:, 0]
    for one_way in (True, False):
        ekf = Ekf.start(
            cfg,
            np.repeat(leader[:1], 2, axis=0),
            d.bias_m[:, 0] if one_way else np.zeros(2),
            np.broadcast_to(np.eye(4) * 1e-6, (2, 4, 4)),
            d.velocity[:, 0],
            truth.t_s[0],
        )
        rho = d.one_way() if one_way else d.two_way()
        worst = 0.0
        for i in range(1, len(truth.t_s)):
            ekf.predict(truth.t_s[i])
            for j in range(rho.shape[2]):
                ekf.update_range(d.anchors[:, i, j], rho[:, i, j], 0.01, one_way=one_way)
            ekf.update_height(d.baro_m[:, i], 1e-3)
            ekf.update_velocity(d.velocity[:, i], cfg.inertial.velocity_sigma_mps)
            worst = max(worst, float(np.max(np.abs(ekf.position - leader[i]))))
        assert worst <= 1e-6, f"one_way={one_way}: {worst:.2e} m"


@pytest.mark.slow
def test_two_way_filter_is_consistent_and_beats_the_snapshot(flight: FormationFlight) -> None:
    """Monte Carlo (20 seeds, 60 s, k 0.5 white): NEES near 3, RMS under the snapshot bound."""
    truth = piece(flight, 200.0, 60.0)
    setup = nav.Setup(seeds=20)
    config = next(c for c in nav.CONFIGURATIONS if c.name == "EKF two-way + baro + inertial")
    d = nav.draw(truth, setup, 0.5, "white")
    row = score_mod.score(d, config, setup, nav.estimate(d, config, setup), "white")
    assert 2.0 < row.nees < 4.0  # 3 degrees of freedom
    assert row.nees_in_band > 0.8
    assert row.rms_h_m < 0.5 * row.bound_h_m  # 600 epochs of ranges averaged


@pytest.mark.slow
def test_fixed_member_errors_make_the_filter_overconfident(flight: FormationFlight) -> None:
    """The filter assumes white range errors; errors held over the flight (the paper's
    model) are a bias it cannot see: its NEES leaves the band (NAVIGATION.md says so)."""
    truth = piece(flight, 200.0, 30.0)
    setup = nav.Setup(seeds=20)
    config = next(c for c in nav.CONFIGURATIONS if c.name == "EKF two-way + baro + inertial")
    d = nav.draw(truth, setup, 0.5, "fixed")
    row = score_mod.score(d, config, setup, nav.estimate(d, config, setup), "fixed")
    assert row.nees > 6.0


def test_clock_jump_is_absorbed_in_one_frame(flight: FormationFlight) -> None:
    truth = piece(flight, 200.0, 1.0)
    setup = nav.Setup(seeds=3, clock=ClockConfig(offset_s=1e-6))
    d = nav.draw(truth, setup, 0.0, "white")
    cfg = EkfConfig()
    leader = truth.position[0, 0]
    ekf = Ekf.start(
        cfg,
        np.repeat(leader[None], 3, axis=0),
        d.bias_m[:, 0],
        np.broadcast_to(np.eye(4) * 0.01, (3, 4, 4)),
        d.velocity[:, 0],
        truth.t_s[0],
    )
    ekf.predict(truth.t_s[1])
    step = 299.792458  # 1 us
    rho = d.one_way()[:, 1] + step
    n = rho.shape[1]
    jumped = ekf.clock_jump(d.anchors[:, 1], rho, np.full((3, n), 0.01), np.ones((3, n), bool))
    assert jumped.all()
    assert ekf.x[:, 9] == pytest.approx(d.bias_m[:, 1] + step, abs=0.05)
    # one bad range is not a clock jump
    rho_one = d.one_way()[:, 1].copy()
    rho_one[:, 0] += step
    again = ekf.clock_jump(d.anchors[:, 1], rho_one, np.full((3, n), 0.01), np.ones((3, n), bool))
    assert not again.any()


def test_the_gate_refuses_a_range_far_outside_its_innovation(flight: FormationFlight) -> None:
    truth = piece(flight, 200.0, 1.0)
    setup = nav.Setup(seeds=1)
    d = nav.draw(truth, setup, 0.0, "white")
    leader = truth.position[0, 0]
    ekf = Ekf.start(
        EkfConfig(), leader[None], [0.0], np.eye(4)[None], d.velocity[:, 0], truth.t_s[0]
    )
    gate = float(stats.chi2.isf(1e-3, 1))
    before = ekf.position.copy()
    nis = ekf.update_range(
        d.anchors[:, 0, 0], d.distance[0, 0] + 50.0, 0.5, one_way=False, gate=gate
    )
    assert np.isnan(nis[0])
    assert np.array_equal(ekf.position, before)
    ok = ekf.update_range(d.anchors[:, 0, 1], d.distance[0, 1] + 0.3, 0.5, one_way=False, gate=gate)
    assert np.isfinite(ok[0])


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="accel_psd"):
        EkfConfig(accel_psd=0.0)
    with pytest.raises(ValueError, match="h0"):
        EkfConfig(h0=-1.0)
