"""emulator/models/kalman.py: the one scalar update, against the textbook form."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.models.kalman import scalar_update, symmetric

RNG = np.random.default_rng(7)


def spd(n: int, batch: int) -> np.ndarray:
    a = RNG.standard_normal((batch, n, n))
    return np.asarray(a @ np.swapaxes(a, -1, -2) + n * np.eye(n))


def test_it_is_the_kalman_update_in_joseph_form() -> None:
    p, x = spd(6, 4), RNG.standard_normal((4, 6))
    h, nu, r = RNG.standard_normal((4, 6)), RNG.standard_normal(4), np.full(4, 0.3)
    x1, p1, nis = scalar_update(x, p, h, nu, r)
    for b in range(4):  # the covariance form: P - K S K'
        s = h[b] @ p[b] @ h[b] + r[b]
        k = p[b] @ h[b] / s
        np.testing.assert_allclose(x1[b], x[b] + k * nu[b], rtol=1e-12)
        np.testing.assert_allclose(p1[b], p[b] - np.outer(k, k) * s, rtol=1e-10, atol=1e-12)
        assert nis[b] == pytest.approx(nu[b] ** 2 / s, rel=1e-14)


def test_a_filter_left_out_keeps_its_state() -> None:
    p, x = spd(3, 3), RNG.standard_normal((3, 3))
    h = RNG.standard_normal((3, 3))
    nu, r = np.array([1.0, np.nan, 1.0]), np.array([0.5, 0.5, np.inf])
    x1, p1, nis = scalar_update(x, p, h, nu, r, use=np.array([False, True, True]))
    np.testing.assert_array_equal(x1, x)  # not used, no innovation, infinite variance
    np.testing.assert_allclose(p1, p, rtol=1e-14)
    assert np.isnan(nis).all()


def test_symmetric_removes_the_rounding_asymmetry() -> None:
    p = np.array([[1.0, 2.0], [2.0 + 1e-15, 3.0]])
    s = symmetric(p)
    assert s[0, 1] == s[1, 0]
