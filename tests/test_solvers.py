"""emulator/kernels/solvers.py: both roots (closed form, the paper's), the Jacobian."""

from __future__ import annotations

import numpy as np


def _geometry(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    leader = np.array([3_979_000.0, 1_418_000.0, 4_765_000.0])
    anchors = leader + rng.normal(0.0, 600.0, (n, 3))
    return anchors, leader, 1234.5


def test_one_of_the_closed_form_roots_is_the_truth() -> None:
    from emulator.kernels.solvers import closed_form_roots, paper_roots

    for n in (4, 6):
        anchors, leader, bias = _geometry(n, n)
        rho = np.linalg.norm(anchors - leader, axis=1) + bias
        for roots_of in (closed_form_roots, paper_roots):
            roots, _, _ = roots_of(anchors, rho)
            miss = min(float(np.linalg.norm(r[:3] - leader)) for r in roots)
            assert miss < 1e-5, (roots_of.__name__, n)


def test_the_jacobian_is_the_lines_of_sight_and_one() -> None:
    from emulator.kernels.solvers import line_of_sight_matrix

    anchors, leader, _ = _geometry(1, 5)
    h = line_of_sight_matrix(leader, anchors)
    assert h.shape == (5, 4) and np.allclose(h[:, 3], 1.0)
    assert np.allclose(np.linalg.norm(h[:, :3], axis=1), 1.0)
    assert np.allclose(h[0, :3], (leader - anchors[0]) / np.linalg.norm(leader - anchors[0]))
