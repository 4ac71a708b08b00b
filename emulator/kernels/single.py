"""The n = 4 closed-form fix of one epoch, in plain Python floats.

The leader solves one epoch per frame. Through numpy that is a batch of one,
and every array operation costs its fixed overhead (about a microsecond) on
four numbers: the batch path spends about 0.5 ms per fix on overhead alone.
This module is :func:`emulator.kernels.closed_form4.fix4` for a single epoch,
written operation for operation in the same order on Python floats, so its
results are the batch path's to the last bit (IEEE-754 +, -, *, / and sqrt are
correctly rounded in both; ``tests/test_single.py`` holds them equal).
:func:`emulator.fix.snapshot.solve.solve_fix` takes this path for one epoch of four
anchors with ``method="closed_form"``.

Units: metres; positions ECEF.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, cast

from emulator.kernels.closed_form4 import det3, differenced, line_quadratic, solve4
from emulator.truth.geodesy import INV_A2, INV_B2

__all__ = ["One4", "check_one", "fix4_one", "residuals_one"]

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: closed_form4's determinant and Laplace-expansion solve: pure arithmetic, so the
#: same operations on floats as on arrays (one code for both paths)
_det3 = cast(Callable[[Vec3, Vec3, Vec3], float], det3)
_solve4 = cast(Callable[[list[list[float]], list[float]], list[float]], solve4)
_Floats = list[float]
_line_quadratic = cast(
    Callable[[_Floats, _Floats, _Floats, _Floats], tuple[float, float, float]], line_quadratic
)
_differenced = cast(
    Callable[[_Floats, _Floats, _Floats, _Floats, _Floats], tuple[list[Vec3], Vec3]], differenced
)
#: the three unknowns other than the free one, in order
_OTHERS = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))


class One4(NamedTuple):
    """:func:`fix4_one`'s answer: both roots (x, y, z, b) and the masks of fix4."""

    chosen: Vec4
    other: Vec4
    ambiguous: bool
    physical: tuple[bool, bool]
    complex_roots: bool


def _norm3(dx: float, dy: float, dz: float) -> float:
    """|(dx, dy, dz)| as numpy's sqrt(dx ** 2 + dy ** 2 + dz ** 2) (its ** 2 is x * x)."""
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def _div(a: float, b: float) -> float:
    """a / b with numpy's IEEE answers where Python raises: +-inf, or nan for 0 / 0."""
    if b != 0.0:
        return a / b
    if a == 0.0 or math.isnan(a):
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _newton(
    ax: list[float], ay: list[float], az: list[float], r: list[float], y: list[float]
) -> list[float]:
    """One Newton step of rho_i = |p - a_i| + b on centred data (``closed_form4.newton4``)."""
    px, py, pz, b = y
    rows: list[list[float]] = []
    res: list[float] = []
    for i in range(4):
        dx, dy, dz = px - ax[i], py - ay[i], pz - az[i]
        d = _norm3(dx, dy, dz)
        if not 0.0 < d < math.inf:  # a row of inf or nan: the batch's step is not finite
            return y
        inv = 1.0 / d
        rows.append([dx * inv, dy * inv, dz * inv, 1.0])
        res.append(r[i] - d - b)
    try:  # closed_form4's Laplace expansion: the same operations on floats as on arrays
        s0, s1, s2, s3 = _solve4(rows, res)
    except ZeroDivisionError:  # a singular system: the batch's step is not finite either
        return y
    if not (math.isfinite(s0) and math.isfinite(s1) and math.isfinite(s2) and math.isfinite(s3)):
        return y
    return [y[0] + s0, y[1] + s1, y[2] + s2, y[3] + s3]


def _null_line(
    ax: list[float], ay: list[float], az: list[float], r: list[float], a2: list[float]
) -> tuple[list[float], list[float]]:
    """The differenced system's solutions y = yp + t n (``closed_form4._roots``)."""
    cols, rhs = _differenced(ax, ay, az, r, a2)
    # the free unknown: the one whose determinant (null component) is largest
    col0, col1, col2, col3 = cols
    null = [
        _det3(col1, col2, col3),
        -_det3(col0, col2, col3),
        _det3(col0, col1, col3),
        -_det3(col0, col1, col2),
    ]
    mags = [abs(null[0]), abs(null[1]), abs(null[2]), abs(null[3])]
    j = mags.index(max(mags))
    i0, i1, i2 = _OTHERS[j]
    c0, c1, c2 = cols[i0], cols[i1], cols[i2]
    inv = _div(1.0, _det3(c0, c1, c2))
    yp = [0.0] * 4
    yp[i0] = _det3(rhs, c1, c2) * inv
    yp[i1] = _det3(c0, rhs, c2) * inv
    yp[i2] = _det3(c0, c1, rhs) * inv
    norm = math.sqrt(null[0] * null[0] + null[1] * null[1] + null[2] * null[2] + null[3] * null[3])
    n = [_div(c, norm) for c in null]
    return yp, n


