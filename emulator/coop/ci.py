"""The distributed cooperative filter: each UAV's own EKF, neighbours by covariance intersection.

Every UAV runs a filter of its own state ``x_i = [p_i (3), u_i (3)]`` (ECEF
position, inertial velocity bias; :class:`~emulator.models.inertial.InertialConfig`)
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

from emulator.coop.network import MemberStep, NetworkEpoch, NetworkFix
from emulator.coop.steps import own_sensors, predict, start_state
from emulator.models.inertial import MODELLED, InertialConfig
from emulator.models.kalman import symmetric
from emulator.truth.portable import inv_det, matmul, matvec, norm, quad_form

__all__ = [
    "OMEGA_GRID",
    "DistributedFilter",
    "FilterStart",
    "MemberFilter",
    "ci_update",
]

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

    def __init__(
        self,
        motion: InertialConfig | None = None,
        *,
        intersection: bool = True,
        start: FilterStart | None = None,
    ) -> None:
        self.motion = motion or MODELLED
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
        return start_state(pos, sig, self.motion)

    def _predict(self, x: F64, p: F64, epoch: NetworkEpoch) -> tuple[F64, F64]:
        d = np.where(np.isfinite(epoch.displacement_m), epoch.displacement_m, 0.0)
        return predict(x, p, d, epoch.dt_s, self.motion)

    def _own_sensors(self, x: F64, p: F64, epoch: NetworkEpoch, skip_gnss: bool) -> tuple[F64, F64]:
        g = np.where(skip_gnss, np.nan, epoch.gnss_ecef_m)
        return own_sensors(x, p, g, epoch.gnss_sigma_m, epoch.baro_m, epoch.baro_sigma_m)

    def _ranges(self, x: F64, p: F64, epoch: NetworkEpoch) -> tuple[F64, F64]:
        """Every UAV's update with the ranges to its neighbours and their broadcasts."""
        if self._nb is None:
            self._nb = _neighbours(epoch.n, epoch.pairs)
        nb, pq = self._nb
        sent_p, sent_cov = x[..., :3].copy(), p[..., :3, :3].copy()
        return ci_update(
            x, p, epoch.range_m[..., pq], epoch.range_sigma_m[..., pq] ** 2,
            sent_p[..., nb, :], sent_cov[..., nb, :, :], intersection=self.intersection,
        )  # fmt: skip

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


def ci_update(
    x: F64,
    p: F64,
    z: F64,
    meas_var: F64,
    anchor: F64,
    anchor_cov: F64,
    *,
    intersection: bool = True,
) -> tuple[F64, F64]:
    """The update of ``x`` (..., 6) with ranges ``z`` (..., M) (NaN: none) of variance
    ``meas_var`` to neighbours broadcasting ``anchor`` (..., M, 3) with ``anchor_cov``
    (..., M, 3, 3): all M at once, by covariance intersection (the module's text)."""
    pos = x[..., :3]
    diff = pos[..., None, :] - anchor
    dist = norm(diff)
    u = diff / dist[..., None]
    have = np.isfinite(z)
    m = np.maximum(have.sum(axis=-1), 1)
    nb_var = quad_form(u, anchor_cov)
    h = np.concatenate([u, np.zeros(u.shape)], axis=-1)  # (..., M, 6)
    innov = np.where(have, z - dist, 0.0)
    # every weight of the grid at once, on a leading axis (W, ...): the weight whose
    # posterior position covariance has the least trace (the first of equal ones)
    w = np.asarray(OMEGA_GRID if intersection else (1.0,)).reshape(-1, *([1] * m.ndim))
    share = (1.0 - w) / m if intersection else np.ones(w.shape) * np.ones(m.shape)
    r = np.where(have, meas_var + nb_var / share[..., None], _NO_RANGE_VAR)
    prior = p / w[..., None, None]
    ph = matmul(prior, np.swapaxes(h, -1, -2))  # (W, ..., 6, M)
    s = matmul(h, ph)
    idx = np.arange(s.shape[-1])
    s[..., idx, idx] = s[..., idx, idx] + r
    s_inv, _ = inv_det(s)
    k = matmul(ph, s_inv)  # (W, ..., 6, M)
    post = prior - matmul(k, np.swapaxes(ph, -1, -2))
    tr = post[..., 0, 0] + post[..., 1, 1] + post[..., 2, 2]
    best = np.argmin(np.where(np.isnan(tr), np.inf, tr), axis=0)[None]
    k_best = np.take_along_axis(k, best[..., None, None], axis=0)[0]
    p_best = np.take_along_axis(post, best[..., None, None], axis=0)[0]
    return x + matvec(k_best, innov), symmetric(p_best)


class MemberFilter:
    """One UAV's own cooperative filter (a member estimator, emulator.coop.network):
    the same steps as :class:`DistributedFilter`, fed what this UAV heard since its last
    step."""

    cooperative = True

    def needs_motion(self, denied: bool) -> bool:
        return True

    def __init__(self, motion: InertialConfig, start: F64, start_sigma_m: float) -> None:
        self.motion = motion
        self.x, self.p = start_state(np.asarray(start), np.asarray(start_sigma_m), motion)

    def step(self, measured: MemberStep) -> tuple[F64, F64]:
        """Predict over the step, take its GNSS (None: denied), baro and ranges (the
        neighbours' positions brought to this epoch); its position and covariance."""
        m, dt = measured, measured.dt_s
        x, p = (self.x, self.p) if dt <= 0.0 else predict(self.x, self.p, m.displacement_m,
                                                          dt, self.motion)  # fmt: skip
        g = np.full(3, np.nan) if m.gnss_ecef_m is None else m.gnss_ecef_m
        x, p = own_sensors(x, p, g, np.asarray(m.gnss_sigma_m), np.asarray(m.baro_m),
                           m.baro_sigma_m)  # fmt: skip
        ranges = m.ranges
        if ranges:
            z = np.array([r[0] for r in ranges])
            var = np.array([r[1] for r in ranges])
            anchors = np.array([r[2] for r in ranges])
            covs = np.array([r[3] for r in ranges])
            x, p = ci_update(x, p, z, var, anchors, covs)
        self.x, self.p = x, p
        return x[:3].copy(), p[:3, :3].copy()
