"""An extended Kalman filter for the leader: position, velocity, inertial bias, clock.

State (11), ECEF, in metres and seconds::

    x = [p (3), v (3), u (3), b, d]

p the leader's position, v its velocity, u the inertial sensor's velocity
bias (a first-order Gauss-Markov process, emulator.models.inertial), b = c dt
the clock bias and d = c d(dt)/dt its drift.

Process (over dt): p += v dt, v a white-acceleration random walk of spectral
density ``accel_psd`` (m^2/s^3), u decays as exp(-dt / tau), and (b, d) the
two-state clock of :mod:`emulator.devices.clock` with Allan parameters h0
and h-2: Q = c^2 [[q1 dt + q2 dt^3 / 3, q2 dt^2 / 2], [q2 dt^2 / 2, q2 dt]],
q1 = h0 / 2, q2 = 2 pi^2 h-2 (Brown & Hwang, sec. 9.3), plus the random
walk of the drift given by ``drift_walk_mps_per_sqrt_s`` (the filter's
allowance for frequency changes the oscillator model does not have).

Measurements, each a scalar update at its own epoch (Joseph form, so the
covariance stays symmetric and positive): a one-way range
``|p - a| + b``, a two-way range ``|p - a|``, a baro height ``height(p)``,
and the inertial velocity ``v + u`` (three scalars). Every update returns
its normalised innovation squared (NIS, chi-square with 1 degree of
freedom when the filter is consistent); NEES needs the truth and is
computed by whoever has it (the study: ``emulator.study.navigation``).

Clock jumps: :meth:`Ekf.clock_jump` checks a frame's one-way innovations
before they are used. When their sum of squares is far outside its
chi-square band but the innovations minus their common mean are not, the
clock stepped: the bias takes the mean innovation and its variance grows
by the mean squared, so one frame relearns it instead of the filter's
slow clock dynamics.

Batched over one leading axis (B,) of independent filters (the study's
seeds); the flight software runs B = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.snapshot.integrity import chi2_ppf_of
from emulator.models.inertial import MODELLED, InertialConfig
from emulator.models.kalman import scalar_update
from emulator.truth.geodesy import ecef2geodetic_rad, enu_basis
from emulator.truth.portable import matvec, norm, outer_sandwich, quad_form
from protocol.units import C_MPS

__all__ = ["N_STATE", "Ekf", "EkfConfig"]

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]

N_STATE = 11
P_, V_, U_, B_, D_ = slice(0, 3), slice(3, 6), slice(6, 9), 9, 10

#: A clock jump is declared when a frame's NIS passes this quantile and,
#: its common mean removed, stays below it.
JUMP_QUANTILE = 1.0 - 1e-6
#: A common offset is told from one bad range with two ranges or more.
JUMP_MIN_RANGES = 2


class OscillatorModel(Protocol):
    """The leader's oscillator as the filter models it (emulator.devices.config.ClockConfig)."""

    @property
    def allan(self) -> tuple[float, float]: ...


