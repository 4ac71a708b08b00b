"""Elementary functions in IEEE arithmetic: sin, cos, atan2, exp with the same bits everywhere.

The C library's sin, cos, atan2 and exp (which numpy and ``math`` call) are
not the same function on every machine: glibc picks an FMA build on CPUs
that have FMA, whose results differ from the plain build's in the last bit
for about one argument in 1,500, and numpy uses its own SIMD versions on
AVX-512 machines. A truth model that turns those last bits into positions
gives another digest on another CPU. These are written with +, -, *, / and
``sqrt`` only, each correctly rounded by IEEE 754, in a fixed order: Cody &
Waite's argument reduction (Cody & Waite, Software Manual for the Elementary
Functions, 1980, ch. 8, 11, 6) and Taylor polynomials on the reduced
interval, truncated below half a unit in the last place. Their error is
within 2 units in the last place of the exact value (tests/test_elementary.py
measures it against ``math``).

Each function comes twice, for numpy arrays (``sin``) and for Python floats
(``sin_f``, a hundred times cheaper on one value): the same operations in the
same order, so both give the same bits (tested on random arguments).
Angles in radians; ``sin``/``cos`` take ``|x| <= 1e5``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_ANGLE",
    "atan2",
    "atan2_f",
    "cos",
    "cos_f",
    "exp",
    "exp_f",
    "log",
    "log10",
    "log10_f",
    "log_f",
    "pow10_f",
    "sin",
    "sin_f",
    "sincos",
    "sincos_f",
    "tan_f",
]

F64 = NDArray[np.float64]
Real = F64 | float

#: the largest |angle| sin and cos reduce exactly (k * PIO2_1 stays exact below 2^20)
MAX_ANGLE = 1e5

# pi/2 in three parts of 33, 33 and 53 bits (fdlibm's pio2_1, pio2_2, pio2_3)
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 6.36619772367581382433e-01
_PI = 3.14159265358979311600e00
_PIO2 = 1.57079632679489655800e00
_PIO4 = 7.85398163397448278999e-01
# ln 2 in two parts, the first with 32 bits (fdlibm's ln2_hi, ln2_lo)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_SQRT_HALF = 7.07106781186547572737e-01
_INV_LN10 = 4.34294481903251816668e-01
_LN10 = 2.30258509299404590109e00
#: exp overflows above, and is 0 below (IEEE double range)
_EXP_MAX, _EXP_MIN = 709.78, -745.2

# Taylor coefficients, highest first (Horner): sin r = r + r^3 S(r^2), |r| <= pi/4,
# the first term left out below 1e-19; cos r = 1 - r^2/2 + r^4 C(r^2)
_SIN = tuple((-1.0 if k % 2 else 1.0) / math.factorial(2 * k + 1) for k in range(8, 0, -1))
_COS = tuple((-1.0 if k % 2 else 1.0) / math.factorial(2 * k) for k in range(9, 1, -1))
# atan w = w + w^3 A(w^2), |w| <= tan(pi/32) after two halvings
_ATAN = tuple((-1.0 if k % 2 else 1.0) / (2 * k + 1) for k in range(9, 0, -1))
# exp r = 1 + r + r^2 E(r), |r| <= ln2 / 2
_EXP = tuple(1.0 / math.factorial(k) for k in range(14, 1, -1))
# log m = 2 atanh s = 2 (s + s^3 L(s^2)), s = (m - 1) / (m + 1), |s| <= 0.1716
_LOG = tuple(1.0 / (2 * k + 1) for k in range(11, 0, -1))


def _horner(x: Real, coeffs: tuple[float, ...]) -> Real:
    acc: Real = coeffs[0]
    for c in coeffs[1:]:
        acc = acc * x + c
    return acc


def _sin_poly(r: Real) -> Real:
    z = r * r
    return r + r * z * _horner(z, _SIN)


def _cos_poly(r: Real) -> Real:
    z = r * r
    return (1.0 - 0.5 * z) + z * z * _horner(z, _COS)


def _reduce(k: Real, x: Real) -> Real:
    return ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3


def _check_angle(x: F64) -> None:
    big = np.abs(x) > MAX_ANGLE
    if np.any(big):
        raise ValueError(f"angle {x[big].flat[0]!r} rad: sin/cos take |x| <= {MAX_ANGLE:g}")


def sincos(x: ArrayLike) -> tuple[F64, F64]:
    """Sine and cosine of ``x`` (rad), elementwise."""
    a = np.asarray(x, dtype=float)
    if a.size == 1:  # one angle: the float version, the same bits at a tenth of the cost
        s1, c1 = sincos_f(float(a.reshape(())))
        return np.full(a.shape, s1), np.full(a.shape, c1)
    _check_angle(a)
    k = np.rint(a * _TWO_OVER_PI)
    r = _reduce(k, a)
    with np.errstate(invalid="ignore"):
        q = np.where(np.isfinite(k), k, 0.0).astype(np.int64) & 3
    s, c = _sin_poly(r), _cos_poly(r)
    sin_x = np.where(q & 1, c, s)
    cos_x = np.where(q & 1, s, c)
    sin_x = np.where(q & 2, -sin_x, sin_x)
    cos_x = np.where((q + 1) & 2, -cos_x, cos_x)  # quadrants 1 and 2
    return np.asarray(sin_x), np.asarray(cos_x)


def sincos_f(x: float) -> tuple[float, float]:
    """:func:`sincos` of one float."""
    if not abs(x) <= MAX_ANGLE:
        if math.isnan(x):
            return x, x
        raise ValueError(f"angle {x!r} rad: sin/cos take |x| <= {MAX_ANGLE:g}")
    k = float(round(x * _TWO_OVER_PI))
    r = float(_reduce(k, x))
    q = int(k) & 3
    s, c = float(_sin_poly(r)), float(_cos_poly(r))
    if q & 1:
        s, c = c, s
    if q & 2:
        s = -s
    if (q + 1) & 2:  # quadrants 1 and 2
        c = -c
    return s, c


def sin(x: ArrayLike) -> F64:
    """Sine of ``x`` (rad), elementwise."""
    return sincos(x)[0]


def cos(x: ArrayLike) -> F64:
    """Cosine of ``x`` (rad), elementwise."""
    return sincos(x)[1]


def sin_f(x: float) -> float:
    return sincos_f(x)[0]


def cos_f(x: float) -> float:
    return sincos_f(x)[1]


def tan_f(x: float) -> float:
    """Tangent of one float, as sin / cos."""
    s, c = sincos_f(x)
    return s / c


def _atan_small(w: Real, sqrt: Callable[[Real], Real]) -> Real:
    """atan of |w| <= 1 by two halvings, atan w = 2 atan(w / (1 + sqrt(1 + w^2))), and Taylor."""
    for _ in range(2):
        w = w / (1.0 + sqrt(1.0 + w * w))
    z = w * w
    return 4.0 * (w + w * z * _horner(z, _ATAN))


def atan2(y: ArrayLike, x: ArrayLike) -> F64:
    """The angle (rad, in [-pi, pi]) of the point (x, y), elementwise; atan2(0, 0) = 0."""
    ya, xa = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(x, dtype=float))
    if ya.size == 1:
        return np.full(ya.shape, atan2_f(float(ya.reshape(())), float(xa.reshape(()))))
    ay, ax = np.abs(ya), np.abs(xa)
    big, small = np.maximum(ay, ax), np.minimum(ay, ax)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(big > 0.0, small / np.where(big > 0.0, big, 1.0), 0.0)
    a = _atan_small(t, np.sqrt)
    a = np.where(ay > ax, _PIO2 - a, a)
    a = np.where(np.signbit(xa), _PI - a, a)
    a = np.where(np.signbit(ya), -a, a)
    return np.asarray(np.where(np.isnan(xa) | np.isnan(ya), np.nan, a))


def atan2_f(y: float, x: float) -> float:
    """:func:`atan2` of two floats."""
    if math.isnan(x) or math.isnan(y):
        return math.nan
    ay, ax = abs(y), abs(x)
    big, small = max(ay, ax), min(ay, ax)
    a = float(_atan_small(small / big if big > 0.0 else 0.0, math.sqrt))
    if ay > ax:
        a = _PIO2 - a
    if math.copysign(1.0, x) < 0.0:
        a = _PI - a
    return -a if math.copysign(1.0, y) < 0.0 else a


def _exp_poly(r: Real) -> Real:
    return 1.0 + r + r * r * _horner(r, _EXP)


def exp(x: ArrayLike) -> F64:
    """e to the power ``x``, elementwise (inf above 709.78, 0 below -745.2)."""
    a = np.asarray(x, dtype=float)
    clipped = np.clip(np.where(np.isnan(a), 0.0, a), _EXP_MIN, _EXP_MAX)
    k = np.rint(clipped * _INV_LN2)
    r = (clipped - k * _LN2_HI) - k * _LN2_LO
    out = np.ldexp(_exp_poly(r), k.astype(np.int64))
    out = np.where(a > _EXP_MAX, np.inf, np.where(a < _EXP_MIN, 0.0, out))
    return np.asarray(np.where(np.isnan(a), np.nan, out))


def exp_f(x: float) -> float:
    """:func:`exp` of one float."""
    if math.isnan(x):
        return x
    if x > _EXP_MAX:
        return math.inf
    if x < _EXP_MIN:
        return 0.0
    k = float(round(x * _INV_LN2))
    r = (x - k * _LN2_HI) - k * _LN2_LO
    return math.ldexp(float(_exp_poly(r)), int(k))


def _log_parts(m: Real, e: Real) -> Real:
    """log(m 2^e) for m in [sqrt(1/2), sqrt(2)): e ln2 in two parts plus 2 atanh((m-1)/(m+1))."""
    t = (m - 1.0) / (m + 1.0)
    z = t * t
    return e * _LN2_HI + (e * _LN2_LO + 2.0 * (t + t * z * _horner(z, _LOG)))


def log(x: ArrayLike) -> F64:
    """Natural logarithm, elementwise (-inf at 0, NaN below)."""
    a = np.asarray(x, dtype=float)
    ok = np.isfinite(a) & (a > 0.0)
    m, e = np.frexp(np.where(ok, a, 1.0))
    low = m < _SQRT_HALF
    m = np.where(low, 2.0 * m, m)
    e = np.where(low, e - 1, e).astype(float)
    out = _log_parts(m, e)
    out = np.where(a == 0.0, -np.inf, np.where(a == np.inf, np.inf, out))
    return np.asarray(np.where((a < 0.0) | np.isnan(a), np.nan, out))


def log_f(x: float) -> float:
    """:func:`log` of one float."""
    if not (x > 0.0 and math.isfinite(x)):
        return -math.inf if x == 0.0 else (math.inf if x == math.inf else math.nan)
    m, e = math.frexp(x)
    if m < _SQRT_HALF:
        m, e = 2.0 * m, e - 1
    return float(_log_parts(m, float(e)))


def log10(x: ArrayLike) -> F64:
    """Base-10 logarithm, elementwise."""
    return np.asarray(log(x) * _INV_LN10)


def log10_f(x: float) -> float:
    return log_f(x) * _INV_LN10


def pow10_f(x: float) -> float:
    """10 to the power ``x`` (dB to linear), as exp(x ln 10)."""
    return exp_f(x * _LN10)
