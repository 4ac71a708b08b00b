"""The distributed cooperative filter: each UAV's own EKF, neighbours by covariance intersection.

Every UAV runs a filter of its own state ``x_i = [p_i (3), u_i (3)]`` (ECEF
position, inertial velocity bias; :class:`~emulator.fix.network.MotionModel`)
and broadcasts its estimate and covariance in its beacon. An epoch, for each
UAV, in this order:

1. predict with its inertial displacement: ``p += d - dt u``, ``u *= a``;
2. update with its own GNSS fix (three scalars, ``k^2`` each) unless denied,
   and with its baro height (the local up as the Jacobian);
3. take the neighbours' broadcasts (their estimates after step 2) and the
   ranges to them, and update with all of them at once.

Step 3 is where information would be counted twice: a neighbour's estimate
already holds what this UAV told it before, so the two are correlated by an
amount nobody knows. Covariance intersection (Julier & Uhlmann, "A
non-divergent estimation algorithm in the presence of unknown correlations",
ACC 1997) bounds the joint covariance of ``m + 1`` estimates whose
cross-covariances are unknown by ``diag(P_i / w_0, P_j1 / w_1, ...)`` with
the weights summing to 1; the range update on that joint state is then
consistent whatever the correlations (the construction of Carrillo-Arce et
al., "Decentralized multi-robot cooperative localization using covariance
intersection", IROS 2013). Here the neighbours share ``1 - w_0`` equally and
``w_0`` is chosen from a fixed grid to minimise the trace of the posterior
position covariance. ``intersection = False`` treats the neighbours as
independent instead (the naive filter): it is shown for contrast, as
overconfident as the correlations are strong.

Arrays carry any leading batch axes (independent formations: the study's
seeds), then UAVs. Only bit-portable arithmetic (emulator.truth.portable).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.fix.network import MotionModel, NetworkEpoch, NetworkFix
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation
from emulator.truth.portable import dot, inv_det, matmul, matvec, norm, quad_form

__all__ = ["OMEGA_GRID", "DistributedFilter", "FilterStart"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: the own estimate's covariance-intersection weights tried at every update. The weights
#: near 1 matter: every intersection divides the own covariance by its weight, in the
#: directions the ranges do not inform too (with no GNSS anywhere: the formation's
#: translation and rotation), so at 10 Hz a grid that stops at 0.9 inflates them by
#: 1.11 ten times a second and the filter diverges (measured: 2.8 km in 50 s)
OMEGA_GRID = (0.1, 0.3, 0.5, 0.7, 0.9, 0.97, 0.99, 0.999)
#: the variance given to a range that was not measured, m^2 (its gain is nil)
_NO_RANGE_VAR = 1e30


@dataclass(frozen=True)
class FilterStart:
    """Where the filters start when a UAV has no GNSS at its first epoch: (N, 3) ECEF m
    with a 1-sigma per axis, m (a planned position, a last fix)."""

    position_ecef_m: F64
    sigma_m: float


def _sym(p: F64) -> F64:
    return np.asarray(0.5 * (p + np.swapaxes(p, -1, -2)))


def _neighbours(n: int, pairs: I64) -> tuple[I64, I64]:
    """(N, N - 1) each UAV's neighbours and the pair index of the range to each."""
    index = {(int(a), int(b)): q for q, (a, b) in enumerate(pairs)}
    nb = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.int64)
    pq = np.array(
        [[index[(min(i, j), max(i, j))] for j in range(n) if j != i] for i in range(n)],
        dtype=np.int64,
    ).reshape(n, n - 1)
    return nb.reshape(n, n - 1), pq


