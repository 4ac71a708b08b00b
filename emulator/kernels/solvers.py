"""Kernels of the telemetric fix: position p and clock bias b from pseudo-ranges.

The measurement model (paper eq. (7)-(11)) is ``rho_i = |p - a_i| + b`` for
anchors a_i (the members' reported ECEF positions) and the leader's clock
bias b in metres (eq. (9), b = c * dt). Every kernel is vectorised over
leading batch axes: ``anchors (..., n, 3)``, ``rho (..., n)``.

- :func:`paper_roots` is the paper's section 2.3 as it describes it.
- :func:`closed_form_roots` is an exact algebraic solution that stays
  accurate when the anchors are nearly coplanar, as the paper's formation is.
- :func:`gauss_newton` is iterative (weighted) least squares.

The two direct kernels return both roots of the quadratic (choosing one is
:mod:`emulator.fix.snapshot.solve`'s job); :func:`gauss_newton` refines one start
point and returns one solution.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emulator.kernels.closed_form4 import closed_form4
from emulator.truth.portable import at_b, at_v, cross, dot, norm, solve, svd_tall

__all__ = [
    "EARTH_RADIUS_PAPER_M",
    "closed_form_roots",
    "gauss_newton",
    "line_of_sight_matrix",
    "paper_roots",
    "polish",
]

F64 = NDArray[np.float64]

#: Four ranges: the differenced system has rank 3 and a null direction (closed_form4).
_MINIMAL = 4

#: The paper's Earth radius for its root test, eq. (33): Re = 6372.797 km.
EARTH_RADIUS_PAPER_M = 6372797.0


def _det3(c0: F64, c1: F64, c2: F64) -> F64:
    """Determinant of the 3x3 matrices whose columns are c0, c1, c2 (..., 3)."""
    return dot(c0, cross(c1, c2))


def _stable_quadratic(a: F64, b: F64, c: F64) -> tuple[F64, F64, NDArray[np.bool_]]:
    """Both roots of a t^2 + b t + c = 0 without cancellation.

    A negative discriminant is clamped to zero (the double root is the
    closest real answer) and reported in the returned mask.
    """
    disc = b * b - 4.0 * a * c
    complex_roots = disc < 0.0
    sq = np.sqrt(np.where(complex_roots, 0.0, disc))
    q = -0.5 * (b + np.copysign(sq, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(a != 0.0, q / a, np.inf)
        t2 = np.where(q != 0.0, c / q, np.where(a != 0.0, -b / (2.0 * a), 0.0))
    return t1, t2, complex_roots


def closed_form_roots(anchors: F64, rho: F64) -> tuple[F64, NDArray[np.bool_], NDArray[np.bool_]]:
    """Both exact solutions (p, b) of ``rho_i = |p - a_i| + b``, n >= 4.

    Method: work on coordinates centred on the anchors' mean and ranges
    centred on their mean (both exactly restored at the end: the problem is
    invariant to a translation and to a common range offset). Differencing
    the squared range equations (as the paper's eq. (17)-(19) do) gives a
    linear system M y = r in y = (p, b). For n = 4 it has rank 3 and its
    solutions are the line ``y = y_p + t n``, n the null direction of M and
    y_p found by Cramer's rule in the best-conditioned three unknowns
    (:mod:`emulator.closed_form4`); for n > 4 the line is the least-squares
    one along M's weakest singular direction. The mean of the squared
    equations is then a quadratic in t. Bancroft's method (1985) and the
    paper's both divide by the anchors' out-of-plane spread, which for a
    formation at one height is a few centimetres in a kilometre; this
    parametrisation does not. Polish the chosen root with :func:`polish`.

    Parameters
    ----------
    anchors : (..., n, 3) ECEF m
    rho : (..., n) m

    Returns
    -------
    y : (..., 2, 4) both roots as (x, y, z, b), m
    finite : (..., 2) bool, False where a root is at infinity
    complex_roots : (...) bool, True where the discriminant was negative
    """
    batch, n = anchors.shape[:-2], anchors.shape[-2]
    if n == _MINIMAL:
        y4, f4, c4 = closed_form4(anchors.reshape(-1, 4, 3), rho.reshape(-1, 4))
        return y4.reshape(*batch, 2, 4), f4.reshape(*batch, 2), c4.reshape(batch)
    centre = anchors.mean(axis=-2, keepdims=True)
    rho_mean = rho.mean(axis=-1, keepdims=True)
    a = anchors - centre
    r = rho - rho_mean
    a2 = dot(a, a)
    # differences against the mean: -2 ai . p + 2 ri b = ri^2 - <r^2> - |ai|^2 + <|a|^2>
    mat = np.concatenate([-2.0 * a, 2.0 * r[..., None]], axis=-1)  # (..., n, 4)
    rhs = r**2 - (r**2).mean(axis=-1, keepdims=True) - a2 + a2.mean(axis=-1, keepdims=True)
    u, s, vt = svd_tall(mat)
    null = vt[..., 3, :]
    coef = at_v(u[..., :3], rhs) / s[..., :3]
    y_p = at_v(vt[..., :3, :], coef)
    # mean of the squared equations (centred): |p|^2 - b^2 + <|a|^2> - <r^2> = 0
    pp, pb = y_p[..., :3], y_p[..., 3]
    npv, nb = null[..., :3], null[..., 3]
    qa = dot(npv, npv) - nb * nb
    qb = 2.0 * (dot(pp, npv) - pb * nb)
    qc = dot(pp, pp) - pb * pb + a2.mean(axis=-1) - (r**2).mean(axis=-1)
    t1, t2, complex_roots = _stable_quadratic(qa, qb, qc)
    t = np.stack([t1, t2], axis=-1)  # (..., 2)
    finite = np.isfinite(t)
    t = np.where(finite, t, 0.0)
    y = y_p[..., None, :] + t[..., None] * null[..., None, :]
    y[..., :3] += centre
    y[..., 3] += rho_mean
    return y, finite, complex_roots


def polish(anchors: F64, rho: F64, y: F64) -> F64:
    """Newton/Gauss-Newton refinement of a closed-form root y (..., 4).

    Two unweighted Gauss-Newton steps. With exact data this brings the
    algebraic root to float64 precision; it moves a noisy root toward least
    squares. (The n = 4 fast path polishes inside
    :func:`emulator.closed_form4.fix4`.)
    """
    y2, _, _ = gauss_newton(anchors, rho, y, np.ones_like(rho), max_iter=2)
    return y2


def paper_roots(
    anchors: F64, rho: F64, *, centre: bool = False
) -> tuple[F64, NDArray[np.bool_], NDArray[np.bool_]]:
    """The paper's section 2.3: both roots of A b^2 + B b + C = 0, eq. (32).

    Subtracting eq. (16) from (13)-(15) gives three equations linear in
    x, y, z for a given b, eq. (17)-(19); they are solved by determinants
    (Cramer's rule, the paper's Jacobian determinants (23), (27), (31)), so
    x, y, z = g(b); substituted into eq. (13) this gives the quadratic (32).
    Only the first four anchors are used. With ``centre=False`` (the paper)
    the squared ECEF coordinates (~4e13 m^2) are formed directly.

    Returns ``y (..., 2, 4)``, the finite mask (..., 2) and the mask of
    negative discriminants (...).
    """
    a = anchors[..., :4, :]
    d = rho[..., :4]
    shift = a.mean(axis=-2, keepdims=True) if centre else np.zeros_like(a[..., :1, :])
    a = a - shift
    a2 = dot(a, a)
    # eq. (17)-(19): 2 (a4 - ai) . p = (d_i^2 - d_4^2 - |ai|^2 + |a4|^2) - 2 (d_i - d_4) b
    mat = 2.0 * (a[..., 3:4, :] - a[..., :3, :])
    e = d[..., :3] ** 2 - d[..., 3:4] ** 2 - a2[..., :3] + a2[..., 3:4]
    f = -2.0 * (d[..., :3] - d[..., 3:4])
    c0, c1, c2 = mat[..., :, 0], mat[..., :, 1], mat[..., :, 2]
    det = _det3(c0, c1, c2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _paper_quadratic(a, d, shift, det, (c0, c1, c2), e, f)


def _paper_quadratic(
    a: F64,
    d: F64,
    shift: F64,
    det: F64,
    cols: tuple[F64, F64, F64],
    e: F64,
    f: F64,
) -> tuple[F64, NDArray[np.bool_], NDArray[np.bool_]]:
    c0, c1, c2 = cols
    # Cramer's rule for the constant part p0 and the slope q of p = p0 + q b
    p0 = np.stack([_det3(e, c1, c2), _det3(c0, e, c2), _det3(c0, c1, e)], axis=-1) / det[..., None]
    q = np.stack([_det3(f, c1, c2), _det3(c0, f, c2), _det3(c0, c1, f)], axis=-1) / det[..., None]
    # eq. (13): |p0 + q b - a1|^2 = (d1 - b)^2
    w = p0 - a[..., 0, :]
    qa = dot(q, q) - 1.0
    qb = 2.0 * (dot(q, w) + d[..., 0])
    qc = dot(w, w) - d[..., 0] ** 2
    disc = qb * qb - 4.0 * qa * qc
    complex_roots = disc < 0.0
    sq = np.sqrt(np.where(complex_roots, 0.0, disc))
    b = np.stack([(-qb + sq) / (2.0 * qa), (-qb - sq) / (2.0 * qa)], axis=-1)
    finite = np.isfinite(b)
    b = np.where(finite, b, 0.0)
    p = p0[..., None, :] + q[..., None, :] * b[..., None] + shift
    return np.concatenate([p, b[..., None]], axis=-1), finite, complex_roots


def line_of_sight_matrix(position: F64, anchors: F64) -> F64:
    """Jacobian H (..., n, 4) of rho_i = |p - a_i| + b with respect to (p, b)."""
    diff = position[..., None, :] - anchors
    dist = norm(diff)[..., None]
    return np.concatenate([diff / dist, np.ones_like(dist)], axis=-1)


def _cost(a: F64, rho: F64, y: F64, weights: F64) -> F64:
    pred = norm(y[..., None, :3] - a) + y[..., 3:4]
    return np.asarray(np.sum(weights * (rho - pred) ** 2, axis=-1))


def gauss_newton(
    anchors: F64,
    rho: F64,
    y0: F64,
    weights: F64,
    *,
    max_iter: int = 30,
    tol_m: float = 1e-7,
) -> tuple[F64, NDArray[np.bool_], NDArray[np.int64]]:
    """Iterative weighted least squares from ``y0 (..., 4)``, Levenberg-Marquardt damped.

    Minimises ``sum_i w_i (rho_i - |p - a_i| - b)^2``; ``weights (..., n)``
    are 1/sigma_i^2. Each epoch takes Gauss-Newton steps on
    (H^T W H + lambda diag(H^T W H)) dy = H^T W r, accepts a step only if the
    cost does not grow, and adapts lambda (Marquardt 1963): near-singular
    geometry (a formation at one height) otherwise makes plain Gauss-Newton
    diverge from a root where the Jacobian is singular. Epochs stop
    individually when the accepted step is below ``tol_m``. Returns y (..., 4),
    the converged mask and the iteration count. Coordinates are centred on
    the anchors' mean for the iteration.
    """
    centre = anchors.mean(axis=-2, keepdims=True)
    a = anchors - centre
    y = y0.copy()
    y[..., :3] -= centre[..., 0, :]
    converged = np.zeros(y.shape[:-1], dtype=bool)
    iters = np.zeros(y.shape[:-1], dtype=np.int64)
    lam = np.full(y.shape[:-1], 1e-9)
    cost = _cost(a, rho, y, weights)
    eye = np.eye(4)
    for _ in range(max_iter):
        active = ~converged
        if not np.any(active):
            break
        h = line_of_sight_matrix(y[..., :3], a)
        pred = norm(y[..., None, :3] - a) + y[..., 3:4]
        res = rho - pred
        hw = h * weights[..., None]
        normal = at_b(hw, h)
        grad = at_v(hw, res)
        diag = np.diagonal(normal, axis1=-2, axis2=-1)
        damped = normal + lam[..., None, None] * (diag[..., None, :] * eye)
        with np.errstate(invalid="ignore", over="ignore"):
            step = solve(damped, grad)
        step = np.where(active[..., None] & np.isfinite(step), step, 0.0)
        trial = y + step
        new_cost = _cost(a, rho, trial, weights)
        accept = active & (new_cost <= cost)
        y = np.where(accept[..., None], trial, y)
        cost = np.where(accept, new_cost, cost)
        lam = np.where(accept, np.maximum(lam * 0.1, 1e-12), np.minimum(lam * 10.0, 1e12))
        iters = iters + active
        small = np.max(np.abs(step), axis=-1) < tol_m
        converged = converged | (active & small) | (active & (cost == 0.0))
    y[..., :3] += centre[..., 0, :]
    return y, converged, iters
