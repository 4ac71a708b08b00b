"""The cooperative study: the whole formation positioned under GNSS jamming, against its bound.

A draw (:func:`draw`) flies the scenario's formation and measures what every
UAV measures (emulator.coop.network's model): ranges between every pair at
the radio's link-budget accuracy, each UAV's GNSS where no ``gnss_jammer``
denies it, its baro and its inertial displacement; B draws at once (common
truth, independent errors from the seed). The estimators
(emulator.fix.registry's cooperative methods) are stepped over the epochs
(:func:`run`) and scored (:func:`score`) against truth and the bounds:

the snapshot bound and the motion bound (emulator.study.cooperative_bounds,
which also runs a whole case: :func:`~emulator.study.cooperative_bounds.evaluate`).

Consistency is the NEES of each UAV's 3-D error under its marginal
covariance, averaged over the draws (Bar-Shalom, Li & Kirubarajan,
Estimation with Applications to Tracking and Navigation, sec. 5.4.2): its
two-sided 95 % band for B draws and N UAVs is chi2(3BN) / (BN).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emulator.coop.network import (
    CooperativeEstimator,
    NetworkEpoch,
    all_pairs,
)
from emulator.devices.channel import link_range_sigma_m
from emulator.devices.config import RadioConfig
from emulator.devices.fault_plan import GnssJammer
from emulator.devices.gnss import denied
from emulator.devices.navigation import ErrorModel
from emulator.devices.streams import cooperative_study_rng
from emulator.models.inertial import MODELLED, InertialConfig
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation
from emulator.truth.trajectory import FlightTruth, FormationFlight

__all__ = [
    "CoopSetup",
    "Draw",
    "MotionBound",
    "Score",
    "Track",
    "draw",
    "jam_all_but",
    "nees_band",
    "run",
    "score",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]


@dataclass(frozen=True)
class CoopSetup:
    """What one cooperative study shares: the sensors, the jammers, the epochs."""

    k_m: float = 0.5
    model: ErrorModel = "white"
    baro_sigma_m: float = 1.0
    motion: InertialConfig = MODELLED
    radio: RadioConfig = field(default_factory=RadioConfig)
    #: every range's 1-sigma, m (None: the radio's link budget, per pair and epoch)
    range_sigma_m: float | None = None
    jammers: tuple[GnssJammer, ...] = ()
    rate_hz: float = 10.0
    start_s: float = 0.0
    duration_s: float = 300.0
    seeds: int = 8
    seed: int = 1
    #: zero every error (ranges, GNSS, baro, inertial): the exact-data check
    exact: bool = False

    def __post_init__(self) -> None:
        if not self.k_m >= 0.0:
            raise ValueError(f"k_m: expected >= 0, got {self.k_m}")
        if not (self.rate_hz > 0.0 and self.duration_s > 0.0):
            raise ValueError(f"rate_hz {self.rate_hz}, duration_s {self.duration_s}: expected > 0")
        if self.seeds < 1:
            raise ValueError(f"seeds: expected at least 1, got {self.seeds}")


def jam_all_but(
    sysids: Sequence[int], keep: Sequence[int], start_s: float, end_s: float = 1.0e9
) -> GnssJammer:
    """A jammer carried by the formation's first UAV that takes every UAV's GNSS but
    ``keep``'s (a wide radius: the UAVs it names are within it) from ``start_s``."""
    taken = tuple(s for s in sysids if s not in keep)
    return GnssJammer(
        carrier_sysid=sysids[0], radius_m=1.0e6, sysids=taken, start_s=start_s, end_s=end_s
    )


@dataclass(frozen=True)
class Draw:
    """B draws of one flight: the truth, and the epochs' measurements (batch axis B)."""

    truth: FlightTruth
    epochs: tuple[NetworkEpoch, ...]
    denied: B8  # (T, N)
    range_sigma_m: F64  # (T, P)

    def one(self, b: int) -> tuple[NetworkEpoch, ...]:
        """The epochs of draw ``b`` alone (for estimators without a batch axis)."""
        return tuple(
            dataclasses.replace(e, **{f: getattr(e, f)[b] for f in _BATCHED}) for e in self.epochs
        )


#: the fields of a NetworkEpoch that carry the draws' batch axis
_BATCHED = ("range_m", "range_sigma_m", "gnss_ecef_m", "gnss_sigma_m", "baro_m", "displacement_m")


