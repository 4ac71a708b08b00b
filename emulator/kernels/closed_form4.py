"""The exactly determined fix (n = 4) in structure-of-arrays form, for speed.

The algorithm is :func:`emulator.solvers.closed_form_roots` for four anchors;
here every quantity is a flat array over epochs (no small trailing axes), the
work runs in cache-sized chunks, and the 4x4 solve of the Newton polish is
written out by the Laplace expansion in 2x2 minors. This is what lets the
closed form run at over a million fixes per second on one core
(bench/bench_fix.py).

Why a Newton polish: when the four anchors are nearly coplanar (a formation
at one height: 6 cm out of plane over 860 m) the two roots lie 6 cm apart
and the quadratic's near-double root turns float64 rounding of ~1e-9 m in
the linear part into ~1e-5 m of position. One Newton step on the exact
square system from the algebraic root restores full precision (quadratic
convergence), and it changes nothing that is already exact.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import INV_A2, INV_B2

__all__ = [
    "closed_form4",
    "cross",
    "det3",
    "differenced",
    "dot_cross",
    "fix4",
    "line_quadratic",
    "newton4",
    "solve4",
]

F64 = NDArray[np.float64]
Vec = tuple[F64, F64, F64]

CHUNK = 4096


def cross(v: Vec, w: Vec) -> Vec:
    """v x w for 3-vectors given as component arrays."""
    return (v[1] * w[2] - v[2] * w[1], v[2] * w[0] - v[0] * w[2], v[0] * w[1] - v[1] * w[0])


def dot_cross(u: Vec, c: Vec) -> F64:
    """u . c where c is a :func:`cross`: with it, :func:`det3` operation for operation."""
    return u[0] * c[0] + u[1] * c[1] + u[2] * c[2]


def det3(u: Vec, v: Vec, w: Vec) -> F64:
    """u . (v x w) for 3-vectors given as component arrays."""
    return dot_cross(u, cross(v, w))


def differenced(
    ax: list[F64], ay: list[F64], az: list[F64], r: list[F64], a2: list[F64]
) -> tuple[list[Vec], Vec]:
    """The differenced squared range equations of centred data: columns (x, y, z, b)
    and right-hand side of rows k = 0..2,
    2 (a3 - ak) . p + 2 (rk - r3) b = rk^2 - r3^2 - |ak|^2 + |a3|^2."""
    cols: list[Vec] = [
        (2.0 * (ax[3] - ax[0]), 2.0 * (ax[3] - ax[1]), 2.0 * (ax[3] - ax[2])),
        (2.0 * (ay[3] - ay[0]), 2.0 * (ay[3] - ay[1]), 2.0 * (ay[3] - ay[2])),
        (2.0 * (az[3] - az[0]), 2.0 * (az[3] - az[1]), 2.0 * (az[3] - az[2])),
        (2.0 * (r[0] - r[3]), 2.0 * (r[1] - r[3]), 2.0 * (r[2] - r[3])),
    ]
    q3 = r[3] * r[3] - a2[3]
    rhs: Vec = (r[0] * r[0] - a2[0] - q3, r[1] * r[1] - a2[1] - q3, r[2] * r[2] - a2[2] - q3)
    return cols, rhs


def line_quadratic(
    yp: list[F64], n: list[F64], a2: list[F64], r: list[F64]
) -> tuple[F64, F64, F64]:
    """Coefficients (a, b, c) of a t^2 + b t + c = 0: the mean of the squared equations,
    |p|^2 - b^2 + <|a|^2> - <r^2> = 0, along the line y = yp + t n (centred data)."""
    qa = n[0] * n[0] + n[1] * n[1] + n[2] * n[2] - n[3] * n[3]
    qb = 2.0 * (yp[0] * n[0] + yp[1] * n[1] + yp[2] * n[2] - yp[3] * n[3])
    mean_a2 = 0.25 * (a2[0] + a2[1] + a2[2] + a2[3])
    mean_r2 = 0.25 * (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
    qc = yp[0] * yp[0] + yp[1] * yp[1] + yp[2] * yp[2] - yp[3] * yp[3] + mean_a2 - mean_r2
    return qa, qb, qc


def solve4(m: list[list[F64]], v: list[F64]) -> list[F64]:
    """Solve m x = v for 4x4 m given as m[row][col] arrays (Laplace expansion)."""
    (a00, a01, a02, a03), (a10, a11, a12, a13) = m[0], m[1]
    (a20, a21, a22, a23), (a30, a31, a32, a33) = m[2], m[3]
    s0 = a00 * a11 - a10 * a01
    s1 = a00 * a12 - a10 * a02
    s2 = a00 * a13 - a10 * a03
    s3 = a01 * a12 - a11 * a02
    s4 = a01 * a13 - a11 * a03
    s5 = a02 * a13 - a12 * a03
    c5 = a22 * a33 - a32 * a23
    c4 = a21 * a33 - a31 * a23
    c3 = a21 * a32 - a31 * a22
    c2 = a20 * a33 - a30 * a23
    c1 = a20 * a32 - a30 * a22
    c0 = a20 * a31 - a30 * a21
    inv_det = 1.0 / (s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0)
    v0, v1, v2, v3 = v
    x0 = (
        (a11 * c5 - a12 * c4 + a13 * c3) * v0
        + (-a01 * c5 + a02 * c4 - a03 * c3) * v1
        + (a31 * s5 - a32 * s4 + a33 * s3) * v2
        + (-a21 * s5 + a22 * s4 - a23 * s3) * v3
    )
    x1 = (
        (-a10 * c5 + a12 * c2 - a13 * c1) * v0
        + (a00 * c5 - a02 * c2 + a03 * c1) * v1
        + (-a30 * s5 + a32 * s2 - a33 * s1) * v2
        + (a20 * s5 - a22 * s2 + a23 * s1) * v3
    )
    x2 = (
        (a10 * c4 - a11 * c2 + a13 * c0) * v0
        + (-a00 * c4 + a01 * c2 - a03 * c0) * v1
        + (a30 * s4 - a31 * s2 + a33 * s0) * v2
        + (-a20 * s4 + a21 * s2 - a23 * s0) * v3
    )
    x3 = (
        (-a10 * c3 + a11 * c1 - a12 * c0) * v0
        + (a00 * c3 - a01 * c1 + a02 * c0) * v1
        + (-a30 * s3 + a31 * s1 - a32 * s0) * v2
        + (a20 * s3 - a21 * s1 + a22 * s0) * v3
    )
    return [x0 * inv_det, x1 * inv_det, x2 * inv_det, x3 * inv_det]


def newton4(ax: list[F64], ay: list[F64], az: list[F64], r: list[F64], y: list[F64]) -> list[F64]:
    """One Newton step of rho_i = |p - a_i| + b on centred data (component arrays)."""
    px, py, pz, b = y
    rows: list[list[F64]] = []
    res: list[F64] = []
    for i in range(4):
        dx, dy, dz = px - ax[i], py - ay[i], pz - az[i]
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / d
        rows.append([dx * inv, dy * inv, dz * inv, np.ones_like(d)])
        res.append(r[i] - d - b)
    with np.errstate(divide="ignore", invalid="ignore"):
        step = solve4(rows, res)
    ok = np.isfinite(step[0]) & np.isfinite(step[1]) & np.isfinite(step[2]) & np.isfinite(step[3])
    return [np.where(ok, c + s, c) for c, s in zip(y, step, strict=True)]


class _Roots(NamedTuple):
    """Both algebraic roots of one chunk, in centred coordinates."""

    centre: list[F64]  # cx, cy, cz, rho_mean
    ax: list[F64]  # centred anchors and ranges, 4 arrays each
    ay: list[F64]
    az: list[F64]
    r: list[F64]
    y1: list[F64]  # the roots (x, y, z, b), 4 arrays each
    y2: list[F64]
    f1: NDArray[np.bool_]  # finite masks
    f2: NDArray[np.bool_]
    complex_roots: NDArray[np.bool_]


def _roots(a: F64, rho: F64) -> _Roots:
    """Both algebraic roots for one chunk: a (4, 3, m) and rho (4, m)."""
    cx = 0.25 * (a[0, 0] + a[1, 0] + a[2, 0] + a[3, 0])
    cy = 0.25 * (a[0, 1] + a[1, 1] + a[2, 1] + a[3, 1])
    cz = 0.25 * (a[0, 2] + a[1, 2] + a[2, 2] + a[3, 2])
    rm = 0.25 * (rho[0] + rho[1] + rho[2] + rho[3])
    ax = [a[i, 0] - cx for i in range(4)]
    ay = [a[i, 1] - cy for i in range(4)]
    az = [a[i, 2] - cz for i in range(4)]
    r = [rho[i] - rm for i in range(4)]
    a2 = [ax[i] * ax[i] + ay[i] * ay[i] + az[i] * az[i] for i in range(4)]
    cols, rhs = differenced(ax, ay, az, r, a2)
    # for each free unknown j: its determinant (the j-th null component) and,
    # by Cramer's rule, the other three unknowns with y_j = 0
    # the sixteen determinants share seven cross products (each det3 as it is written)
    vec = [*cols, rhs]
    crossed: dict[tuple[int, int], Vec] = {}

    def cr(i: int, k: int) -> Vec:
        if (i, k) not in crossed:
            crossed[i, k] = cross(vec[i], vec[k])
        return crossed[i, k]

    null: list[F64] = []
    free: list[list[F64]] = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(4):
            i0, i1, i2 = (k for k in range(4) if k != j)
            c0 = cols[i0]
            det = dot_cross(c0, cr(i1, i2))
            inv = 1.0 / det
            comp = [np.zeros_like(det)] * 4
            comp[i0] = dot_cross(rhs, cr(i1, i2)) * inv
            comp[i1] = dot_cross(c0, cr(4, i2)) * inv
            comp[i2] = dot_cross(c0, cr(i1, 4)) * inv
            null.append(det if j % 2 == 0 else -det)
            free.append(comp)
    pivot = np.argmax(np.abs(np.stack(null)), axis=0)
    yp = [np.choose(pivot, [free[j][k] for j in range(4)]) for k in range(4)]
    norm = np.sqrt(null[0] ** 2 + null[1] ** 2 + null[2] ** 2 + null[3] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):  # collinear anchors: no null line
        n = [c / norm for c in null]
    # mean of the squared equations: |p|^2 - b^2 + <|a|^2> - <r^2> = 0 along y = yp + t n
    qa, qb, qc = line_quadratic(yp, n, a2, r)
    disc = qb * qb - 4.0 * qa * qc
    complex_roots = disc < 0.0
    sq = np.sqrt(np.where(complex_roots, 0.0, disc))
    q = -0.5 * (qb + np.copysign(sq, qb))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = q / qa
        t2 = np.where(q != 0.0, qc / q, -0.5 * qb / qa)
    f1, f2 = np.isfinite(t1), np.isfinite(t2)
    t1 = np.where(f1, t1, 0.0)
    t2 = np.where(f2, t2, 0.0)
    y1 = [yp[k] + t1 * n[k] for k in range(4)]
    y2 = [yp[k] + t2 * n[k] for k in range(4)]
    return _Roots([cx, cy, cz, rm], ax, ay, az, r, y1, y2, f1, f2, complex_roots)


def _chunk(
    a: F64, rho: F64, prior: F64 | None, negative_range_m: float, ambiguity_m: float
) -> tuple[F64, F64, NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
    """Roots, choice and polish for one chunk.

    Returns chosen (4, m), other (4, m), the ambiguous mask (m), the physical
    masks (2, m) and the complex-roots mask (m); positions un-centred.
    """
    centre, ax, ay, az, r, y1, y2, f1, f2, complex_roots = _roots(a, rho)
    rmin = np.minimum(np.minimum(r[0], r[1]), np.minimum(r[2], r[3]))
    phys1 = f1 & (rmin - y1[3] >= negative_range_m)
    phys2 = f2 & (rmin - y2[3] >= negative_range_m)
    # "the formation flies level": the root nearest the anchors' local
    # horizontal, with the ellipsoid normal (x/a^2, y/a^2, z/b^2) as up
    ux, uy, uz = centre[0] * INV_A2, centre[1] * INV_A2, centre[2] * INV_B2
    inv = 1.0 / np.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux * inv, uy * inv, uz * inv
    k1 = np.abs(y1[0] * ux + y1[1] * uy + y1[2] * uz)
    k2 = np.abs(y2[0] * ux + y2[1] * uy + y2[2] * uz)
    if prior is not None:
        px, py, pz = prior[0] - centre[0], prior[1] - centre[1], prior[2] - centre[2]
        d1 = np.sqrt((y1[0] - px) ** 2 + (y1[1] - py) ** 2 + (y1[2] - pz) ** 2)
        d2 = np.sqrt((y2[0] - px) ** 2 + (y2[1] - py) ** 2 + (y2[2] - pz) ** 2)
        # the prior decides where it is decisive; where not, the level rule does
        # (a prior that sat on the mirror root would otherwise keep it there)
        decisive = np.abs(d1 - d2) >= ambiguity_m
        k1, k2 = np.where(decisive, d1, k1), np.where(decisive, d2, k2)
    ambiguous = phys1 & phys2 & (np.abs(k1 - k2) < ambiguity_m)
    k1 = np.where(phys1, k1, np.inf)
    k2 = np.where(phys2, k2, np.inf)
    pick2 = k2 < k1
    chosen = [np.where(pick2, v2, v1) for v1, v2 in zip(y1, y2, strict=True)]
    other = [np.where(pick2, v1, v2) for v1, v2 in zip(y1, y2, strict=True)]
    # at a double root (negative discriminant clamped) the Jacobian is
    # singular and a Newton step goes anywhere: keep the algebraic answer
    polished = newton4(ax, ay, az, r, chosen)
    chosen = [np.where(complex_roots, c, p) for c, p in zip(chosen, polished, strict=True)]
    out_c = np.stack([chosen[k] + centre[k] for k in range(4)])
    out_o = np.stack([other[k] + centre[k] for k in range(4)])
    return out_c, out_o, ambiguous, np.stack([phys1, phys2]), complex_roots


def fix4(
    a_t: F64, rho: F64, prior: F64 | None, negative_range_m: float, ambiguity_m: float
) -> tuple[F64, F64, NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
    """The n = 4 closed-form fix, root chosen and polished, in one pass.

    a_t: the anchors as one contiguous (4, 3, N) array (``solve_fix`` has them so, it
    checks them in that form); rho (N, 4), prior (N, 3) or None. Returns chosen
    (N, 4) and other (N, 4) as (x, y, z, b), the ambiguous mask (N,), the
    physical masks of both roots (N, 2) and the complex-roots mask (N,).

    The choice: a root with a negative range (rho_i - b < 0) is out; of the
    rest, the one nearest the prior or, without a prior, the one nearest the
    anchors' local horizontal (a formation flies level). Where both are in
    and their distances to that reference differ by less than
    ``ambiguity_m``, the choice is flagged ambiguous.
    """
    num = a_t.shape[-1]
    r_t = np.ascontiguousarray(rho.T)  # (4, N)
    p_t = None if prior is None else np.ascontiguousarray(prior.T)
    chosen = np.empty((4, num))
    other = np.empty((4, num))
    physical = np.empty((2, num), dtype=bool)
    complex_roots = np.empty(num, dtype=bool)
    ambiguous = np.empty(num, dtype=bool)
    for lo in range(0, num, CHUNK):
        hi = min(lo + CHUNK, num)
        c, o, amb, ph, cr = _chunk(
            a_t[..., lo:hi],
            r_t[:, lo:hi],
            None if p_t is None else p_t[:, lo:hi],
            negative_range_m,
            ambiguity_m,
        )
        chosen[:, lo:hi] = c
        other[:, lo:hi] = o
        ambiguous[lo:hi] = amb
        physical[:, lo:hi] = ph
        complex_roots[lo:hi] = cr
    return chosen.T, other.T, ambiguous, physical.T, complex_roots


def closed_form4(anchors: F64, rho: F64) -> tuple[F64, NDArray[np.bool_], NDArray[np.bool_]]:
    """Both algebraic roots (no choice, no polish); anchors (N, 4, 3), rho (N, 4).

    Returns y (N, 2, 4) as (x, y, z, b), the finite mask (N, 2) and the
    complex-roots mask (N,).
    """
    num = anchors.shape[0]
    a_t = np.ascontiguousarray(np.moveaxis(anchors, 0, -1))
    r_t = np.ascontiguousarray(rho.T)
    y = np.empty((2, 4, num))
    finite = np.empty((2, num), dtype=bool)
    complex_roots = np.empty(num, dtype=bool)
    for lo in range(0, num, CHUNK):
        hi = min(lo + CHUNK, num)
        rt = _roots(a_t[..., lo:hi], r_t[:, lo:hi])
        y[0, :, lo:hi] = [rt.y1[k] + rt.centre[k] for k in range(4)]
        y[1, :, lo:hi] = [rt.y2[k] + rt.centre[k] for k in range(4)]
        finite[:, lo:hi] = [rt.f1, rt.f2]
        complex_roots[lo:hi] = rt.complex_roots
    return np.moveaxis(y, -1, 0), finite.T, complex_roots
