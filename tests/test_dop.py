"""emulator/fix/snapshot/dop.py: dilution of precision and the Cramer-Rao bound."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import dop, solve_fix


def pseudoranges(anchors: np.ndarray, leader: np.ndarray, bias: np.ndarray) -> np.ndarray:
    return np.linalg.norm(anchors - leader[..., None, :], axis=-1) + bias[..., None]


CENTRE = np.array([3979461.0, 1418527.0, 4764761.0])  # ZP_V, Table 1


def test_paper_geometry_dop(paper_flight, paper) -> None:  # type: ignore[no-untyped-def]
    leader, members, _ = paper_flight
    d = dop(members, leader)
    # modelled formation, everyone at exactly 1850 m
    assert np.median(d.vdop) == pytest.approx(73700, rel=0.02)
    assert np.median(d.edop) == pytest.approx(171, rel=0.02)
    # Table 1's own points (heights 1849.6-1850.5 m): the DESIGN.md figures
    t1 = np.array([u.start_ecef_m for u in paper.uavs])
    d1 = dop(t1[1:], t1[0])
    assert float(d1.vdop) == pytest.approx(2816, rel=0.01)
    assert float(d1.edop) == pytest.approx(90.7, rel=0.01)
    assert float(d1.ndop) == pytest.approx(2.01, rel=0.01)


def test_dop_hand_computed() -> None:
    # On the equator at longitude 0 east = +y, north = +z, up = +x.
    p = np.array([6378137.0 + 1000.0, 0.0, 0.0])
    up, east, north = np.eye(3)
    anchors = np.stack([p + 1e3 * up, p + 1e3 * east, p - 1e3 * east, p + 1e3 * north])
    # H^T H = [[2,0,0,0],[0,1,0,-1],[0,0,1,-1],[0,-1,-1,4]] in (e, n, u, b); its
    # inverse has diagonal 1/2, 3/2, 3/2, 1/2
    d = dop(anchors, p)
    assert float(d.edop) == pytest.approx(np.sqrt(0.5))
    assert float(d.ndop) == pytest.approx(np.sqrt(1.5))
    assert float(d.vdop) == pytest.approx(np.sqrt(1.5))
    assert float(d.tdop) == pytest.approx(np.sqrt(0.5))
    assert float(d.hdop) == pytest.approx(np.sqrt(2.0))
    assert float(d.pdop) == pytest.approx(np.sqrt(3.5))
    assert float(d.gdop) == pytest.approx(2.0)


@pytest.mark.slow
def test_cramer_rao_matches_monte_carlo() -> None:
    rng = np.random.default_rng(7)
    anchors = CENTRE + rng.uniform(-2e4, 2e4, size=(6, 3))
    leader = CENTRE + np.array([100.0, -300.0, 250.0])
    sigma = 0.05
    draws = 20000
    rho = pseudoranges(anchors, leader, np.array(500.0)) + rng.normal(0, sigma, (draws, 6))
    fix = solve_fix(np.broadcast_to(anchors, (draws, 6, 3)), rho, method="wls", sigma_m=sigma)
    y = np.concatenate([fix.position, fix.bias[:, None]], axis=-1)
    mc = np.cov(y.T)
    crb = fix.covariance[0]
    assert np.allclose(np.diag(mc), np.diag(crb), rtol=0.10)
    # correlations too: the whole matrix within 10% of the CRB's scale
    scale = np.sqrt(np.outer(np.diag(crb), np.diag(crb)))
    assert np.max(np.abs(mc - crb) / scale) < 0.10


def test_equal_sigmas_give_sigma_times_the_dops() -> None:
    """sigma_hv_m by the DOPs (equal range sigmas) is the Cramér-Rao bound rotated to
    east/north/up, the general path, to 1e-9."""
    from emulator.fix.snapshot.dop import crb
    from emulator.truth.geodesy import enu_rotation

    rng = np.random.default_rng(3)
    centre = np.array([3979461.0, 1418527.0, 4764761.0])
    anchors = centre + rng.normal(0.0, 2000.0, (50, 5, 3))
    truth = centre + rng.normal(0.0, 300.0, (50, 3))
    ranges = np.linalg.norm(anchors - truth[:, None], axis=-1) + 20.0
    fix = solve_fix(anchors, ranges, method="wls", sigma_m=0.7)
    h, v = fix.sigma_hv_m()
    rot = enu_rotation(fix.position)
    cov = crb(anchors, fix.position, 0.7)[..., :3, :3]
    enu = np.einsum("...ij,...jk,...lk->...il", rot, cov, rot)
    np.testing.assert_allclose(h, np.sqrt(enu[..., 0, 0] + enu[..., 1, 1]), rtol=1e-9)
    np.testing.assert_allclose(v, np.sqrt(enu[..., 2, 2]), rtol=1e-9)


def _dop_numpy_one(a: np.ndarray, p: np.ndarray) -> tuple[float, ...]:
    """The one-epoch DOP as numpy computed it before it went to floats: the reference."""
    from emulator.truth.geodesy import enu_rotation_one
    from emulator.truth.portable import gram, matmul, safe_inv

    diff = p - a
    h = np.empty((a.shape[0], 4))
    h[:, :3] = diff / np.sqrt((diff * diff).sum(axis=1))[:, None]
    h[:, 3] = 1.0
    q = safe_inv(gram(h))
    rot = enu_rotation_one(p)
    with np.errstate(invalid="ignore"):
        q_enu = matmul(matmul(rot, q[:3, :3]), rot.T)
        e, n, u, t = q_enu[0, 0], q_enu[1, 1], q_enu[2, 2], q[3, 3]
        return tuple(float(np.sqrt(x)) for x in (e + n + u + t, e + n + u, e + n, u, t, e, n))


def test_one_epoch_dop_in_floats_is_numpy_bit_for_bit() -> None:
    """Random geometries, the paper's flat one, a coplanar (singular) one and n = 4..8:
    every DOP the same float, NaN where numpy gives NaN."""
    rng = np.random.default_rng(11)
    cases = []
    for n in (4, 5, 6, 8):
        for _ in range(300):
            anchors = CENTRE + rng.uniform(-2e4, 2e4, size=(n, 3))
            cases.append((anchors, CENTRE + rng.uniform(-2e4, 2e4, 3)))
    flat = CENTRE + np.array([[0, 0, 0], [800, 0, 0], [0, 800, 0], [800, 800, 0.06]])
    cases.append((flat, CENTRE + np.array([400.0, 400.0, 5.0])))
    plane = CENTRE + np.array([[0, 0, 0], [800, 0, 0], [0, 800, 0], [800, 800, 0.0]])
    cases.append((plane, CENTRE + np.array([400.0, 400.0, 0.0])))  # on the anchors' plane
    for anchors, p in cases:
        d = dop(anchors, p)
        got = tuple(float(x) for x in (d.gdop, d.pdop, d.hdop, d.vdop, d.tdop, d.edop, d.ndop))
        want = _dop_numpy_one(anchors, p)
        assert np.array(got).tobytes() == np.array(want).tobytes()
    on_anchor = dop(flat, flat[0])
    assert np.isnan(float(on_anchor.gdop)) and np.isnan(float(on_anchor.hdop))
