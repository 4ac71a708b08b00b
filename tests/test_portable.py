"""Bit-portable arithmetic: each function equals numpy's to rounding, and the model path uses them.

The functions are written with elementwise IEEE operations only (no BLAS, no
einsum); tests/test_kernels.py shows whole runs equal under other kernels.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.truth import portable as P  # noqa: N812 - short, as np

ROOT = Path(__file__).resolve().parent.parent
RNG = np.random.default_rng(20261218)


def test_products_equal_numpys_to_rounding() -> None:
    a = RNG.normal(size=(40, 7, 4))
    b = RNG.normal(size=(40, 4, 5))
    w = RNG.uniform(0.5, 2.0, size=(40, 7))
    v = RNG.normal(size=(40, 4))
    np.testing.assert_allclose(P.matmul(a, b), a @ b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(
        P.matvec(b.swapaxes(-1, -2), v), np.einsum("bji,bj->bi", b, v), atol=1e-14
    )
    np.testing.assert_allclose(P.gram(a, w), np.einsum("bki,bk,bkj->bij", a, w, a), atol=1e-13)
    np.testing.assert_allclose(P.at_v(a, w), np.einsum("bki,bk->bi", a, w), atol=1e-13)
    np.testing.assert_allclose(P.dot(a, a), np.sum(a * a, axis=-1), atol=1e-14)
    np.testing.assert_allclose(P.norm(a), np.linalg.norm(a, axis=-1), atol=1e-15)
    np.testing.assert_allclose(
        P.cross(a[..., :3], v[..., :3, None].swapaxes(-1, -2)),
        np.cross(a[..., :3], v[:, None, :3]),
        atol=1e-14,
    )
    s = P.gram(a)
    np.testing.assert_allclose(P.quad_form(v, s), np.einsum("bi,bij,bj->b", v, s, v), rtol=1e-13)
    r = RNG.normal(size=(40, 3, 3))
    np.testing.assert_allclose(
        P.outer_sandwich(r, s[:, :3, :3]), r @ s[:, :3, :3] @ r.swapaxes(-1, -2), atol=1e-13
    )


def test_inverse_determinant_and_solve() -> None:
    m = RNG.normal(size=(200, 4, 4))
    inv, det = P.inv_det(m)
    np.testing.assert_allclose(det, np.linalg.det(m), rtol=1e-12)
    np.testing.assert_allclose(P.matmul(inv, m), np.broadcast_to(np.eye(4), m.shape), atol=1e-10)
    b = RNG.normal(size=(200, 4))
    np.testing.assert_allclose(
        P.solve(m, b), np.linalg.solve(m, b[..., None])[..., 0], rtol=1e-9, atol=1e-9
    )
    # a zero pivot in the first column is a row swap, not a failure
    perm = np.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(P.safe_inv(perm), perm)
    assert P.inv_det(perm)[1] == -1.0


def test_a_singular_matrix_gives_inf_in_a_stack_and_alone() -> None:
    stack = np.stack([np.zeros((4, 4)), np.eye(4), np.ones((4, 4))])
    inv = P.safe_inv(stack)
    assert np.all(np.isinf(inv[0])) and np.all(np.isinf(inv[2]))
    np.testing.assert_array_equal(inv[1], np.eye(4))
    np.testing.assert_array_equal(P.safe_inv(np.eye(3) * 2.0), np.eye(3) * 0.5)


def test_svd_reconstructs_and_finds_the_null_space() -> None:
    a = RNG.normal(size=(30, 8, 4))
    u, s, vt = P.svd_tall(a)
    np.testing.assert_allclose(s, np.linalg.svd(a, compute_uv=False), rtol=1e-13)
    np.testing.assert_allclose(P.matmul(u * s[..., None, :], vt), a, atol=1e-13)
    np.testing.assert_allclose(
        P.matmul(vt, vt.swapaxes(-1, -2)), np.broadcast_to(np.eye(4), (30, 4, 4)), atol=1e-14
    )
    # rank 3: the last right singular vector spans the null space
    a[..., 3] = a[..., 0] - 2.0 * a[..., 1]
    u, s, vt = P.svd_tall(a)
    assert np.all(s[..., 3] < 1e-13 * s[..., 0])
    np.testing.assert_allclose(P.matvec(a, vt[..., 3, :]), 0.0, atol=1e-13)


def test_ill_conditioned_svd_keeps_the_small_singular_value() -> None:
    """The one-way paper geometry is near-singular (VDOP ~2800): the small value must be right."""
    q, _ = np.linalg.qr(RNG.normal(size=(6, 4)))
    w, _ = np.linalg.qr(RNG.normal(size=(4, 4)))
    sv = np.array([1e4, 1.0, 1e-2, 1e-6])
    a = (q * sv) @ w.T
    # as accurate as LAPACK's: both within rounding of a's entries (eps * s_max) of each other
    ours, lapack = P.svd_tall(a)[1], np.linalg.svd(a, compute_uv=False)
    np.testing.assert_allclose(ours, lapack, rtol=0, atol=20 * np.finfo(float).eps * sv[0])
    np.testing.assert_allclose(ours, sv, rtol=1e-6)


#: the modules whose numbers a run stores or digests
MODEL_PACKAGES = ("emulator/truth", "emulator/devices", "emulator/fix", "emulator/node", "ground")
#: calls that hand arithmetic to BLAS/LAPACK, to SIMD-lane accumulation, or to a solver using them
FORBIDDEN = {
    ("np", "einsum"), ("np", "dot"), ("np", "matmul"), ("np", "inner"), ("np", "vdot"),
    ("np", "cross"), ("np", "tensordot"), ("linalg", "norm"), ("linalg", "inv"),
    ("linalg", "solve"), ("linalg", "det"), ("linalg", "svd"), ("linalg", "lstsq"),
    ("linalg", "cholesky"), ("linalg", "pinv"), ("linalg", "eigh"),
}  # fmt: skip
#: the C library's (or numpy's SIMD) transcendental functions: emulator.truth.elementary instead
TRANSCENDENTAL = {
    (mod, name)
    for mod in ("np", "math")
    for name in ("sin", "cos", "tan", "arctan2", "atan2", "arctan", "atan", "arcsin", "asin",
                 "exp", "log", "log10", "power", "pow", "hypot", "expm1", "log1p")
} | {
    ("pymap3d", name) for name in ("geodetic2ecef", "ecef2geodetic", "ecef2enuv", "ecef2enu")
}  # fmt: skip
#: what may call the C library anyway, and why
ALLOWED = {
    # ATTITUDE and VFR_HUD for a GCS: sent, never stored nor digested
    "emulator/node/vehicle.py": {("math", "atan2"), ("math", "hypot"), ("math", "atan")},
    # a loss probability that a uniform draw is compared with (a last bit: 1 decision in 1e16)
    "emulator/devices/channel.py": {("np", "expm1"), ("np", "log1p")},
    # the plots' local frame, east and north from a fixed origin: never digested
    "emulator/truth/geodesy.py": {("pymap3d", "ecef2enu")},
    # the live view's sigma_h circles: drawn in the browser, never stored or digested
    "ground/outputs/rerun_view.py": {("np", "cos"), ("np", "sin")},
}
FORBIDDEN_IMPORTS = {"scipy.integrate", "scipy.optimize", "scipy.linalg", "numpy.linalg"}


def _offences(path: Path) -> list[str]:
    allowed = (
        ALLOWED.get(path.relative_to(ROOT).as_posix(), set())
        if path.is_relative_to(ROOT)
        else set()
    )
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            out.append(f"{path}:{node.lineno}: the @ operator")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            exponent = node.right
            ints = all(
                isinstance(v, ast.Constant) and type(v.value) is int for v in (node.left, exponent)
            )
            plain = ints or (
                isinstance(exponent, ast.Constant) and exponent.value in (2, 0.5, -1, 1)
            )
            if not plain:  # pow() of the C library; x**2 and x**0.5 are exact in numpy
                out.append(f"{path}:{node.lineno}: ** {ast.unparse(exponent)}")
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name | ast.Attribute):
            owner = node.value.id if isinstance(node.value, ast.Name) else node.value.attr
            if (owner, node.attr) in (FORBIDDEN | TRANSCENDENTAL) - allowed:
                out.append(f"{path}:{node.lineno}: {owner}.{node.attr}")
            if node.attr == "dot" and owner not in {"P", "portable"}:
                out.append(f"{path}:{node.lineno}: .dot()")
        elif isinstance(node, ast.ImportFrom) and node.module in FORBIDDEN_IMPORTS:
            out.append(f"{path}:{node.lineno}: from {node.module} import")
    return out


@pytest.mark.parametrize("package", MODEL_PACKAGES)
def test_the_model_path_goes_through_no_blas(package: str) -> None:
    offences = [o for p in sorted((ROOT / package).rglob("*.py")) for o in _offences(p)]
    assert not offences, "\n".join(offences)


def test_the_scan_finds_what_it_forbids(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import numpy as np\nfrom scipy.integrate import solve_ivp\n"
        "x = np.einsum('i,i', a, a) + a @ b + np.linalg.norm(a) + np.sin(a) + a ** 3\n"
    )
    found = _offences(bad)
    assert len(found) == 6, found


def test_one_matrix_takes_the_float_path_to_the_same_bits() -> None:
    """inv_det of one matrix runs in Python floats (the leader's per-frame call): the
    batch's operations in the batch's order, so equal to the bit, singular ones too."""
    nan_one = RNG.normal(size=(4, 4))
    nan_one[1, 2] = np.nan
    cases = [*RNG.normal(size=(500, 4, 4)), np.zeros((4, 4)), np.ones((4, 4)), nan_one]
    cases += [np.diag([1e-200, 1e-200, 1.0, 1.0]), RNG.normal(size=(4, 4)) * 1e150]
    for m in cases:
        one_inv, one_det = P.inv_det(m)
        batch_inv, batch_det = P.inv_det(np.stack([m, np.eye(4)]))
        np.testing.assert_array_equal(one_inv, batch_inv[0])
        np.testing.assert_array_equal(one_det, batch_det[0])


@given(st.integers(1, 60), st.integers(0, 2**32 - 1))
def test_dot_of_two_vectors_is_the_stacked_dot_bit_for_bit(n: int, seed: int) -> None:
    """Two vectors take Python floats, a stack numpy's elementwise calls: the same bits."""
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, n), rng.normal(size=n)
    assert P.dot(x, y).tobytes() == P.dot(x[None], y[None])[0].tobytes()
