"""Height-aided snapshot fix: pseudo-ranges and a barometric height, weighted least squares.

The measurements: one-way pseudo-ranges ``rho_i = |p - a_i| + b`` (sigma_i)
and the leader's barometric height ``h = height(p)`` above the WGS-84
ellipsoid (sigma_h). The height fixes what the formation's geometry cannot
(the paper's formation at one height has VDOP ~3000, and with the leader
inside it the two roots of the range equations mirror through its plane):
the estimate minimises ``sum_i (rho_i - |p - a_i| - b)^2 / sigma_i^2 + (h -
height(p))^2 / sigma_h^2`` by Levenberg-Marquardt damped Gauss-Newton
(Marquardt 1963), with d height / dp the ellipsoid's normal at p. Its
covariance at the solution is the Cramér-Rao bound of the set
(:mod:`emulator.fix.snapshot.bounds`). Batched over leading epoch axes.

Shapes: anchors (..., n, 3) ECEF m; rho (..., n) m; height (...) m.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.snapshot.dop import safe_inv
from emulator.truth.geodesy import ecef2geodetic_rad, enu_basis
from emulator.truth.portable import at_b, at_v, gram, matvec, norm

__all__ = ["HeightFix", "best_of", "centre_start", "height_aided", "select", "start_at_height"]

F64 = NDArray[np.float64]

_MAX_ITER = 200
_TOL_M = 1e-7
_RTOL_COST = 1e-12
_LAMBDA0, _LAMBDA_MIN, _LAMBDA_MAX = 1e-9, 1e-12, 1e12


@dataclass(frozen=True)
class HeightFix:
    """The height-aided fix of each epoch, with its covariance (x, y, z, b) ECEF m^2."""

    position: F64  # (..., 3)
    bias: F64  # (...)
    covariance: F64  # (..., 4, 4)
    converged: NDArray[np.bool_]  # (...)
    iterations: NDArray[np.int64]  # (...)
    residual_rms_m: F64  # (...) of the range residuals
    cost: F64  # (...) the weighted sum of squared residuals, baro included


def _up_and_height(p: F64) -> tuple[F64, F64]:
    phi, lam, h = ecef2geodetic_rad(p)
    return enu_basis(phi, lam)[2], h


def _residuals(a: F64, rho: F64, height: F64, y: F64, centre: F64) -> tuple[F64, F64, F64]:
    """Range residuals (..., n), height residual (...), up (..., 3) at y."""
    d = y[..., None, :3] - a
    pred = norm(d) + y[..., 3:4]
    up, h = _up_and_height(y[..., :3] + centre)
    return rho - pred, height - h, up


def start_at_height(
    position: ArrayLike,
    bias: ArrayLike,
    height_m: ArrayLike,
    fallback: ArrayLike,
    max_offset_m: float = 2_000.0,
) -> F64:
    """A start (..., 4) for :func:`height_aided`: ``position`` moved along its up to ``height_m``.

    A one-way closed-form fix on a flat formation can be off by kilometres in
    height (VDOP ~3000), and from there least squares may settle in a false
    minimum; at the baro's height it starts in the right valley. Where the
    closed form has no answer (NaN) or one further than ``max_offset_m`` from
    ``fallback`` (..., 3), the members' centre say (complex roots on noisy data
    can land hundreds of kilometres away), the start is the fallback with bias 0
    (the bias is linear in the ranges: the first step finds it).
    """
    p = np.asarray(position, dtype=float)
    b = np.asarray(bias, dtype=float)
    back = np.asarray(fallback, dtype=float)
    with np.errstate(invalid="ignore"):
        near = norm(p - back) <= max_offset_m
    ok = np.all(np.isfinite(p), axis=-1) & np.isfinite(b) & near
    p = np.where(ok[..., None], p, back)
    up, h = _up_and_height(p)
    p = p + (np.asarray(height_m, dtype=float) - h)[..., None] * up
    return np.concatenate([p, np.where(ok, b, 0.0)[..., None]], axis=-1)


def centre_start(
    anchors: ArrayLike, rho: ArrayLike, height_m: ArrayLike, *, with_bias: bool
) -> F64:
    """A start (..., 4) at the members' centre moved to the baro's height; the bias that
    fits it (one-way) or 0. With the leader inside the formation it is next to the leader."""
    a = np.asarray(anchors, dtype=float)
    c = a.mean(axis=-2)
    up, h = _up_and_height(c)
    p = c + (np.asarray(height_m, dtype=float) - h)[..., None] * up
    b = np.zeros(p.shape[:-1])
    if with_bias:
        b = np.mean(np.asarray(rho, dtype=float) - norm(a - p[..., None, :]), axis=-1)
    return np.concatenate([p, b[..., None]], axis=-1)


def _cost(r: F64, rh: F64, w: F64, wh: F64) -> F64:
    return np.asarray(np.sum(w * r * r, axis=-1) + wh * rh * rh)


def height_aided(
    anchors: ArrayLike,
    rho: ArrayLike,
    height_m: ArrayLike,
    *,
    sigma_range_m: ArrayLike,
    sigma_height_m: ArrayLike,
    start: ArrayLike,
    with_bias: bool = True,
) -> HeightFix:
    """Solve position and clock bias from pseudo-ranges and a height, from ``start (..., 4)``.

    ``start`` is (x, y, z, b) near the answer: a closed-form fix, or the previous
    one carried forward; its height need not be right (the baro pulls it in).
    ``with_bias=False``: two-way ranges (``rho_i = |p - a_i|``), the bias held at
    start's (0) and not estimated; the covariance's bias row and column are 0.
    ``sigma_height_m`` = inf: no baro (its row has no weight).
    """
    n_state = 4 if with_bias else 3
    a_abs = np.asarray(anchors, dtype=float)
    lead = a_abs.shape[:-2]
    n = a_abs.shape[-2]
    a_abs = a_abs.reshape(-1, n, 3)
    count = a_abs.shape[0]
    r = np.broadcast_to(np.asarray(rho, dtype=float), (*lead, n)).reshape(count, n)
    hb = np.broadcast_to(np.asarray(height_m, dtype=float), lead).reshape(count)
    w = np.broadcast_to(1.0 / np.asarray(sigma_range_m, dtype=float) ** 2, (*lead, n))
    w = w.reshape(count, n)
    wh = np.broadcast_to(1.0 / np.asarray(sigma_height_m, dtype=float) ** 2, lead).reshape(count)
    centre = a_abs.mean(axis=-2)
    a = a_abs - centre[:, None, :]
    y = np.array(np.broadcast_to(np.asarray(start, dtype=float), (*lead, 4)), copy=True)
    y = y.reshape(count, 4)
    y[:, :3] -= centre
    converged = np.zeros(count, dtype=bool)
    iters = np.zeros(count, dtype=np.int64)
    lam = np.full(count, _LAMBDA0)
    res, res_h, up = _residuals(a, r, hb, y, centre)
    cost = _cost(res, res_h, w, wh)
    for _ in range(_MAX_ITER):
        idx = np.nonzero(~converged)[0]  # only the epochs still moving: a few stragglers
        if idx.size == 0:  # must not cost a pass over the whole batch each
            break
        state = (y[idx], res[idx], res_h[idx], up[idx], cost[idx], lam[idx])
        data = (a[idx], r[idx], hb[idx], w[idx], wh[idx], centre[idx])
        y[idx], res[idx], res_h[idx], up[idx], cost[idx], lam[idx], done = _lm_step(
            data, state, n_state
        )
        iters[idx] += 1
        converged[idx] = done
    h = _jacobian(a, y, up)[..., :n_state]
    wk = np.concatenate([w, wh[:, None]], axis=-1)
    cov = safe_inv(gram(h, wk))
    if not with_bias:  # the bias was not estimated: pad its row and column with 0
        cov = np.pad(cov, [(0, 0), (0, 1), (0, 1)])
    y[:, :3] += centre
    return HeightFix(
        position=y[:, :3].reshape(*lead, 3),
        bias=y[:, 3].reshape(lead),
        covariance=cov.reshape(*lead, 4, 4),
        converged=converged.reshape(lead),
        iterations=iters.reshape(lead),
        residual_rms_m=np.sqrt(np.mean(res**2, axis=-1)).reshape(lead),
        cost=cost.reshape(lead),
    )


def _lm_step(
    data: tuple[F64, F64, F64, F64, F64, F64],
    state: tuple[F64, F64, F64, F64, F64, F64],
    n_state: int,
) -> tuple[F64, F64, F64, F64, F64, F64, NDArray[np.bool_]]:
    """One damped Gauss-Newton step of the epochs in ``state``; and which converged."""
    a, r, hb, w, wh, centre = data
    y, res, res_h, up, cost, lam = state
    h = _jacobian(a, y, up)[..., :n_state]
    wk = np.concatenate([w, wh[:, None]], axis=-1)
    rk = np.concatenate([res, res_h[:, None]], axis=-1)
    hw = h * wk[..., None]
    normal = at_b(hw, h)
    grad = at_v(hw, rk)
    diag = np.diagonal(normal, axis1=-2, axis2=-1)
    damped = normal + lam[:, None, None] * (diag[:, None, :] * np.eye(n_state))
    step = matvec(safe_inv(damped), grad)
    if n_state == 3:  # noqa: PLR2004 - no bias: its step is 0
        step = np.concatenate([step, np.zeros((step.shape[0], 1))], axis=-1)
    step = np.where(np.isfinite(step), step, 0.0)
    trial = y + step
    t_res, t_res_h, t_up = _residuals(a, r, hb, trial, centre)
    new_cost = _cost(t_res, t_res_h, w, wh)
    accept = new_cost <= cost
    # or the cost no longer moves: in a flat valley the steps shrink slower than the cost
    flat = accept & (cost - new_cost <= _RTOL_COST * cost)
    lam = np.where(accept, np.maximum(lam * 0.1, _LAMBDA_MIN), np.minimum(lam * 10, _LAMBDA_MAX))
    return (
        np.where(accept[:, None], trial, y),
        np.where(accept[:, None], t_res, res),
        np.where(accept, t_res_h, res_h),
        np.where(accept[:, None], t_up, up),
        np.where(accept, new_cost, cost),
        lam,
        flat | (np.max(np.abs(step), axis=-1) < _TOL_M),
    )


def select(fixes: list[HeightFix], pick: NDArray[np.int64]) -> HeightFix:
    """Per epoch, the fix ``fixes[pick]`` (``pick`` of the epochs' shape)."""

    def choose(name: str) -> NDArray[Any]:
        vals = [np.asarray(getattr(f, name)) for f in fixes]
        out = np.array(vals[0], copy=True)
        for j, v in enumerate(vals[1:], start=1):
            m = pick == j
            out[m] = v[m]
        return out

    return HeightFix(**{f.name: choose(f.name) for f in dataclasses.fields(HeightFix)})


def best_of(fixes: list[HeightFix]) -> HeightFix:
    """Per epoch, the fix of least cost among solutions from different starts."""
    costs = np.stack([np.where(np.isfinite(f.cost), f.cost, np.inf) for f in fixes])
    return select(fixes, np.argmin(costs, axis=0))


def _jacobian(a: F64, y: F64, up: F64) -> F64:
    """Rows (..., n + 1, 4): the unit lines of sight and 1 for the bias; the up and 0."""
    d = y[..., None, :3] - a
    los = d / norm(d)[..., None]
    ranges = np.concatenate([los, np.ones((*los.shape[:-1], 1))], axis=-1)
    height = np.concatenate([up, np.zeros((*up.shape[:-1], 1))], axis=-1)[..., None, :]
    return np.concatenate([ranges, height], axis=-2)


def covariance_at(
    anchors: ArrayLike,
    position: ArrayLike,
    *,
    sigma_range_m: ArrayLike,
    sigma_height_m: ArrayLike,
    with_bias: bool = True,
    up: ArrayLike | None = None,
) -> F64:
    """The covariance (..., 4, 4) of the ranges and the height linearised at ``position``
    (..., 3): the Cramér-Rao bound of the measurement set there (inf where singular).
    ``up``: the local vertical (..., 3) if known (default: the ellipsoid's there)."""
    a_abs = np.asarray(anchors, dtype=float)
    p = np.asarray(position, dtype=float)
    centre = a_abs.mean(axis=-2)
    up = _up_and_height(p)[0] if up is None else np.asarray(up, dtype=float)
    y = np.concatenate([p - centre, np.zeros((*p.shape[:-1], 1))], axis=-1)
    n_state = 4 if with_bias else 3
    h = _jacobian(a_abs - centre[..., None, :], y, up)[..., :n_state]
    w = np.broadcast_to(1.0 / np.asarray(sigma_range_m, dtype=float) ** 2, a_abs.shape[:-1])
    wh = np.broadcast_to(1.0 / np.asarray(sigma_height_m, dtype=float) ** 2, p.shape[:-1])
    cov = safe_inv(gram(h, np.concatenate([w, wh[..., None]], axis=-1)))
    if not with_bias:
        pad = [(0, 0)] * (cov.ndim - 2) + [(0, 1), (0, 1)]
        cov = np.pad(cov, pad)
    return cov
