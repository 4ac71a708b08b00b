"""The bounds a cooperative estimator is held to, and one case scored against them.

- :func:`snapshot_bound`: each epoch's network Cramér-Rao bound from that
  epoch's measurements alone (emulator.coop.network.snapshot_information);
- :func:`motion_bound`: the posterior Cramér-Rao bound of the whole formation
  with the inertial model (emulator.models.inertial): for this linear-Gaussian
  motion with nonlinear measurements it is the Kalman recursion of the
  information on the true trajectory (Tichavsky, Muravchik & Nehorai,
  "Posterior Cramér-Rao bounds for discrete-time nonlinear filtering", IEEE
  Trans. Signal Processing 46(5), 1998, eq. (21)-(22) with additive noise),
  its measurement information the snapshot bound's;
- :func:`network_bounds`: both along a flight, horizontal and vertical;
- :func:`evaluate`: one case (a draw, every method run and scored against both).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.coop.network import CooperativeEstimator, all_pairs, snapshot_information
from emulator.models.inertial import InertialConfig
from emulator.study.cooperative import (
    B8,
    CoopSetup,
    Draw,
    MotionBound,
    Score,
    draw,
    run,
    score,
)
from emulator.truth.geodesy import sigma_hv
from emulator.truth.trajectory import FormationFlight

__all__ = [
    "SINGULAR_COND",
    "CaseResult",
    "NetworkBounds",
    "evaluate",
    "motion_bound",
    "network_bounds",
    "snapshot_bound",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: an information matrix beyond this condition number has no bound (a free direction)
SINGULAR_COND = 1e12


def snapshot_bound(d: Draw, setup: CoopSetup) -> F64:
    """Each epoch's network CRB, (T, N, 3, 3) ECEF m^2 (inf where singular)."""
    pos = d.truth.position
    sig_g = np.where(d.denied, np.inf, setup.k_m)
    info = snapshot_information(pos, all_pairs(pos.shape[1]), d.range_sigma_m, sig_g,
                                setup.baro_sigma_m)  # fmt: skip
    n = pos.shape[1]
    out = np.full((*pos.shape[:2], 3, 3), np.inf)
    ok = np.linalg.cond(info) < SINGULAR_COND
    inv = np.linalg.inv(info[ok])
    blocks = np.stack([inv[:, 3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n)], axis=1)
    out[ok] = blocks
    return out


def motion_bound(d: Draw, setup: CoopSetup) -> MotionBound:
    """The posterior CRB with the inertial model (the module's text).

    The state is every UAV's position and velocity bias; the first epoch's
    prior is what the estimators start from (its GNSS where it has it).
    """
    pos = d.truth.position
    n_t, n = pos.shape[:2]
    pairs = all_pairs(n)
    dt = 1.0 / setup.rate_hz
    dim = 6 * n
    f6, q6 = setup.motion.transition(dt)
    f, q = np.kron(np.eye(n), f6), np.kron(np.eye(n), q6)
    at = np.concatenate([np.arange(6 * i, 6 * i + 3) for i in range(n)])  # the positions
    out = np.empty((n_t, n, 3, 3))
    relative = np.empty(n_t)
    info = np.zeros((dim, dim))
    for i in range(n):
        # a UAV without GNSS at the start: the estimators' start, a 1 km prior
        info[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = np.eye(3) * (1e-6 if d.denied[0, i] else 0.0)
        info[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = (
            np.eye(3) / setup.motion.bias_sigma_mps**2
        )
    cov = np.zeros((dim, dim))
    for t in range(n_t):
        if t > 0:
            cov = f @ cov @ f.T + q
            info = np.linalg.inv(cov)
        # the epoch's measurements: the same Fisher information as the snapshot bound's
        gnss_sigma = np.where(d.denied[t], np.inf, setup.k_m)
        info[np.ix_(at, at)] += snapshot_information(
            pos[t], pairs, d.range_sigma_m[t], gnss_sigma, setup.baro_sigma_m
        )
        cov = np.linalg.inv(info)
        cov = 0.5 * (cov + cov.T)
        for i in range(n):
            out[t, i] = cov[6 * i : 6 * i + 3, 6 * i : 6 * i + 3]
        rel = 0.0
        for i in range(1, n):  # var(p_i - p_0) = C_ii + C_00 - C_i0 - C_0i
            c_i0 = cov[6 * i : 6 * i + 3, 0:3]
            rel += float(np.trace(out[t, i] + out[t, 0] - c_i0 - c_i0.T))
        relative[t] = np.sqrt(rel / max(n - 1, 1))
    return MotionBound(out, cov[np.ix_(at, at)], relative)


@dataclass(frozen=True)
class CaseResult:
    """Every method's score on one case, with the wall time of each, s."""

    name: str
    setup: CoopSetup
    scores: dict[str, Score]
    seconds: dict[str, float]
    per_epoch_s: dict[str, float]


def _maker(
    method: str, motion: InertialConfig, options: dict[str, object]
) -> Callable[[], CooperativeEstimator]:
    from emulator.fix.registry import build_cooperative

    return lambda: build_cooperative(method, motion, options=options)[1]


def evaluate(
    name: str,
    flight: FormationFlight,
    setup: CoopSetup,
    methods: Sequence[str],
    *,
    from_s: float,
    options: dict[str, dict[str, object]] | None = None,
) -> CaseResult:
    """Draw ``setup``, run each cooperative method and score it from ``from_s`` on."""
    from emulator.fix.registry import build_cooperative

    d = draw(flight, setup)
    snap = snapshot_bound(d, setup)
    bound = motion_bound(d, setup)
    scores: dict[str, Score] = {}
    seconds: dict[str, float] = {}
    per_epoch: dict[str, float] = {}
    for method in methods:
        opts = (options or {}).get(method, {})
        spec, _ = build_cooperative(method, setup.motion, options=opts)
        t0 = time.perf_counter()
        track = run(_maker(method, setup.motion, opts), d, batched=spec.batched)
        seconds[method] = time.perf_counter() - t0
        per_epoch[method] = track.seconds_per_epoch
        scores[method] = score(d, track, snap, bound, from_s=from_s)
        log.info("%s %s: %.1f s", name, method, seconds[method])
    return CaseResult(name, setup, scores, seconds, per_epoch)


@dataclass(frozen=True)
class NetworkBounds:
    """Every UAV's bounds along a flight: snapshot and with the motion model, each
    (T, N) horizontal and vertical 1-sigma, m (inf: no bound, a free direction)."""

    t_s: F64
    sysids: tuple[int, ...]
    denied: B8
    snapshot_h_m: F64
    snapshot_v_m: F64
    motion_h_m: F64
    motion_v_m: F64


def network_bounds(flight: FormationFlight, setup: CoopSetup) -> NetworkBounds:
    """The cooperative Cramér-Rao bounds of every UAV along ``flight`` (no estimator run)."""
    d = draw(flight, dataclasses.replace(setup, seeds=1, exact=True))
    snap = snapshot_bound(d, setup)
    mot = motion_bound(d, setup).marginal

    def hv(c: F64) -> tuple[F64, F64]:
        """The one sigma_hv; inf where the bound is (a free direction)."""
        bad = ~np.isfinite(c).all(axis=(-1, -2))
        h, v = sigma_hv(np.where(np.isfinite(c), c, 0.0), d.truth.position)
        return np.asarray(np.where(bad, np.inf, h)), np.asarray(np.where(bad, np.inf, v))

    sh, sv = hv(snap)
    mh, mv = hv(mot)
    return NetworkBounds(d.truth.t_s, d.truth.sysids, d.denied, sh, sv, mh, mv)