def draw(flight: FormationFlight, setup: CoopSetup) -> Draw:
    """``setup.seeds`` draws of the formation's measurements (the module's model)."""
    n_t = round(setup.duration_s * setup.rate_hz) + 1
    t = setup.start_s + np.arange(n_t) / setup.rate_hz
    t = t[t <= flight.duration_s]
    n_t = len(t)
    truth = flight.states(t)
    pos = truth.position
    n = pos.shape[1]
    pairs = all_pairs(n)
    b = setup.seeds
    dt = 1.0 / setup.rate_hz
    dist = np.sqrt(((pos[:, pairs[:, 0]] - pos[:, pairs[:, 1]]) ** 2).sum(axis=-1))
    if setup.range_sigma_m is not None:
        sig_r = np.full(dist.shape, setup.range_sigma_m)
    else:
        sig_r = link_range_sigma_m(dist, setup.radio)
    off = denied(setup.jammers, truth.sysids, t, pos)
    scale = 0.0 if setup.exact else 1.0
    rngs = [cooperative_study_rng(setup.seed, s) for s in range(b)]
    w_r = np.stack([r.standard_normal(dist.shape) for r in rngs])
    if setup.model == "white":
        w_g = np.stack([r.standard_normal(pos.shape) for r in rngs])
    else:
        w_g = np.stack([np.broadcast_to(r.standard_normal((1, n, 3)), pos.shape) for r in rngs])
    w_b = np.stack([r.standard_normal((n_t, n)) for r in rngs])
    w_v = np.stack([r.standard_normal(pos.shape) for r in rngs])
    m = setup.motion
    bias = np.stack(
        [m.draw_bias(r, (n * 3, n_t), dt).reshape(n, 3, n_t).transpose(2, 0, 1) for r in rngs]
    )  # (B, T, N, 3)
    ranges = dist[None] + scale * sig_r[None] * w_r
    gnss = pos[None] + scale * setup.k_m * w_g
    gnss = np.where(off[None, :, :, None], np.nan, gnss)
    _, _, h = ecef2geodetic_rad(pos)
    baro = h[None] + scale * setup.baro_sigma_m * w_b
    disp = np.full((b, n_t, n, 3), np.nan)
    disp[:, 1:] = (
        (pos[1:] - pos[:-1])[None]
        + scale * dt * bias[:, :-1]
        + scale * dt * m.velocity_sigma_mps * w_v[:, 1:]
    )
    k_sig = np.full((b, n), setup.k_m)
    epochs = tuple(
        NetworkEpoch(
            float(t[i]),
            dt,
            truth.sysids,
            pairs,
            ranges[:, i],
            np.broadcast_to(sig_r[i], (b, len(pairs))).copy(),
            gnss[:, i],
            k_sig,
            baro[:, i],
            setup.baro_sigma_m,
            disp[:, i],
        )
        for i in range(n_t)
    )
    return Draw(truth, epochs, off, sig_r)


@dataclass(frozen=True)
class Track:
    """An estimator's answers over a draw: (B, T, N, 3) positions, (B, T, N, 3, 3)
    covariances, (T,) whether each epoch's covariance was computed at it, and the
    wall time per epoch, s."""

    position: F64
    covariance: F64
    fresh: B8
    seconds_per_epoch: float


def run(
    make: Callable[[], CooperativeEstimator],
    d: Draw,
    *,
    batched: bool,
    progress: Callable[[int, int], None] | None = None,
) -> Track:
    """Step a fresh estimator over every epoch of every draw (all at once when
    ``batched``: the estimator takes the batch axis)."""
    t0 = time.perf_counter()
    b = d.epochs[0].range_m.shape[0]
    if batched:
        est = make()
        fixes = [est.step(e) for e in d.epochs]
        pos = np.stack([f.position_ecef_m for f in fixes], axis=1)
        cov = np.stack([f.covariance for f in fixes], axis=1)
        if progress is not None:
            progress(b, b)
    else:
        ps, cs = [], []
        for i in range(b):
            est = make()
            fixes = [est.step(e) for e in d.one(i)]
            ps.append(np.stack([f.position_ecef_m for f in fixes]))
            cs.append(np.stack([f.covariance for f in fixes]))
            if progress is not None:
                progress(i + 1, b)
        pos, cov = np.stack(ps), np.stack(cs)
    fresh = np.array([f.covariance_age == 0 for f in fixes])
    per_epoch = (time.perf_counter() - t0) / (len(d.epochs) * (1 if batched else b))
    return Track(pos, cov, fresh, per_epoch)


