"""The steps every cooperative filter of one UAV makes, on arrays of any leading axes.

A UAV's state is ``x = [p (3), u (3)]`` (ECEF position, inertial velocity
bias) with covariance ``P (6, 6)``: :func:`start_state` starts it,
:func:`predict` moves it over an epoch with the inertial displacement (the
model's step, emulator.models.inertial), :func:`own_sensors` takes its own
GNSS fix and baro height (emulator.models.kalman's scalar update). Covariance
intersection (emulator.coop.ci) and dead reckoning
(emulator.coop.dead_reckoning) are made of them.

Only bit-portable arithmetic (emulator.truth.portable).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emulator.models.inertial import InertialConfig
from emulator.models.kalman import scalar_update, symmetric
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation
from emulator.truth.portable import outer_sandwich

__all__ = ["own_sensors", "predict", "start_state"]

F64 = NDArray[np.float64]


def start_state(pos: F64, sigma_m: F64, motion: InertialConfig) -> tuple[F64, F64]:
    """Filters started at ``pos`` (..., 3) with ``sigma_m`` (...) per axis, their bias
    at 0 with its own variance: x (..., 6), P (..., 6, 6)."""
    x = np.zeros((*pos.shape[:-1], 6))
    x[..., :3] = pos
    p = np.zeros((*pos.shape[:-1], 6, 6))
    for a in range(3):
        p[..., a, a] = sigma_m**2
        p[..., 3 + a, 3 + a] = motion.bias_sigma_mps**2
    return x, p


def predict(x: F64, p: F64, d: F64, dt: float, motion: InertialConfig) -> tuple[F64, F64]:
    """The prediction over ``dt`` with the inertial displacement ``d`` (..., 3): the
    model's step (:meth:`~emulator.models.inertial.InertialConfig.transition`)."""
    f, q = motion.transition(dt)
    x = x.copy()
    x[..., :3] = x[..., :3] + d - dt * x[..., 3:]
    x[..., 3:] = f[3, 3] * x[..., 3:]
    return x, symmetric(outer_sandwich(np.broadcast_to(f, p.shape), p) + q)


def _update(x: F64, p: F64, h: F64, innov: F64, var: F64) -> tuple[F64, F64]:
    """One scalar update of every filter (emulator.models.kalman); ``var`` inf: no update."""
    x, p, _ = scalar_update(x, p, h, innov, var)
    return x, symmetric(p)


def own_sensors(
    x: F64, p: F64, gnss: F64, gnss_sigma: F64, baro: F64, baro_sigma: float
) -> tuple[F64, F64]:
    """The update with a UAV's own GNSS fix (..., 3; NaN: none) and baro height (...)."""
    var = np.where(np.isfinite(gnss).all(axis=-1), np.asarray(gnss_sigma) ** 2, np.inf)
    for a in range(3):
        h = np.zeros(x.shape)
        h[..., a] = 1.0
        x, p = _update(x, p, h, gnss[..., a] - x[..., a], var)
    _, _, height = ecef2geodetic_rad(x[..., :3])
    up = enu_rotation(x[..., :3])[..., 2, :]
    h = np.concatenate([up, np.zeros(up.shape)], axis=-1)
    var = np.where(np.isfinite(baro), np.full(height.shape, baro_sigma**2), np.inf)
    return _update(x, p, h, baro - height, var)
