"""emulator/kernels/closed_form4.py: the n = 4 closed form in float lists."""

from __future__ import annotations

import numpy as np

from emulator.kernels.closed_form4 import solve4


def test_solve4_matches_lapack() -> None:
    rng = np.random.default_rng(5)
    m = rng.normal(size=(4, 4, 100))
    v = rng.normal(size=(4, 100))
    x = np.array(solve4([[m[i, j] for j in range(4)] for i in range(4)], list(v)))
    ref = np.linalg.solve(np.moveaxis(m, -1, 0), v.T[..., None])[..., 0].T
    assert np.allclose(x, ref, rtol=1e-10, atol=1e-12)


def test_fix4_on_exact_data_is_the_truth() -> None:
    """Formations near level (a few tens of metres of height spread, as flown): the root
    it chooses is the truth, and the bias with it."""
    from emulator.kernels.closed_form4 import fix4

    rng = np.random.default_rng(3)
    leader = np.array([3_979_000.0, 1_418_000.0, 4_765_000.0])
    up = leader / np.linalg.norm(leader)
    offsets = rng.normal(0.0, 600.0, (50, 4, 3))
    offsets -= (offsets @ up)[..., None] * up * 0.95  # mostly horizontal
    anchors = leader + offsets
    rho = np.linalg.norm(anchors - leader, axis=-1) + 77.0
    a_t = np.ascontiguousarray(np.moveaxis(anchors, 0, -1))  # (4, 3, N)
    chosen, _, _, _, _ = fix4(a_t, rho, None, -1e-6, 1.0)
    err = np.linalg.norm(chosen[:, :3] - leader, axis=-1)
    assert float(np.median(err)) < 1e-6
    assert float(np.median(np.abs(chosen[:, 3] - 77.0))) < 1e-6
