"""The centralised cooperative smoother: a sliding-window factor graph on GTSAM's iSAM2.

The leader gathers every epoch's measurements of the whole formation (every
pair's range, every UAV's GNSS when it has one, baro and inertial
displacement: emulator.coop.network) and keeps one factor graph over the
last ``window_s`` seconds of every UAV's position ``x_i(t)`` and inertial
velocity bias ``u_i(t)``:

- range ``|x_i - x_j| = r_ij`` (GTSAM's RangeFactor3), sigma from the link;
- GNSS ``x_i = g_i`` (a prior, ``k`` per axis) while the UAV has it;
- baro ``height(x_i) = h_i`` (a custom factor: the WGS-84 height, exactly,
  with the local up as its Jacobian);
- inertial ``x_i(t) - x_i(t - dt) + dt u_i(t - dt) = d_i`` (custom, three
  keys, ``sigma_v dt`` per axis) and the bias's Gauss-Markov step
  ``u_i(t) = a u_i(t - dt)`` (custom, ``sigma_u sqrt(1 - a^2)``).

The graph is solved incrementally by iSAM2 (Kaess et al., "iSAM2:
Incremental smoothing and mapping using the Bayes tree", IJRR 31(2), 2012)
inside GTSAM's IncrementalFixedLagSmoother, which marginalises the
variables older than the window into a prior on the rest (Dellaert & Kaess,
"Factor graphs for robot perception", Foundations and Trends in Robotics
6(1-2), 2017, sec. 5). Each epoch it answers every UAV's position at that
epoch with its marginal covariance (the filtered estimate of the window's
MAP solution); :meth:`FactorGraphSmoother.smoothed` gives the window's
older epochs, which later measurements have improved.

No clock states: two-way ranging (the double-sided exchange of
emulator.node.twr) cancels every clock's offset, so a clock would be
unobservable and is left out; one-way pseudo-ranges between members would
need one per UAV.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from emulator.coop.ci import FilterStart
from emulator.coop.network import NetworkEpoch, NetworkFix
from emulator.models.inertial import MODELLED, InertialConfig
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation_one
from emulator.truth.portable import norm
from protocol.extras import require

__all__ = ["DEFAULT_WINDOW_S", "FactorGraphSmoother", "gtsam_module"]

F64 = NDArray[np.float64]

#: the window of the graph, s: ten epochs at the frame rate. The estimate of the
#: newest epoch is the same with 1, 2 or 5 s on the paper's formation (the window's
#: older epochs improve with a longer one), and the update's cost grows with it
DEFAULT_WINDOW_S = 1.0


def gtsam_module() -> Any:
    """GTSAM, or a MissingExtraError saying how to install it."""
    return require("gtsam", "coop")


def _baro_error(height: float, at: F64) -> Any:
    """height(x) - ``height``: the WGS-84 height to second order about ``at`` (the UAV's
    dead-reckoned guess, centimetres from it): ``h0 + n.d + (|d|^2 - (n.d)^2) / 2 r``
    with n the up at ``at`` and r its distance from the centre; the third-order rest is
    |d|^3 / r^2, 1e-14 m a metre away. One geodetic conversion a factor, not one a call."""
    _, _, h0 = ecef2geodetic_rad(at)
    base = float(h0) - height
    up = enu_rotation_one(at)[2]
    inv_2r = 0.5 / float(norm(at))
    ax, ay, az = (float(v) for v in at)
    ux, uy, uz = (float(v) for v in up)

    def error(this: Any, values: Any, jac: list[F64] | None) -> F64:
        x, y, z = values.atPoint3(this.keys()[0])
        dx, dy, dz = x - ax, y - ay, z - az
        nd = ux * dx + uy * dy + uz * dz
        if jac is not None:  # n + (d - n (n.d)) / r
            jac[0] = np.array([[ux + 2.0 * inv_2r * (dx - ux * nd),
                                uy + 2.0 * inv_2r * (dy - uy * nd),
                                uz + 2.0 * inv_2r * (dz - uz * nd)]])  # fmt: skip
        return np.array([base + nd + inv_2r * (dx * dx + dy * dy + dz * dz - nd * nd)])

    return error


def _inertial_error(disp: F64, dt: float) -> Any:
    eye = np.eye(3)

    def error(this: Any, values: Any, jac: list[F64] | None) -> F64:
        k0, k1, ku = this.keys()
        x0, x1, u0 = values.atPoint3(k0), values.atPoint3(k1), values.atPoint3(ku)
        if jac is not None:
            jac[0], jac[1], jac[2] = -eye, eye, dt * eye
        return np.asarray(x1 - x0 + dt * u0 - disp)

    return error


def _bias_error(a: float) -> Any:
    eye = np.eye(3)

    def error(this: Any, values: Any, jac: list[F64] | None) -> F64:
        k0, k1 = this.keys()
        u0, u1 = values.atPoint3(k0), values.atPoint3(k1)
        if jac is not None:
            jac[0], jac[1] = -a * eye, eye
        return np.asarray(u1 - a * u0)

    return error


class FactorGraphSmoother:
    """Every UAV's position, centrally, by a sliding-window factor graph (module text)."""

    def __init__(
        self,
        motion: InertialConfig | None = None,
        *,
        window_s: float = DEFAULT_WINDOW_S,
        start: FilterStart | None = None,
        relinearize_threshold: float = 0.5,
        covariance_every: int = 1,
    ) -> None:
        if not window_s > 0.0:
            raise ValueError(f"window_s: expected > 0, got {window_s}")
        if covariance_every < 1:
            raise ValueError(f"covariance_every: expected at least 1, got {covariance_every}")
        #: the marginal covariances every this many epochs (the rest reuse the last)
        self.covariance_every = covariance_every
        self._cov: tuple[int, F64] | None = None
        self.gtsam = gtsam_module()
        self.motion = motion or MODELLED
        self.window_s = window_s
        self.start = start
        params = self.gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = 1
        self._smoother = self.gtsam.IncrementalFixedLagSmoother(window_s, params)
        self._k = 0
        self._n = 0
        self._last: tuple[F64, F64] | None = None  # (N, 3) positions, (N, 3) biases
        #: (epoch index, t_s) of the epochs still in the window
        self._times: list[tuple[int, float]] = []

    def _x(self, k: int, i: int) -> int:
        return int(self.gtsam.symbol("x", k * self._n + i))

    def _u(self, k: int, i: int) -> int:
        return int(self.gtsam.symbol("u", k * self._n + i))

    def _iso(self, dim: int, sigma: float) -> Any:
        return self.gtsam.noiseModel.Isotropic.Sigma(dim, sigma)

    def _start(self, graph: Any, epoch: NetworkEpoch) -> tuple[F64, F64]:
        """The first epoch: its GNSS (or the start) and a prior on every bias."""
        g, n, have = self.gtsam, epoch.n, ~epoch.denied
        if self.start is None and not have.all():
            raise ValueError(
                "FactorGraphSmoother: a UAV has no GNSS at the first epoch and no start"
            )
        guess = self.start.position_ecef_m if self.start is not None else 0.0
        p0 = np.where(have[:, None], epoch.gnss_ecef_m, guess)
        for i in range(n):
            if not have[i] and self.start is not None:
                sigma = self._iso(3, self.start.sigma_m)
                graph.add(g.PriorFactorPoint3(self._x(0, i), p0[i], sigma))
            sigma = self._iso(3, self.motion.bias_sigma_mps)
            graph.add(g.PriorFactorPoint3(self._u(0, i), np.zeros(3), sigma))
        return p0, np.zeros((n, 3))

    def _motion(self, graph: Any, epoch: NetworkEpoch) -> tuple[F64, F64]:
        """The inertial and bias factors from the last epoch; the dead-reckoned guess."""
        assert self._last is not None
        g, m, k = self.gtsam, self.motion, self._k
        p_prev, u_prev = self._last
        dt = epoch.dt_s
        a = m.decay(dt)
        disp = np.where(np.isfinite(epoch.displacement_m), epoch.displacement_m, 0.0)
        s_d = self._iso(3, max(float(np.sqrt(m.displacement_var(dt))), 1e-9))
        s_u = self._iso(3, max(float(np.sqrt(m.bias_drive_var(dt))), 1e-12))
        for i in range(epoch.n):
            keys = [self._x(k - 1, i), self._x(k, i), self._u(k - 1, i)]
            graph.add(g.CustomFactor(s_d, keys, _inertial_error(disp[i], dt)))
            graph.add(g.CustomFactor(s_u, [self._u(k - 1, i), self._u(k, i)], _bias_error(a)))
        return p_prev + disp - dt * u_prev, a * u_prev

    def _measurements(self, graph: Any, epoch: NetworkEpoch, guess: F64) -> None:
        """This epoch's GNSS, baro and range factors."""
        g, k, have = self.gtsam, self._k, ~epoch.denied
        for i in range(epoch.n):
            xk = self._x(k, i)
            if have[i]:
                sigma = self._iso(3, max(float(epoch.gnss_sigma_m[i]), 1e-6))
                graph.add(g.PriorFactorPoint3(xk, epoch.gnss_ecef_m[i], sigma))
            if np.isfinite(epoch.baro_m[i]):
                error = _baro_error(float(epoch.baro_m[i]), guess[i])
                graph.add(g.CustomFactor(self._iso(1, epoch.baro_sigma_m), [xk], error))
        for q, (i, j) in enumerate(epoch.pairs):
            r = float(epoch.range_m[q])
            if np.isfinite(r):
                sigma = self._iso(1, max(float(epoch.range_sigma_m[q]), 1e-6))
                graph.add(g.RangeFactor3(self._x(k, int(i)), self._x(k, int(j)), r, sigma))

    def step(self, epoch: NetworkEpoch) -> NetworkFix:
        g = self.gtsam
        if epoch.range_m.ndim != 1:
            raise ValueError("FactorGraphSmoother takes one formation (no batch axis)")
        n, k = epoch.n, self._k
        self._n = self._n or n
        graph = g.NonlinearFactorGraph()
        p0, u0 = self._start(graph, epoch) if self._last is None else self._motion(graph, epoch)
        self._measurements(graph, epoch, p0)
        values = g.Values()
        stamps = g.FixedLagSmootherKeyTimestampMap()
        for i in range(n):
            xk, uk = self._x(k, i), self._u(k, i)
            values.insert(xk, p0[i])
            values.insert(uk, u0[i])
            stamps.insert((xk, epoch.t_s))
            stamps.insert((uk, epoch.t_s))
        self._smoother.update(graph, values, stamps)
        est = self._smoother.calculateEstimate()
        pos = np.array([est.atPoint3(self._x(k, i)) for i in range(n)])
        bias = np.array([est.atPoint3(self._u(k, i)) for i in range(n)])
        if self._cov is None or k - self._cov[0] >= self.covariance_every:
            cov = np.array([self._smoother.marginalCovariance(self._x(k, i)) for i in range(n)])
            self._cov = (k, cov)
        age, cov = k - self._cov[0], self._cov[1]
        self._last = (pos, bias)
        self._times = [(kk, t) for kk, t in self._times if t > epoch.t_s - self.window_s]
        self._times.append((k, epoch.t_s))
        self._k += 1
        return NetworkFix(pos, cov, age)

    def smoothed(self) -> dict[float, F64]:
        """The window's epochs now, by sim time: (N, 3) positions each (later ranges in)."""
        est = self._smoother.calculateEstimate()
        out: dict[float, F64] = {}
        for k, t in self._times:
            if est.exists(self._x(k, 0)):
                out[t] = np.array([est.atPoint3(self._x(k, i)) for i in range(self._n)])
        return out