class DistributedFilter:
    """N filters, one a UAV, with covariance intersection between them (the module's text)."""

    needs_gtsam = False

    def __init__(
        self,
        motion: MotionModel | None = None,
        *,
        intersection: bool = True,
        start: FilterStart | None = None,
    ) -> None:
        self.motion = motion or MotionModel()
        self.intersection = intersection
        self.start = start
        self._x: F64 | None = None
        self._p: F64 | None = None
        self._nb: tuple[I64, I64] | None = None

    # -- steps ---------------------------------------------------------------

    def _initialise(self, epoch: NetworkEpoch) -> tuple[F64, F64]:
        g = epoch.gnss_ecef_m
        lead = g.shape[:-2]
        n = epoch.n
        have = np.asarray(np.isfinite(g).all(axis=-1))
        if self.start is not None:
            p0 = np.broadcast_to(self.start.position_ecef_m, g.shape)
            s0 = np.full((*lead, n), self.start.sigma_m)
        elif not have.all():
            raise ValueError(
                "DistributedFilter: a UAV has no GNSS at the first epoch and no FilterStart"
            )
        else:
            p0, s0 = g, np.zeros((*lead, n))
        pos = np.where(have[..., None], g, p0)
        sig = np.where(have, np.broadcast_to(epoch.gnss_sigma_m, have.shape), s0)
        x = np.zeros((*lead, n, 6))
        x[..., :3] = pos
        p = np.zeros((*lead, n, 6, 6))
        for a in range(3):
            p[..., a, a] = sig**2
            p[..., 3 + a, 3 + a] = self.motion.bias_sigma_mps**2
        return x, p

    def _predict(self, x: F64, p: F64, epoch: NetworkEpoch) -> tuple[F64, F64]:
        dt = epoch.dt_s
        a = self.motion.decay(dt)
        d = np.where(np.isfinite(epoch.displacement_m), epoch.displacement_m, 0.0)
        x = x.copy()
        x[..., :3] = x[..., :3] + d - dt * x[..., 3:]
        x[..., 3:] = a * x[..., 3:]
        f = np.zeros(p.shape)
        for k in range(3):
            f[..., k, k] = 1.0
            f[..., k, 3 + k] = -dt
            f[..., 3 + k, 3 + k] = a
        p = matmul(matmul(f, p), np.swapaxes(f, -1, -2))
        q_p, q_u = self.motion.displacement_var(dt), self.motion.bias_drive_var(dt)
        for k in range(3):
            p[..., k, k] = p[..., k, k] + q_p
            p[..., 3 + k, 3 + k] = p[..., 3 + k, 3 + k] + q_u
        return x, _sym(p)

    @staticmethod
    def _scalar(x: F64, p: F64, h: F64, innov: F64, var: F64) -> tuple[F64, F64]:
        """One scalar update of every filter, Joseph form; ``var`` inf: no update."""
        ph = matvec(p, h)
        s = dot(h, ph) + var
        ok = np.isfinite(s) & np.isfinite(innov)
        k = np.where(ok[..., None], ph / np.where(ok, s, 1.0)[..., None], 0.0)
        x = x + k * np.where(ok, innov, 0.0)[..., None]
        ikh = np.broadcast_to(np.eye(6), p.shape) - k[..., :, None] * h[..., None, :]
        p = matmul(matmul(ikh, p), np.swapaxes(ikh, -1, -2))
        p = p + np.where(ok, var, 0.0)[..., None, None] * (k[..., :, None] * k[..., None, :])
        return x, _sym(p)

    def _own_sensors(self, x: F64, p: F64, epoch: NetworkEpoch, skip_gnss: bool) -> tuple[F64, F64]:
        if not skip_gnss:
            g = epoch.gnss_ecef_m
            var = np.where(np.isfinite(g).all(axis=-1), epoch.gnss_sigma_m**2, np.inf)
            for a in range(3):
                h = np.zeros(x.shape)
                h[..., a] = 1.0
                x, p = self._scalar(x, p, h, g[..., a] - x[..., a], var)
        _, _, height = ecef2geodetic_rad(x[..., :3])
        up = enu_rotation(x[..., :3])[..., 2, :]
        h = np.concatenate([up, np.zeros(up.shape)], axis=-1)
        var = np.full(height.shape, epoch.baro_sigma_m**2)
        var = np.where(np.isfinite(epoch.baro_m), var, np.inf)
        return self._scalar(x, p, h, epoch.baro_m - height, var)

    def _ranges(self, x: F64, p: F64, epoch: NetworkEpoch) -> tuple[F64, F64]:
        """Every UAV's update with the ranges to its neighbours and their broadcasts."""
        if self._nb is None:
            self._nb = _neighbours(epoch.n, epoch.pairs)
        nb, pq = self._nb
        pos = x[..., :3]
        sent_p, sent_cov = pos.copy(), p[..., :3, :3].copy()
        other = sent_p[..., nb, :]  # (..., N, N-1, 3)
        diff = pos[..., :, None, :] - other
        dist = norm(diff)
        u = diff / dist[..., None]
        z = epoch.range_m[..., pq]
        meas_var = epoch.range_sigma_m[..., pq] ** 2
        have = np.isfinite(z)
        m = np.maximum(have.sum(axis=-1), 1)
        cov_nb = sent_cov[..., nb, :, :]
        nb_var = quad_form(u, cov_nb)
        h = np.concatenate([u, np.zeros(u.shape)], axis=-1)  # (..., N, N-1, 6)
        innov = np.where(have, z - dist, 0.0)
        omegas = OMEGA_GRID if self.intersection else (1.0,)
        best: tuple[F64, F64, F64] | None = None
        for w in omegas:
            share = (1.0 - w) / m if self.intersection else np.ones(m.shape)
            r = meas_var + nb_var / share[..., None]
            r = np.where(have, r, _NO_RANGE_VAR)
            prior = p / w
            ph = matmul(prior, np.swapaxes(h, -1, -2))  # (..., N, 6, N-1)
            s = matmul(h, ph)
            idx = np.arange(s.shape[-1])
            s[..., idx, idx] = s[..., idx, idx] + r
            s_inv, _ = inv_det(s)
            k = matmul(ph, s_inv)  # (..., N, 6, N-1)
            post = prior - matmul(k, np.swapaxes(ph, -1, -2))
            tr = post[..., 0, 0] + post[..., 1, 1] + post[..., 2, 2]
            x_new = x + matvec(k, innov)
            if best is None:
                best = (tr, x_new, post)
            else:
                better = tr < best[0]
                best = (
                    np.where(better, tr, best[0]),
                    np.where(better[..., None], x_new, best[1]),
                    np.where(better[..., None, None], post, best[2]),
                )
        assert best is not None
        return best[1], _sym(best[2])

    def step(self, epoch: NetworkEpoch) -> NetworkFix:
        if self._x is None or self._p is None:
            x, p = self._initialise(epoch)
            x, p = self._own_sensors(x, p, epoch, skip_gnss=True)
        else:
            x, p = self._predict(self._x, self._p, epoch)
            x, p = self._own_sensors(x, p, epoch, skip_gnss=False)
        x, p = self._ranges(x, p, epoch)
        self._x, self._p = x, p
        return NetworkFix(x[..., :3].copy(), p[..., :3, :3].copy())
