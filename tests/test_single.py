"""The one-epoch closed form (emulator/kernels/single.py) is the batch path to the last bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator import FormationFlight
from emulator.fix import Fix, dop, solve_fix
from emulator.kernels.solvers import line_of_sight_matrix
from protocol.status import FixStatus

CENTRE = np.array([3979461.0, 1418527.0, 4764761.0])


def _batch_of_one(
    a: np.ndarray, rho: np.ndarray, prior: np.ndarray | None, sigma: float | np.ndarray
) -> Fix:
    """The batch path for one epoch (a leading axis of length one)."""
    p = None if prior is None else prior[None]
    s = sigma if np.ndim(sigma) == 0 else np.asarray(sigma)[None]
    return solve_fix(a[None], rho[None], prior=p, method="closed_form", sigma_m=s)


def _assert_same(one: Fix, batch: Fix) -> None:
    np.testing.assert_array_equal(one.position, batch.position[0])
    np.testing.assert_array_equal(one.alt_position, batch.alt_position[0])
    assert one.bias == batch.bias[0] and one.alt_bias == batch.alt_bias[0]
    assert one.status == batch.status[0]
    assert one.position.shape == (3,) and one.bias.shape == ()
    np.testing.assert_allclose(one.residual_rms_m, batch.residual_rms_m[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(one.chi2, batch.chi2[0], rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(one.root_separation_m, batch.root_separation_m[0], rtol=1e-12)
    np.testing.assert_array_equal(one.sigma_m, batch.sigma_m[0])
    rtol = _dop_rtol(one)
    if rtol < 1e-3:  # beyond, H^T H is singular to rounding and no DOP means anything
        np.testing.assert_allclose(one.dop.vdop, batch.dop.vdop[0], rtol=rtol)


def _dop_rtol(fix_or_info: Fix | np.ndarray) -> float:
    """How far two correct DOPs may differ: an inverse's rounding grows with the
    condition number of H^T H (kappa eps), and VDOP here runs to 1e6."""
    if isinstance(fix_or_info, Fix):
        h = line_of_sight_matrix(fix_or_info.position, fix_or_info.anchors)
        fix_or_info = h.T @ h
    return 1e-12 + 100.0 * float(np.linalg.cond(fix_or_info)) * np.finfo(float).eps


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    spread=st.sampled_from([50.0, 900.0, 2e4]),
    flat=st.booleans(),
    noise=st.sampled_from([0.0, 0.3, 30.0, 3000.0]),
    with_prior=st.booleans(),
)
def test_one_epoch_equals_the_batch_bit_for_bit(
    seed: int, spread: float, flat: bool, noise: float, with_prior: bool
) -> None:
    rng = np.random.default_rng(seed)
    a = CENTRE + rng.normal(0.0, spread, (4, 3))
    if flat:  # the paper's case: four anchors at one height, centimetres out of plane
        a[:, 2] = a[0, 2] + rng.normal(0.0, 0.05, 4)
    p = CENTRE + rng.normal(0.0, 300.0, 3)
    rho = np.linalg.norm(a - p, axis=1) + 123.0 + rng.normal(0.0, noise, 4) if noise else None
    if rho is None:
        rho = np.linalg.norm(a - p, axis=1) + 123.0
    prior = p + rng.normal(0.0, 5.0, 3) if with_prior else None
    one = solve_fix(a, rho, prior=prior, method="closed_form", sigma_m=0.3)
    _assert_same(one, _batch_of_one(a, rho, prior, 0.3))


def test_the_paper_flight_one_epoch_at_a_time_is_the_batch(flight: FormationFlight) -> None:
    """The paper's flight once a second, exact ranges: equal, and exact."""
    pos = flight.states(flight.times(1.0)).position  # (T, 5, 3): leader first
    anchors, leader = pos[:, 1:], pos[:, 0]
    rho = np.linalg.norm(anchors - leader[:, None], axis=-1) + 300.0
    sigma = np.full(4, 0.5)
    batch = solve_fix(anchors, rho, prior=leader + 3.0, method="closed_form", sigma_m=sigma)
    for i in range(len(rho)):
        one = solve_fix(
            anchors[i], rho[i], prior=leader[i] + 3.0, method="closed_form", sigma_m=sigma
        )
        np.testing.assert_array_equal(one.position, batch.position[i])
        assert one.bias == batch.bias[i] and one.status == batch.status[i]
    assert float(np.max(np.abs(batch.position - leader))) < 1e-6