@dataclass(frozen=True)
class MotionBound:
    """The motion bound: each UAV's (T, N, 3, 3) ECEF m^2, every position's joint
    (3N, 3N) at the last epoch, and (T,) the bound of the positions relative to the
    first UAV's, the 3-D RMS over the others, m."""

    marginal: F64
    last_joint: F64
    relative_m: F64


def _horizontal(cov_or_err: F64, rot: F64, *, is_cov: bool) -> F64:
    h = rot[..., :2, :]
    if is_cov:
        c = h @ cov_or_err @ np.swapaxes(h, -1, -2)
        return np.asarray(c[..., 0, 0] + c[..., 1, 1])
    e = (h @ cov_or_err[..., None])[..., 0]
    return np.asarray((e**2).sum(axis=-1))


def nees_band(samples: int, dim: int = 3, level: float = 0.95) -> tuple[float, float]:
    """The two-sided band of an average of ``samples`` NEES of dimension ``dim``."""
    from scipy.stats import chi2

    lo = float(chi2.ppf((1.0 - level) / 2.0, dim * samples)) / samples
    hi = float(chi2.ppf((1.0 + level) / 2.0, dim * samples)) / samples
    return lo, hi


@dataclass(frozen=True)
class Score:
    """One estimator on one draw, over the epochs ``[from_s, end]``."""

    #: (N,) horizontal RMS error, m; the snapshot and motion bounds' RMS, m
    rms_h_m: F64
    snapshot_h_m: F64
    motion_h_m: F64
    denied: B8  # (N,) denied over the scored span
    #: the NEES averaged over draws and UAVs, then over the epochs; its band; share inside
    nees: float
    nees_band: tuple[float, float]
    nees_inside: float
    #: 3-D RMS of every UAV's position relative to the first UAV's, m, and its bound's
    relative_rms_m: float
    relative_bound_m: float
    #: the formation's mean horizontal error at the last epoch (RMS over the draws), m,
    #: and the motion bound of that mean
    drift_end_m: float
    drift_bound_m: float


def score(d: Draw, track: Track, snapshot: F64, bound: MotionBound, *, from_s: float) -> Score:
    """Errors, bounds and consistency of ``track`` from ``from_s`` on (the module's text)."""
    t = d.truth.t_s
    sel = t >= from_s
    pos = d.truth.position[sel]
    rot = enu_rotation(pos)  # (T, N, 3, 3)
    err = track.position[:, sel] - pos[None]
    e2 = _horizontal(err, rot[None], is_cov=False)  # (B, T, N)
    rms = np.sqrt(e2.mean(axis=(0, 1)))
    with np.errstate(invalid="ignore"):
        snap = np.sqrt(_horizontal(snapshot[sel], rot, is_cov=True).mean(axis=0))
    mot = np.sqrt(_horizontal(bound.marginal[sel], rot, is_cov=True).mean(axis=0))
    fresh = track.fresh[sel]  # the NEES where the covariance is the epoch's own
    cov = track.covariance[:, sel][:, fresh]
    e_f = err[:, fresh]
    nees = (e_f[..., None, :] @ np.linalg.solve(cov, e_f[..., None]))[..., 0, 0]  # (B, T', N)
    per_epoch = nees.mean(axis=(0, 2))
    band = nees_band(nees.shape[0] * nees.shape[2])
    inside = float(((per_epoch >= band[0]) & (per_epoch <= band[1])).mean())
    rel = err - err[..., :1, :]
    rel_rms = float(np.sqrt((rel[..., 1:, :] ** 2).sum(axis=-1).mean()))
    mean_err = err[:, -1].mean(axis=1)  # (B, 3)
    up_mean = rot[-1].mean(axis=0)
    h_end = (up_mean[:2] @ mean_err.T).T
    drift = float(np.sqrt((h_end**2).sum(axis=-1).mean()))
    n = pos.shape[1]
    avg = np.kron(np.ones((1, n)) / n, np.eye(3))  # (3, 3N): the formation's mean
    cov_mean = avg @ bound.last_joint @ avg.T
    drift_bound = float(np.sqrt(np.trace(up_mean[:2] @ cov_mean @ up_mean[:2].T)))
    return Score(
        rms,
        snap,
        mot,
        np.asarray(d.denied[sel].any(axis=0)),
        float(per_epoch.mean()),
        band,
        inside,
        rel_rms,
        float(np.sqrt(np.mean(bound.relative_m[sel] ** 2))),
        drift,
        drift_bound,
    )
