"""Bit-portable small-matrix arithmetic: the same bits under every BLAS and SIMD level.

numpy hands ``@``, ``np.dot``, ``np.linalg`` and ``np.linalg.norm`` of a
vector to BLAS/LAPACK, whose kernels (chosen at load time by the CPU, or by
``OPENBLAS_CORETYPE``) order and fuse their multiply-adds differently; and
``np.einsum`` accumulates in SIMD lanes whose width is the build's. A result
that goes through them moves in its last bits from one machine to the next,
and a chaotic consumer (a residual test, a root choice, an iteration count)
turns the last bit into a different run.

Every function here is written with elementwise multiply, add, subtract,
divide and square root only, each its own numpy call, in a fixed order:
IEEE 754 rounds each of those exactly, so the result is the same on every
machine, whatever kernel or SIMD level numpy picks (tests/test_portable.py
checks each against numpy's own to rounding, and tests/test_kernels.py runs
whole flights under several kernels). Matrices are small (n <= 11 here):
an explicit loop over the inner index costs little.

Shapes: leading axes broadcast; ``(..., n, m)`` a stack of matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "at_b",
    "at_v",
    "cross",
    "dot",
    "gram",
    "inv_det",
    "inv_det_one",
    "matmul",
    "matvec",
    "norm",
    "outer_sandwich",
    "quad_form",
    "safe_inv",
    "solve",
    "svd_tall",
]

F64 = NDArray[np.float64]

#: A pivot product below this makes a matrix singular (doubles underflow near 1e-308).
SINGULAR_DET = 1e-300
#: one-sided Jacobi sweeps of :func:`svd_tall` (it converges quadratically: 6-8 suffice)
_JACOBI_SWEEPS = 12


def dot(a: ArrayLike, b: ArrayLike) -> F64:
    """Sum over the last axis of ``a * b``, in index order: ``(..., n) -> (...)``."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.ndim == 1 and x.shape == y.shape:
        # two vectors: the same products and sums as Python floats (IEEE 754 doubles,
        # rounded the same), without a numpy call per element
        xs, ys = x.tolist(), y.tolist()
        total = xs[0] * ys[0]
        for k in range(1, len(xs)):
            total = total + xs[k] * ys[k]
        return np.asarray(total)
    acc = x[..., 0] * y[..., 0]
    for k in range(1, max(x.shape[-1], y.shape[-1])):
        acc = acc + x[..., k] * y[..., k]
    return np.asarray(acc)


def cross(a: ArrayLike, b: ArrayLike) -> F64:
    """Cross product over the last axis of ``(..., 3)`` vectors."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.stack(
        [
            x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1],
            x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2],
            x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0],
        ],
        axis=-1,
    )


def norm(a: ArrayLike) -> F64:
    """Euclidean norm over the last axis: ``(..., n) -> (...)``."""
    x = np.asarray(a, dtype=float)
    return np.asarray(np.sqrt(dot(x, x)))


def matmul(a: ArrayLike, b: ArrayLike) -> F64:
    """``a @ b`` for stacks ``(..., n, m) @ (..., m, p) -> (..., n, p)``, inner index in order."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    acc = x[..., :, 0, None] * y[..., None, 0, :]
    for k in range(1, x.shape[-1]):
        acc = acc + x[..., :, k, None] * y[..., None, k, :]
    return np.asarray(acc)


def matvec(a: ArrayLike, v: ArrayLike) -> F64:
    """``a @ v`` for ``(..., n, m)`` and ``(..., m) -> (..., n)``."""
    x, y = np.asarray(a, dtype=float), np.asarray(v, dtype=float)
    acc = x[..., :, 0] * y[..., None, 0]
    for k in range(1, x.shape[-1]):
        acc = acc + x[..., :, k] * y[..., None, k]
    return np.asarray(acc)


def gram(h: ArrayLike, w: ArrayLike | None = None) -> F64:
    """``H^T diag(w) H`` of ``h (..., n, k)``, weights ``w (..., n)``: ``(..., k, k)``."""
    x = np.asarray(h, dtype=float)
    return at_b(x if w is None else x * np.asarray(w, dtype=float)[..., None], x)