def test_degenerate_and_bad_input_are_as_the_batch_says() -> None:
    a = CENTRE + np.array(
        [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 100.0]]
    )
    # collinear anchors: no fix, flagged, no exception
    line = CENTRE + np.outer(np.arange(4.0), [100.0, 0.0, 0.0])
    rho = np.linalg.norm(line - CENTRE - 50.0, axis=1)
    one = solve_fix(line, rho, method="closed_form")
    batch = _batch_of_one(line, rho, None, 1.0)
    assert one.status == batch.status[0] and one.status & FixStatus.DEGENERATE
    # each bad value named as the batch names it
    cases: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, float, str]] = [
        (
            np.where(np.arange(12).reshape(4, 3) == 7, np.nan, a),
            np.ones(4),
            None,
            1.0,
            r"anchors .* index \(.*2, 1\)",
        ),
        (a, np.array([1.0, np.inf, 1.0, 1.0]), None, 1.0, r"pseudoranges .* index \((0, )?1,?\)"),
        (a, np.ones(4), np.array([np.nan, 0.0, 0.0]), 1.0, "prior contains NaN"),
        (np.vstack([a[:3], a[2:3] + 1e-4]), np.ones(4), None, 1.0, "anchors 2 and 3 coincide"),
        (a, np.ones(4), None, 0.0, "sigma_m must be positive"),
    ]
    for anchors, r, prior, sigma, message in cases:
        for batched in (False, True):
            with pytest.raises(ValueError, match=message):
                if batched:
                    _batch_of_one(anchors, r, prior, sigma)
                else:
                    solve_fix(anchors, r, prior=prior, method="closed_form", sigma_m=sigma)
    with pytest.raises(ValueError, match=r"pseudoranges must have shape \(4,\) .* got \(3,\)"):
        solve_fix(a, np.ones(3), method="closed_form")
    with pytest.raises(ValueError, match=r"prior must have shape \(3,\), got \(2,\)"):
        solve_fix(a, np.ones(4), prior=np.zeros(2), method="closed_form")


DOPS = ("gdop", "pdop", "hdop", "vdop", "tdop", "edop", "ndop")


def test_one_epoch_dop_is_the_batch_dop() -> None:
    """The one-epoch DOP (4x4 products) against the batch's einsum, near-flat geometry
    (VDOP in the thousands) included, n = 4 to 6; a singular one gives the same inf/NaN."""
    rng = np.random.default_rng(7)
    for i in range(300):
        a = CENTRE + rng.normal(0.0, 100.0 + 100.0 * i, (4 + i % 3, 3))
        if i % 2:
            a[:, 2] = a[0, 2] + rng.normal(0.0, 0.05, len(a))
        p = CENTRE + rng.normal(0.0, 100.0, 3)
        one, batch = dop(a, p), dop(a[None], p[None])
        h = line_of_sight_matrix(p, a)
        rtol = _dop_rtol(h.T @ h)
        for name in DOPS:
            np.testing.assert_allclose(getattr(one, name), getattr(batch, name)[0], rtol=rtol)
    line = CENTRE + np.outer(np.arange(4.0), [100.0, 0.0, 0.0])
    p = CENTRE + np.array([0.0, 0.0, 50.0])
    one, batch = dop(line, p), dop(line[None], p[None])
    for name in DOPS:
        np.testing.assert_array_equal(getattr(one, name), getattr(batch, name)[0])
    assert not np.isfinite(one.vdop)


def test_safe_inv_of_one_matrix_is_the_stacks() -> None:
    """One matrix takes safe_inv's short way: the stack's inverse exactly, and inf when
    singular (or not finite), as the stack gives."""
    from emulator.fix.snapshot.dop import safe_inv

    rng = np.random.default_rng(3)
    for _ in range(50):
        m = rng.normal(size=(4, 4))
        np.testing.assert_array_equal(safe_inv(m), safe_inv(m[None])[0])
    for bad in (np.zeros((4, 4)), np.full((4, 4), np.nan)):
        np.testing.assert_array_equal(safe_inv(bad), safe_inv(bad[None])[0])
        assert np.all(np.isinf(safe_inv(bad)))
