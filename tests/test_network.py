"""emulator/coop/network.py: every pair, the network Fisher information, the epoch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.coop.network import (
    NetworkEpoch,
    all_pairs,
    snapshot_information,
)
from emulator.truth.geodesy import sigma_hv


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


def test_sigma_hv_horizontal_is_east_and_north_only() -> None:
    at = np.array([6.4e6, 0.0, 0.0])  # on the equator at 0 E: up x, east y, north z
    cov = np.diag([100.0, 4.0, 9.0])
    assert sigma_hv(cov, at)[0] == pytest.approx(math.sqrt(13.0))


def test_a_bad_epoch_names_its_field() -> None:
    with pytest.raises(ValueError, match="gnss_ecef_m"):
        NetworkEpoch(0.0, 0.1, (1, 2), all_pairs(2), np.zeros(1), np.ones(1), np.zeros((3, 3)),
                     np.ones(2), np.zeros(2), 1.0, np.zeros((2, 3)))  # fmt: skip


def test_the_one_sigma_hv_gives_the_old_network_figures() -> None:
    """The cooperative code's own sigma_hv before the one in truth/geodesy.py: the row by
    row quadratic forms, the same figures to rounding."""
    from emulator.truth.geodesy import enu_rotation

    rng = np.random.default_rng(5)
    a = rng.standard_normal((6, 3, 3))
    cov = a @ np.swapaxes(a, -1, -2)
    at = np.array([3_979_000.0, 1_418_000.0, 4_765_000.0]) + rng.normal(0.0, 500.0, (6, 3))
    rot = enu_rotation(at)
    var = [np.einsum("...a,...ab,...b->...", rot[..., r, :], cov, rot[..., r, :]) for r in range(3)]
    h, v = sigma_hv(cov, at)
    np.testing.assert_allclose(h, np.sqrt(var[0] + var[1]), rtol=1e-13)
    np.testing.assert_allclose(v, np.sqrt(var[2]), rtol=1e-13)