def at_b(a: ArrayLike, b: ArrayLike) -> F64:
    """``A^T B`` of ``a (..., n, k)`` and ``b (..., n, m)``: ``(..., k, m)``, rows in order."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    acc = x[..., 0, :, None] * y[..., 0, None, :]
    for i in range(1, x.shape[-2]):
        acc = acc + x[..., i, :, None] * y[..., i, None, :]
    return np.asarray(acc)


def at_v(a: ArrayLike, v: ArrayLike) -> F64:
    """``A^T v`` of ``a (..., n, k)`` and ``v (..., n)``: ``(..., k)``, rows in order."""
    x, y = np.asarray(a, dtype=float), np.asarray(v, dtype=float)
    acc = x[..., 0, :] * y[..., 0, None]
    for i in range(1, x.shape[-2]):
        acc = acc + x[..., i, :] * y[..., i, None]
    return np.asarray(acc)


def quad_form(h: ArrayLike, p: ArrayLike) -> F64:
    """``h^T P h`` of ``h (..., k)`` and ``p (..., k, k)``: ``(...)``."""
    x = np.asarray(h, dtype=float)
    return dot(x, matvec(p, x))


def outer_sandwich(r: ArrayLike, m: ArrayLike) -> F64:
    """``R M R^T`` of ``r (..., i, j)`` and ``m (..., j, j)``: ``(..., i, i)``."""
    x = np.asarray(r, dtype=float)
    return matmul(matmul(x, m), np.swapaxes(x, -1, -2))


def inv_det(m: ArrayLike) -> tuple[F64, F64]:
    """Inverse and determinant of a stack of square matrices ``(..., n, n)``.

    Gauss-Jordan elimination with partial pivoting (Golub & Van Loan, Matrix
    Computations, 4th ed., sec. 3.4), vectorised over the stack: the pivot
    of each matrix is chosen by its own column, rows swapped by index. A
    matrix whose determinant is not finite or below :data:`SINGULAR_DET` in
    magnitude gives an inverse of inf; the determinant is returned as computed.
    """
    a = np.array(m, dtype=float)  # a copy: eliminated in place
    n = a.shape[-1]
    batch = a.shape[:-2]
    if a.size == n * n:  # one matrix (the leader's, each frame): the same steps in floats
        inv1, det1 = inv_det_one(a.reshape(n, n).tolist())
        return np.array(inv1).reshape(*batch, n, n), np.array(det1).reshape(batch)
    flat = a.reshape(-1, n, n)
    inv = np.broadcast_to(np.eye(n), flat.shape).copy()
    det = np.ones(flat.shape[0])
    rows = np.arange(flat.shape[0])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for col in range(n):
            piv = col + np.argmax(np.abs(flat[:, col:, col]), axis=1)
            swap = piv != col
            if np.any(swap):
                for mat in (flat, inv):
                    top = mat[rows, col].copy()
                    mat[rows, col] = mat[rows, piv]
                    mat[rows, piv] = top
                det = np.where(swap, -det, det)
            p = flat[:, col, col]
            det = det * p
            scale = np.where(p != 0.0, p, 1.0)
            flat[:, col] = flat[:, col] / scale[:, None]
            inv[:, col] = inv[:, col] / scale[:, None]
            for r in range(n):
                if r == col:
                    continue
                f = flat[:, r, col].copy()
                flat[:, r] = flat[:, r] - f[:, None] * flat[:, col]
                inv[:, r] = inv[:, r] - f[:, None] * inv[:, col]
        bad = ~np.isfinite(det) | (np.abs(det) < SINGULAR_DET)
    inv[bad] = np.inf
    return inv.reshape(*batch, n, n), det.reshape(batch)


def inv_det_one(a: list[list[float]]) -> tuple[list[list[float]], float]:
    """:func:`inv_det` of one matrix in Python floats: its operations in its order, so
    the same bits (tests/test_portable.py), without a hundred calls on 1-element arrays."""
    n = len(a)
    inv = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    det = 1.0
    for col in range(n):
        column = [abs(a[r][col]) for r in range(col, n)]
        piv = col + column.index(max(column))  # the first of equal maxima, as argmax
        if math.isnan(max(column)) or any(math.isnan(v) for v in column):
            piv = col + next(i for i, v in enumerate(column) if math.isnan(v))
        if piv != col:
            a[col], a[piv] = a[piv], a[col]
            inv[col], inv[piv] = inv[piv], inv[col]
            det = -det
        p = a[col][col]
        det = det * p
        scale = p if p != 0.0 else 1.0
        a[col] = [v / scale for v in a[col]]
        inv[col] = [v / scale for v in inv[col]]
        for r in range(n):
            if r == col:
                continue
            f = a[r][col]
            a[r] = [v - f * w for v, w in zip(a[r], a[col], strict=True)]
            inv[r] = [v - f * w for v, w in zip(inv[r], inv[col], strict=True)]
    if not (math.isfinite(det) and abs(det) >= SINGULAR_DET):
        inv = [[math.inf] * n for _ in range(n)]
    return inv, det


def safe_inv(m: ArrayLike) -> F64:
    """Inverse of a stack of square matrices; singular ones give inf, not an error."""
    return inv_det(m)[0]


def solve(m: ArrayLike, b: ArrayLike) -> F64:
    """``m^-1 b`` for ``m (..., n, n)`` and ``b (..., n)``; inf where ``m`` is singular."""
    inv, _ = inv_det(m)
    with np.errstate(invalid="ignore"):
        return matvec(inv, b)


def svd_tall(a: ArrayLike) -> tuple[F64, F64, F64]:
    """Thin SVD ``a = U diag(s) V^T`` of tall matrices ``(..., n, k)``, n >= k.

    One-sided Jacobi (Hestenes 1958; Demmel & Veselic 1992): plane rotations
    orthogonalise the columns of ``a``, whose norms are then the singular
    values, accurate to the last bits even for ill-conditioned ``a``.
    Returns ``u (..., n, k)``, ``s (..., k)`` in decreasing order and
    ``vt (..., k, k)``, as ``np.linalg.svd(a, full_matrices=False)``, up to
    the signs of singular vector pairs.
    """
    w = np.array(a, dtype=float)
    k = w.shape[-1]
    v = np.broadcast_to(np.eye(k), (*w.shape[:-2], k, k)).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_JACOBI_SWEEPS):
            for i in range(k - 1):
                for j in range(i + 1, k):
                    wi, wj = w[..., :, i], w[..., :, j]
                    alpha, beta, gamma = dot(wi, wi), dot(wj, wj), dot(wi, wj)
                    rotate = np.abs(gamma) > SINGULAR_DET
                    zeta = (beta - alpha) / np.where(rotate, 2.0 * gamma, 1.0)
                    t = np.where(zeta >= 0.0, 1.0, -1.0) / (
                        np.abs(zeta) + np.sqrt(1.0 + zeta * zeta)
                    )
                    t = np.where(rotate & np.isfinite(t), t, 0.0)
                    c = 1.0 / np.sqrt(1.0 + t * t)
                    s = c * t
                    for mat in (w, v):
                        mi, mj = mat[..., :, i].copy(), mat[..., :, j].copy()
                        mat[..., :, i] = c[..., None] * mi - s[..., None] * mj
                        mat[..., :, j] = s[..., None] * mi + c[..., None] * mj
        sv = norm(np.swapaxes(w, -1, -2))
        order = np.argsort(-sv, axis=-1, kind="stable")
        sv = np.take_along_axis(sv, order, axis=-1)
        w = np.take_along_axis(w, order[..., None, :], axis=-1)
        v = np.take_along_axis(v, order[..., None, :], axis=-1)
        u = w / np.where(sv > 0.0, sv, 1.0)[..., None, :]
    return u, sv, np.swapaxes(v, -1, -2)