def fix4_one(
    anchors: list[list[float]],
    rho: list[float],
    prior: list[float] | None,
    negative_range_m: float,
    ambiguity_m: float,
) -> One4:
    """The closed-form n = 4 fix of one epoch: ``closed_form4.fix4`` for N = 1.

    ``anchors``: four [x, y, z]; ``rho``: four ranges; ``prior``: [x, y, z] or None.
    """
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = anchors
    cx = 0.25 * (x0 + x1 + x2 + x3)
    cy = 0.25 * (y0 + y1 + y2 + y3)
    cz = 0.25 * (z0 + z1 + z2 + z3)
    rm = 0.25 * (rho[0] + rho[1] + rho[2] + rho[3])
    ax = [x0 - cx, x1 - cx, x2 - cx, x3 - cx]
    ay = [y0 - cy, y1 - cy, y2 - cy, y3 - cy]
    az = [z0 - cz, z1 - cz, z2 - cz, z3 - cz]
    r = [rho[0] - rm, rho[1] - rm, rho[2] - rm, rho[3] - rm]
    a2 = [
        ax[0] * ax[0] + ay[0] * ay[0] + az[0] * az[0],
        ax[1] * ax[1] + ay[1] * ay[1] + az[1] * az[1],
        ax[2] * ax[2] + ay[2] * ay[2] + az[2] * az[2],
        ax[3] * ax[3] + ay[3] * ay[3] + az[3] * az[3],
    ]
    yp, n = _null_line(ax, ay, az, r, a2)
    qa, qb, qc = _line_quadratic(yp, n, a2, r)
    disc = qb * qb - 4.0 * qa * qc
    complex_roots = disc < 0.0
    sq = 0.0 if complex_roots else math.nan if math.isnan(disc) else math.sqrt(disc)
    q = -0.5 * (qb + math.copysign(sq, qb))
    t1 = _div(q, qa)
    t2 = _div(qc, q) if q != 0.0 else _div(-0.5 * qb, qa)
    f1, f2 = math.isfinite(t1), math.isfinite(t2)
    t1 = t1 if f1 else 0.0
    t2 = t2 if f2 else 0.0
    r1 = [yp[0] + t1 * n[0], yp[1] + t1 * n[1], yp[2] + t1 * n[2], yp[3] + t1 * n[3]]
    r2 = [yp[0] + t2 * n[0], yp[1] + t2 * n[1], yp[2] + t2 * n[2], yp[3] + t2 * n[3]]
    rmin = min(r[0], r[1], r[2], r[3])
    phys1 = f1 and rmin - r1[3] >= negative_range_m
    phys2 = f2 and rmin - r2[3] >= negative_range_m
    ux, uy, uz = cx * INV_A2, cy * INV_A2, cz * INV_B2
    inv_u = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux * inv_u, uy * inv_u, uz * inv_u
    k1 = abs(r1[0] * ux + r1[1] * uy + r1[2] * uz)
    k2 = abs(r2[0] * ux + r2[1] * uy + r2[2] * uz)
    if prior is not None:
        px, py, pz = prior[0] - cx, prior[1] - cy, prior[2] - cz
        d1 = _norm3(r1[0] - px, r1[1] - py, r1[2] - pz)
        d2 = _norm3(r2[0] - px, r2[1] - py, r2[2] - pz)
        if abs(d1 - d2) >= ambiguity_m:
            k1, k2 = d1, d2
    ambiguous = phys1 and phys2 and abs(k1 - k2) < ambiguity_m
    k1 = k1 if phys1 else math.inf
    k2 = k2 if phys2 else math.inf
    chosen, other = (r2, r1) if k2 < k1 else (r1, r2)
    if not complex_roots:
        chosen = _newton(ax, ay, az, r, chosen)
    return One4(
        (chosen[0] + cx, chosen[1] + cy, chosen[2] + cz, chosen[3] + rm),
        (other[0] + cx, other[1] + cy, other[2] + cz, other[3] + rm),
        ambiguous,
        (phys1, phys2),
        complex_roots,
    )


def check_one(
    anchors: list[list[float]], rho: list[float], prior: list[float] | None, coincident_m: float
) -> None:
    """``solve_fix``'s checks of one epoch of four anchors: finite, apart (ValueError)."""
    flat = [*anchors[0], *anchors[1], *anchors[2], *anchors[3], *rho, *(prior or ())]
    if not math.isfinite(sum(flat)):  # a NaN or inf anywhere makes the sum one (or overflow)
        for name, values in (("anchors", flat[:12]), ("pseudoranges", flat[12:16])):
            for i, v in enumerate(values):
                if not math.isfinite(v):
                    idx = (i // 3, i % 3) if name == "anchors" else (i,)
                    raise ValueError(f"{name} contain NaN or inf, first at index {idx}")
        if not all(math.isfinite(v) for v in flat[16:]):
            raise ValueError("prior contains NaN or inf")
    limit = coincident_m * coincident_m
    for i in range(len(anchors) - 1):
        xi, yi, zi = anchors[i]
        for j in range(i + 1, len(anchors)):
            dx, dy, dz = anchors[j][0] - xi, anchors[j][1] - yi, anchors[j][2] - zi
            if dx * dx + dy * dy + dz * dz < limit:
                raise ValueError(f"anchors {i} and {j} coincide (closer than {coincident_m} m)")


def residuals_one(anchors: list[list[float]], rho: list[float], y: Vec4) -> list[float]:
    """rho_i - |p - a_i| - b for one epoch (``solve._distances_soa``'s operations)."""
    px, py, pz, b = y
    out = []
    for (x, yy, z), r in zip(anchors, rho, strict=True):
        out.append(r - _norm3(x - px, yy - py, z - pz) - b)
    return out
