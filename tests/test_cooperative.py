"""Cooperative positioning: the GNSS jammer, the network bound, both estimators on exact
data and against the bound by Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator import FormationFlight
from emulator.devices.fault_plan import GnssJammer
from emulator.devices.gnss import GNSS_SIGNAL_DBM, denied, jamming_to_signal_db
from emulator.fix.coop_filter import DistributedFilter, FilterStart
from emulator.fix.network import (
    MotionModel,
    NetworkEpoch,
    all_pairs,
    horizontal_sigma,
    snapshot_information,
)
from emulator.fix.registry import COOPERATIVE, MethodError, build_cooperative
from emulator.study import cooperative as coop
from emulator.truth.config import ConfigError
from protocol.units import C_MPS

KEEP = (4, 5)  # the two members that keep their GNSS in these tests


def jammed(
    flight: FormationFlight, keep: tuple[int, ...] = KEEP, start_s: float = 5.0
) -> GnssJammer:
    sysids = flight.states([0.0]).sysids
    return coop.jam_all_but(sysids, keep, start_s)


# -- the jammer ------------------------------------------------------------------------


def test_a_gnss_jammer_names_one_place_and_one_reach() -> None:
    with pytest.raises(ConfigError, match="position_ecef_km"):
        GnssJammer(radius_m=100.0)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1, radius_m=100.0, power_dbm=30.0)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1, radius_m=-1.0)


def test_the_link_budget_reach_is_friis_against_the_weakest_signal() -> None:
    # J/S = P - 20 log10(4 pi d f / c) - S: at 30 dBm and a 40 dB limit the reach solves it
    d = np.array([1000.0, 10_000.0])
    fspl = 20.0 * np.log10(4.0 * math.pi * d * 1575.42e6 / C_MPS)
    np.testing.assert_allclose(jamming_to_signal_db(30.0, d), 30.0 - fspl - GNSS_SIGNAL_DBM)
    reach = C_MPS / (4.0 * math.pi * 1575.42e6) * 10.0 ** ((30.0 - GNSS_SIGNAL_DBM - 40.0) / 20.0)
    f = GnssJammer(position_ecef_km=(0.0, 0.0, 0.0), power_dbm=30.0)
    p = np.array([[[reach * 0.99, 0.0, 0.0], [reach * 1.01, 0.0, 0.0]]])
    assert denied((f,), (1, 2), np.array([0.0]), p).tolist() == [[True, False]]


def test_denial_keeps_to_the_window_the_reach_and_the_sysids() -> None:
    f = GnssJammer(carrier_sysid=1, radius_m=500.0, sysids=(2, 3), start_s=10.0, end_s=20.0)
    p = np.zeros((3, 4, 3))
    p[:, 1, 0], p[:, 2, 0], p[:, 3, 0] = 400.0, 600.0, 100.0  # UAV 3 is out of reach
    out = denied((f,), (1, 2, 3, 4), np.array([5.0, 10.0, 20.0]), p)
    assert out.tolist() == [
        [False, False, False, False],
        [False, True, False, False],  # 1 carries it and is not named; 4 is not named
        [False, False, False, False],
    ]


# -- the bound -------------------------------------------------------------------------


def test_pairs_are_every_pair_once() -> None:
    pairs = all_pairs(6)
    assert len(pairs) == 15
    assert len({tuple(p) for p in pairs}) == 15 and (pairs[:, 0] < pairs[:, 1]).all()


def test_gnss_alone_bounds_each_uav_by_k() -> None:
    p = np.array([[6.4e6, 0.0, 0.0], [6.4e6, 500.0, 0.0], [6.4e6, 0.0, 700.0]])
    info = snapshot_information(p, all_pairs(3), np.full(3, np.inf), np.full(3, 0.5), None)
    np.testing.assert_allclose(np.linalg.inv(info), 0.25 * np.eye(9), atol=1e-15)


def test_ranges_carry_gnss_to_a_denied_uav_along_the_lines_of_sight() -> None:
    # the denied UAV 0 ranges to anchor 1 along x and anchor 2 along y (their own range not
    # measured): its x is anchor 1's plus the range, its y anchor 2's, so each variance is
    # k^2 + sigma_r^2 exactly; with no GNSS at all the information is singular
    p = np.array([[10.0, 0.0, 6.4e6], [1010.0, 0.0, 6.4e6], [10.0, 1000.0, 6.4e6]])
    sig_r = np.array([1e-3, 1e-3, np.inf])  # pairs (0, 1), (0, 2), (1, 2)
    info = snapshot_information(p, all_pairs(3), sig_r, np.array([np.inf, 0.5, 0.5]), 1.0)
    cov = np.linalg.inv(info)
    assert cov[0, 0] == pytest.approx(0.25 + 1e-6, rel=1e-6)
    assert cov[1, 1] == pytest.approx(0.25 + 1e-6, rel=1e-6)
    none = snapshot_information(p, all_pairs(3), sig_r, np.full(3, np.inf), 1.0)
    assert np.linalg.matrix_rank(none, tol=1e-6) < 9  # translation and rotation are free


def test_horizontal_sigma_is_east_and_north_only() -> None:
    at = np.array([6.4e6, 0.0, 0.0])  # on the equator at 0 E: up x, east y, north z
    cov = np.diag([100.0, 4.0, 9.0])
    assert horizontal_sigma(cov, at) == pytest.approx(math.sqrt(13.0))


# -- exact data --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def exact(flight: FormationFlight) -> coop.Draw:
    setup = coop.CoopSetup(jammers=(jammed(flight),), duration_s=20.0, seeds=2, exact=True)
    return coop.draw(flight, setup)


@pytest.mark.parametrize("method", list(COOPERATIVE))
def test_every_cooperative_method_is_exact_on_exact_data(method: str, exact: coop.Draw) -> None:
    spec, _ = build_cooperative(method)
    track = coop.run(lambda: build_cooperative(method)[1], exact, batched=spec.batched)
    err = np.abs(track.position - exact.truth.position[None])
    assert exact.denied[-1].sum() == 3  # three UAVs without GNSS by the end
    assert float(err.max()) <= 1e-6


def test_the_filter_starts_a_uav_without_gnss_from_its_start(flight: FormationFlight) -> None:
    sysids = flight.states([0.0]).sysids
    f = coop.jam_all_but(sysids, KEEP, 0.0)
    setup = coop.CoopSetup(jammers=(f,), duration_s=10.0, seeds=1, exact=True)
    d = coop.draw(flight, setup)
    with pytest.raises(ValueError, match="no GNSS at the first epoch"):
        DistributedFilter().step(d.epochs[0])
    start = FilterStart(d.truth.position[0] + 3.0, 5.0)
    track = coop.run(lambda: DistributedFilter(start=start), d, batched=True)
    err = np.abs(track.position[0, -1] - d.truth.position[-1])
    assert float(err.max()) < 1e-3  # exact ranges and the two anchors pull it in


def test_a_bad_epoch_names_its_field() -> None:
    with pytest.raises(ValueError, match="gnss_ecef_m"):
        NetworkEpoch(0.0, 0.1, (1, 2), all_pairs(2), np.zeros(1), np.ones(1), np.zeros((3, 3)),
                     np.ones(2), np.zeros(2), 1.0, np.zeros((2, 3)))  # fmt: skip


def test_an_unknown_method_or_option_is_named() -> None:
    with pytest.raises(MethodError, match="coop_smoother, coop_ci"):
        build_cooperative("coop_magic")
    with pytest.raises(MethodError, match="window_seconds"):
        build_cooperative("coop_smoother", options={"window_seconds": 3.0})
    with pytest.raises(MethodError, match="expects a float"):
        build_cooperative("coop_smoother", options={"window_s": "long"})


# -- against the bound, by Monte Carlo ---------------------------------------------------


@pytest.fixture(scope="module")
def noisy(
    flight: FormationFlight,
) -> tuple[coop.CoopSetup, coop.Draw, np.ndarray, coop.MotionBound]:
    setup = coop.CoopSetup(jammers=(jammed(flight),), duration_s=40.0, seeds=6)
    d = coop.draw(flight, setup)
    return setup, d, coop.snapshot_bound(d, setup), coop.motion_bound(d, setup)


def test_the_distributed_filter_is_consistent_only_with_intersection(
    noisy: tuple[coop.CoopSetup, coop.Draw, np.ndarray, coop.MotionBound],
) -> None:
    setup, d, snap, bound = noisy
    ci = coop.score(d, coop.run(lambda: DistributedFilter(setup.motion), d, batched=True),
                    snap, bound, from_s=15.0)  # fmt: skip
    naive = coop.score(
        d, coop.run(lambda: DistributedFilter(setup.motion, intersection=False), d, batched=True),
        snap, bound, from_s=15.0,
    )  # fmt: skip
    # covariance intersection is conservative: NEES below the band's top, never above it
    assert ci.nees < ci.nees_band[1]
    # counting a neighbour's information twice: far overconfident
    assert naive.nees > 10.0 * naive.nees_band[1]
    # the denied UAVs within 1.2x their snapshot bound; nothing beats the motion bound
    assert np.all(ci.rms_h_m[ci.denied] <= 1.2 * ci.snapshot_h_m[ci.denied])
    assert np.all(ci.rms_h_m >= 0.7 * ci.motion_h_m)


def test_the_smoother_sits_at_the_motion_bound_and_its_nees_in_band(
    noisy: tuple[coop.CoopSetup, coop.Draw, np.ndarray, coop.MotionBound],
) -> None:
    setup, d, snap, bound = noisy
    short = coop.Draw(d.truth, d.epochs, d.denied, d.range_sigma_m)
    s = coop.score(short, coop.run(lambda: build_cooperative("coop_smoother", setup.motion)[1],
                                   short, batched=False), snap, bound, from_s=15.0)  # fmt: skip
    lo, hi = s.nees_band
    assert lo <= s.nees <= hi
    # Monte Carlo of 6 draws over 25 s: within a third of the bound either way
    ratio = s.rms_h_m / s.motion_h_m
    assert np.all((ratio > 0.67) & (ratio < 1.5)), ratio
    assert np.all(s.rms_h_m[s.denied] <= 1.2 * s.snapshot_h_m[s.denied])


def test_motion_model_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="bias_tau_s"):
        MotionModel(bias_tau_s=0.0)
    with pytest.raises(ValueError, match="velocity_sigma_mps"):
        MotionModel(velocity_sigma_mps=-1.0)