@dataclass(frozen=True)
class EkfConfig:
    """The filter's models: its process noise and its priors."""

    #: white acceleration, m^2/s^3: the paper's flight is gentle (NEES in its 95% band
    #: over the whole flight at 0.03; 0.1 gives 94%, 1.0 63%: NAVIGATION.md)
    accel_psd: float = 0.03
    #: the oscillator's Allan parameters (ClockConfig.allan)
    h0: float = 0.0
    h_minus2: float = 0.0
    #: random walk of the clock drift the filter allows, m/s per sqrt(s)
    drift_walk_mps_per_sqrt_s: float = 0.01
    #: the inertial velocity's model: white noise per axis and its bias (Gauss-Markov)
    inertial: InertialConfig = MODELLED
    #: priors of the first fix's clock drift, m/s (1 ppm is 300 m/s)
    drift_prior_mps: float = 30.0

    @classmethod
    def for_sensors(cls, clock: OscillatorModel, inertial: InertialConfig) -> EkfConfig:
        """The filter's models of the leader's oscillator and inertial sensor, as configured
        (the velocity's white noise floored: :meth:`InertialConfig.floored`)."""
        h0, hm2 = clock.allan
        return cls(h0=h0, h_minus2=hm2, inertial=inertial.floored())

    def __post_init__(self) -> None:
        for name in ("accel_psd", "drift_prior_mps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"EkfConfig.{name}: expected > 0, got {getattr(self, name)}")
        if not self.inertial.velocity_sigma_mps > 0.0:
            got = self.inertial.velocity_sigma_mps
            raise ValueError(f"EkfConfig.inertial.velocity_sigma_mps: expected > 0, got {got}")
        for name in ("h0", "h_minus2", "drift_walk_mps_per_sqrt_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"EkfConfig.{name}: expected >= 0, got {getattr(self, name)}")


def _transition(cfg: EkfConfig, dt: F64) -> tuple[F64, F64]:
    """F (B, 11, 11) and Q (B, 11, 11) over steps dt (B,)."""
    nb = dt.shape[0]
    f = np.broadcast_to(np.eye(N_STATE), (nb, N_STATE, N_STATE)).copy()
    q = np.zeros((nb, N_STATE, N_STATE))
    i3 = np.arange(3)
    f[:, i3, 3 + i3] = dt[:, None]
    decay = cfg.inertial.decay(dt)
    f[:, 6 + i3, 6 + i3] = decay[:, None]
    f[:, B_, D_] = dt
    qa = cfg.accel_psd
    dt3 = dt * dt * dt
    q[:, i3, i3] = (qa * dt3 / 3.0)[:, None]
    q[:, i3, 3 + i3] = q[:, 3 + i3, i3] = (qa * dt**2 / 2.0)[:, None]
    q[:, 3 + i3, 3 + i3] = (qa * dt)[:, None]
    q[:, 6 + i3, 6 + i3] = cfg.inertial.bias_drive_var(dt)[:, None]
    q1, q2 = cfg.h0 / 2.0, 2.0 * math.pi * math.pi * cfg.h_minus2
    c2 = C_MPS**2
    q[:, B_, B_] = c2 * (q1 * dt + q2 * dt3 / 3.0)
    q[:, B_, D_] = q[:, D_, B_] = c2 * q2 * dt**2 / 2.0
    q[:, D_, D_] = c2 * q2 * dt + cfg.drift_walk_mps_per_sqrt_s**2 * dt
    return f, q


class Ekf:
    """B independent filters, stepped together."""

    def __init__(self, config: EkfConfig, x0: ArrayLike, p0: ArrayLike, t0_s: ArrayLike) -> None:
        self.config = config
        self.x = np.array(x0, dtype=float, ndmin=2)
        self.p = np.array(p0, dtype=float, ndmin=3)
        self.t_s = np.broadcast_to(np.asarray(t0_s, dtype=float), self.x.shape[:1]).copy()
        if self.x.shape[1:] != (N_STATE,) or self.p.shape[1:] != (N_STATE, N_STATE):
            raise ValueError(f"x0 must be (B, {N_STATE}) and p0 (B, {N_STATE}, {N_STATE})")

    @classmethod
    def start(
        cls,
        config: EkfConfig,
        position: ArrayLike,
        bias_m: ArrayLike,
        covariance: ArrayLike,
        velocity: ArrayLike,
        t0_s: ArrayLike,
    ) -> Ekf:
        """From a first snapshot fix: position (B, 3), bias (B,), their joint covariance
        (B, 4, 4) in (x, y, z, b) (the along-track error and the bias of a one-way
        fix are nearly one unknown: starting them independent would make the filter
        believe it knows both), and the inertial velocity (B, 3)."""
        pos = np.array(position, dtype=float, ndmin=2)
        nb = pos.shape[0]
        x = np.zeros((nb, N_STATE))
        x[:, P_] = pos
        x[:, V_] = np.asarray(velocity, dtype=float)
        x[:, B_] = np.asarray(bias_m, dtype=float)
        p = np.zeros((nb, N_STATE, N_STATE))
        cov = np.asarray(covariance, dtype=float)
        idx = np.array([0, 1, 2, B_])
        p[:, idx[:, None], idx[None, :]] = cov
        i3 = np.arange(3)
        sb2 = config.inertial.bias_sigma_mps**2
        # v = z - u - noise: its error is the bias's, negated, plus the noise
        p[:, 3 + i3, 3 + i3] = config.inertial.velocity_sigma_mps**2 + sb2
        p[:, 6 + i3, 6 + i3] = max(sb2, 1e-12)
        p[:, 3 + i3, 6 + i3] = p[:, 6 + i3, 3 + i3] = -sb2
        p[:, D_, D_] = config.drift_prior_mps**2
        return cls(config, x, p, t0_s)

    # -- time ----------------------------------------------------------------------

    def predict(self, t_s: ArrayLike) -> None:
        """Propagate every filter to time ``t_s`` (B,) or scalar (never backwards)."""
        t = np.broadcast_to(np.asarray(t_s, dtype=float), self.t_s.shape)
        dt = np.maximum(t - self.t_s, 0.0)
        if not np.any(dt > 0.0):
            return
        f, q = _transition(self.config, dt)
        self.x = matvec(f, self.x)
        self.p = outer_sandwich(f, self.p) + q
        self.t_s = np.maximum(self.t_s, t)

    # -- measurements ----------------------------------------------------------------

    def _update(self, h: F64, innovation: F64, var: F64, use: B8) -> F64:
        """Scalar update with rows h (B, 11), innovation (B,), variance (B,); NIS (B,)."""
        self.x, self.p, nis = scalar_update(self.x, self.p, h, innovation, var, use)
        return nis

    def range_rows(self, anchor: F64, one_way: bool) -> tuple[F64, F64]:
        """Predicted range (B,) and its row (B, 11) to anchors (B, 3)."""
        d = self.x[:, P_] - anchor
        r = norm(d)
        h = np.zeros_like(self.x)
        h[:, P_] = d / r[:, None]
        if one_way:
            h[:, B_] = 1.0
            return r + self.x[:, B_], h
        return r, h

    def update_range(
        self,
        anchor: ArrayLike,
        z_m: ArrayLike,
        sigma_m: ArrayLike,
        *,
        one_way: bool,
        use: ArrayLike = True,
        gate: float | None = None,
    ) -> F64:
        """A range to ``anchor`` (B, 3): one-way (with the bias) or two-way; NIS (B,).

        ``gate``: a range whose NIS (before the update) passes it is not used
        (its NIS comes back NaN): the filter's integrity check of one range.
        """
        a = np.asarray(anchor, dtype=float)
        pred, h = self.range_rows(a, one_way)
        nu = np.asarray(z_m, dtype=float) - pred
        var = np.broadcast_to(np.asarray(sigma_m, dtype=float) ** 2, nu.shape)
        ok = np.broadcast_to(np.asarray(use, dtype=bool), nu.shape)
        if gate is not None:
            s = quad_form(h, self.p) + var
            ok = ok & (nu**2 / s <= gate)
        return self._update(h, nu, var, ok)

    def update_height(self, z_m: ArrayLike, sigma_m: ArrayLike) -> F64:
        """A baro height above the ellipsoid (B,); NIS (B,)."""
        phi, lam, hgt = ecef2geodetic_rad(self.x[:, P_])
        up = enu_basis(phi, lam)[2]
        h = np.zeros_like(self.x)
        h[:, P_] = up
        nu = np.asarray(z_m, dtype=float) - hgt
        var = np.broadcast_to(np.asarray(sigma_m, dtype=float) ** 2, nu.shape)
        return self._update(h, nu, var, np.ones(nu.shape, dtype=bool))

    def update_clock(self, z_m: ArrayLike, sigma_m: ArrayLike) -> F64:
        """A measurement of the clock bias itself (B,), m; NIS (B,)."""
        h = np.zeros_like(self.x)
        h[:, B_] = 1.0
        nu = np.asarray(z_m, dtype=float) - self.x[:, B_]
        var = np.broadcast_to(np.asarray(sigma_m, dtype=float) ** 2, nu.shape)
        return self._update(h, nu, var, np.ones(nu.shape, dtype=bool))

    def update_velocity(self, z_mps: ArrayLike, sigma_mps: float) -> F64:
        """The inertial velocity (B, 3) = v + u + noise; the sum of the three NIS (B,)."""
        z = np.asarray(z_mps, dtype=float)
        total = np.zeros(z.shape[0])
        var = np.full(z.shape[0], sigma_mps**2)
        for axis in range(3):
            h = np.zeros_like(self.x)
            h[:, 3 + axis] = 1.0
            h[:, 6 + axis] = 1.0
            nu = z[:, axis] - self.x[:, 3 + axis] - self.x[:, 6 + axis]
            total = total + self._update(h, nu, var, np.ones(z.shape[0], dtype=bool))
        return total

    def clock_jump(self, anchors: F64, rho: F64, sigma: F64, present: B8) -> B8:
        """Check a frame's one-way ranges (B, n) for a clock jump; absorb it. Which jumped (B,)."""
        nu = np.full(rho.shape, np.nan)
        s = np.full(rho.shape, np.nan)
        for i in range(rho.shape[1]):
            pred, h = self.range_rows(anchors[:, i], one_way=True)
            nu[:, i] = rho[:, i] - pred
            s[:, i] = quad_form(h, self.p) + sigma[:, i] ** 2
        m = present.sum(axis=1)
        nu0 = np.where(present, nu, 0.0)
        w = np.where(present, 1.0 / s, 0.0)
        mean = np.sum(w * nu0, axis=1) / np.maximum(np.sum(w, axis=1), 1e-300)
        nis = np.sum(w * nu0**2, axis=1)
        nis_rest = np.sum(w * (nu0 - mean[:, None] * present) ** 2, axis=1)
        big = chi2_ppf_of(JUMP_QUANTILE, np.maximum(m, 1))
        rest = chi2_ppf_of(JUMP_QUANTILE, np.maximum(m - 1, 1))
        jumped = (m >= JUMP_MIN_RANGES) & (nis > big) & (nis_rest < rest)
        self.x[:, B_] = np.where(jumped, self.x[:, B_] + mean, self.x[:, B_])
        self.p[:, B_, B_] = np.where(jumped, self.p[:, B_, B_] + mean**2, self.p[:, B_, B_])
        return np.asarray(jumped, dtype=bool)

    # -- results ---------------------------------------------------------------------

    @property
    def position(self) -> F64:
        return self.x[:, P_]

    @property
    def position_cov(self) -> F64:
        return self.p[:, P_, P_]
