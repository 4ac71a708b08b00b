"""emulator/fix/snapshot/solve.py: solve_fix, its methods, roots and errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from emulator import FixStatus, dop, solve_fix

CENTRE = np.array([3979461.0, 1418527.0, 4764761.0])  # ZP_V, Table 1


def random_geometry(
    rng: np.random.Generator, count: int, n: int, spread: float = 2e4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Anchors and leaders in a 3-D box around Sliač; keep well-conditioned epochs."""
    anchors = CENTRE + rng.uniform(-spread, spread, size=(count, n, 3))
    leader = CENTRE + rng.uniform(-spread, spread, size=(count, 3))
    bias = rng.uniform(-3e5, 3e5, size=count)
    g = dop(anchors, leader).gdop
    keep = g < 30.0
    return anchors[keep], leader[keep], bias[keep]


def pseudoranges(anchors: np.ndarray, leader: np.ndarray, bias: np.ndarray) -> np.ndarray:
    return np.linalg.norm(anchors - leader[..., None, :], axis=-1) + bias[..., None]


@pytest.mark.parametrize("n", [4, 5, 8])
@pytest.mark.parametrize("method", ["closed_form", "wls"])
def test_exact_data_random_geometry(n: int, method: str) -> None:
    rng = np.random.default_rng(n)
    anchors, leader, bias = random_geometry(rng, 20000, n)
    assert len(leader) > 5000
    rho = pseudoranges(anchors, leader, bias)
    # n = 4 has two exact roots: a prior 1 m off decides; n > 4 needs none
    prior = leader + rng.normal(0.0, 1.0, leader.shape) if n == 4 else None
    fix = solve_fix(anchors, rho, prior=prior, method=method)  # type: ignore[arg-type]
    err = np.linalg.norm(fix.position - leader, axis=-1)
    assert err.max() <= 1e-6
    assert np.abs(fix.bias - bias).max() <= 1e-6
    assert np.all(fix.ok)


@pytest.mark.parametrize("method", ["closed_form", "wls"])
def test_exact_data_paper_formation_whole_flight(paper_flight, method: str) -> None:  # type: ignore[no-untyped-def]
    leader, members, rho = paper_flight
    # The formation flies at one height: the anchors are 6 cm out of plane over
    # 860 m and the two exact roots are mirror images 5.7 cm apart.
    bare = solve_fix(members, rho, method=method)  # type: ignore[arg-type]
    assert np.all(bare.ambiguous)
    assert np.median(bare.root_separation_m) == pytest.approx(0.0573, abs=0.001)
    assert np.linalg.norm(bare.position - leader, axis=-1).max() <= 1e-6
    # A prior that knows the height (1 m off horizontally) decides the root.
    east = np.cross([0.0, 0.0, 1.0], leader)
    east /= np.linalg.norm(east, axis=-1, keepdims=True)
    fix = solve_fix(members, rho, prior=leader + east, method=method)  # type: ignore[arg-type]
    err = np.linalg.norm(fix.position - leader, axis=-1)
    assert err.max() <= 1e-6
    assert np.abs(fix.bias - 1234.5).max() <= 1e-6


def test_paper_method_figure_is_reported(paper_flight) -> None:  # type: ignore[no-untyped-def]
    leader, members, rho = paper_flight
    err = np.linalg.norm(solve_fix(members, rho, method="paper").position - leader, axis=-1)
    centred = solve_fix(members, rho, method="paper", centre=True).position
    err_c = np.linalg.norm(centred - leader, axis=-1)
    # The paper reports 0.044 m mean and 2.9 m^2 variance with exact data. Its
    # method here: 0.12 m mean, 0.009 m^2 variance; centring barely helps,
    # because the loss is the near-double root, not the squared coordinates.
    assert err.mean() == pytest.approx(0.117, abs=0.01)
    assert err.var() == pytest.approx(0.0093, abs=0.002)
    assert err_c.mean() == pytest.approx(0.086, abs=0.01)


@settings(max_examples=60, deadline=None)
@given(
    shift=st.tuples(*[st.floats(-5e4, 5e4) for _ in range(3)]),
    offset=st.floats(-1e6, 1e6),
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([4, 6]),
    method=st.sampled_from(["closed_form", "wls"]),
)
def test_translation_and_common_offset_invariance(
    shift: tuple[float, float, float], offset: float, seed: int, n: int, method: str
) -> None:
    rng = np.random.default_rng(seed)
    anchors, leader, bias = random_geometry(rng, 40, n)
    assume(len(leader) > 0)  # a draw with no usable geometry is not a case
    rho = pseudoranges(anchors, leader, bias)
    prior = leader + 0.5
    base = solve_fix(anchors, rho, prior=prior, method=method)  # type: ignore[arg-type]
    d = np.asarray(shift)
    moved = solve_fix(anchors + d, rho + offset, prior=prior + d, method=method)  # type: ignore[arg-type]
    tol = 1e-6
    assert np.allclose(moved.position, base.position + d, rtol=0.0, atol=tol)
    assert np.allclose(moved.bias, base.bias + offset, rtol=0.0, atol=tol)


def test_paper_method_is_neither_translation_nor_exactly_offset_invariant() -> None:
    # Its root test (the norm nearest 6372.797 km) depends on where the Earth's
    # centre is; its uncentred ranges squared lose digits under a large common
    # offset. Measured on one fixed geometry; the property tests above leave it out.
    rng = np.random.default_rng(64)
    anchors, leader, bias = random_geometry(rng, 400, 4)
    rho = pseudoranges(anchors, leader, bias)
    base = solve_fix(anchors, rho, method="paper", centre=True).position
    shifted = solve_fix(anchors, rho + 2e5, method="paper", centre=True).position
    moved = np.linalg.norm(shifted - base, axis=-1)
    assert 1e-7 < moved.max() < 1e-2  # nonzero, and far below the fix errors it has
    flipped = solve_fix(anchors + 3e6, rho, method="paper", centre=True).position - 3e6
    assert np.linalg.norm(flipped - base, axis=-1).max() > 1.0  # another root, elsewhere


def test_wls_chi_square_has_n_minus_4_degrees_of_freedom() -> None:
    rng = np.random.default_rng(3)
    anchors = CENTRE + rng.uniform(-2e4, 2e4, size=(8, 3))
    leader = CENTRE + 10.0
    rho = pseudoranges(anchors, leader, np.array(0.0)) + rng.normal(0, 0.1, (5000, 8))
    fix = solve_fix(np.broadcast_to(anchors, (5000, 8, 3)), rho, method="wls", sigma_m=0.1)
    assert fix.chi2.mean() == pytest.approx(4.0, rel=0.05)


def test_bad_input_errors_name_the_problem() -> None:
    a = CENTRE + np.random.default_rng(0).uniform(-1e3, 1e3, size=(4, 3))
    r = np.full(4, 1e3)
    with pytest.raises(ValueError, match="at least 4 anchors"):
        solve_fix(a[:3], r[:3])
    with pytest.raises(ValueError, match=r"pseudoranges must have shape \(4,\)"):
        solve_fix(a, r[:3])
    with pytest.raises(ValueError, match=r"anchors must have shape"):
        solve_fix(a[:, :2], r)
    bad = a.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"anchors contain NaN or inf, first at index \(2, 1\)"):
        solve_fix(bad, r)
    with pytest.raises(ValueError, match="pseudoranges contain NaN or inf"):
        solve_fix(a, np.array([1.0, np.inf, 1.0, 1.0]))
    dup = a.copy()
    dup[3] = dup[1]
    with pytest.raises(ValueError, match="anchors 1 and 3 coincide"):
        solve_fix(dup, r)
    batch = np.stack([a, dup])
    with pytest.raises(ValueError, match=r"anchors 1 and 3 coincide in epoch \(1,\)"):
        solve_fix(batch, np.stack([r, r]))
    with pytest.raises(ValueError, match="method must be one of paper, closed_form, wls"):
        solve_fix(a, r, method="magic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"prior must have shape \(3,\)"):
        solve_fix(a, r, prior=np.zeros(2))
    with pytest.raises(ValueError, match="sigma_m must be positive"):
        solve_fix(a, r, sigma_m=0.0)


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("method", ["closed_form", "wls", "paper"])
def test_degenerate_epoch_in_batch_is_flagged(n: int, method: str) -> None:
    rng = np.random.default_rng(11)
    anchors, leader, bias = random_geometry(rng, 50, n)
    good_a, good_p = anchors[0], leader[0]
    good_r = pseudoranges(good_a, good_p, bias[0])
    line = CENTRE + np.outer(np.arange(1.0, n + 1.0), [300.0, 200.0, 100.0])  # collinear
    batch_a = np.stack([good_a, line])
    batch_r = np.stack([good_r, np.linalg.norm(line - CENTRE, axis=-1)])
    fix = solve_fix(batch_a, batch_r, method=method, prior=np.stack([good_p, CENTRE]))  # type: ignore[arg-type]
    assert fix.status[1] & FixStatus.DEGENERATE
    assert not fix.ok[1]
    assert fix.ok[0]
    if method == "paper":
        # its Earth-radius test may take either exact root; it must be one of them
        ref = solve_fix(good_a[:4], good_r[:4], prior=good_p)
        roots = np.stack([ref.position, ref.alt_position])
        assert np.min(np.linalg.norm(roots - fix.position[0], axis=-1)) < 1e-2
    else:
        assert np.linalg.norm(fix.position[0] - good_p) < 1e-6


def test_scalar_epoch_shapes() -> None:
    rng = np.random.default_rng(2)
    anchors, leader, bias = random_geometry(rng, 10, 4)
    fix = solve_fix(anchors[0], pseudoranges(anchors[0], leader[0], bias[0]), prior=leader[0])
    assert fix.position.shape == (3,)
    assert fix.bias.shape == ()
    assert fix.covariance.shape == (4, 4)
    assert np.linalg.norm(fix.position - leader[0]) < 1e-6
