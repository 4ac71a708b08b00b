"""Integrity of a snapshot fix: a chi-square residual test and the exclusion of one member.

With more measurements than unknowns (two-way ranges and a baro: n + 1
measurements for 3 unknowns; one-way ranges and a baro: n + 1 for 4), the
weighted sum of squared residuals of the least-squares fix,
``T = sum_i r_i^2 / sigma_i^2 + r_h^2 / sigma_h^2``, is chi-square with
``dof = measurements - unknowns`` degrees of freedom when every error is
the Gaussian its sigma says (Brown 1992, "A baseline GPS RAIM scheme";
Parkinson & Axelrad 1988). The test raises an alarm when T passes the
chi-square quantile of the configured false-alarm probability.

On an alarm each member is left out in turn (its weight set to 0) and the
fix solved again; if the subset with the smallest statistic passes its own
test (one degree of freedom fewer), that member is excluded and the fix is
the subset's, flagged EXCLUDED. Where no subset passes, or leaving one out
leaves no redundancy to test (dof 1: one-way ranges of four members and a
baro), the fix is flagged INTEGRITY and is not used.

Batched over leading epoch axes, like :func:`emulator.fix.snapshot.height.height_aided`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.snapshot.height import HeightFix, best_of, height_aided, select
from emulator.truth.geodesy import ecef2geodetic_rad
from emulator.truth.portable import norm

__all__ = [
    "DEFAULT_FALSE_ALARM",
    "Integrity",
    "chi2_isf",
    "chi2_ppf",
    "chi2_ppf_of",
    "raim",
]


@functools.lru_cache(maxsize=1024)
def chi2_isf(p: float, dof: int) -> float:
    """The chi-square threshold exceeded with probability ``p`` at ``dof`` degrees of
    freedom. Cached: a leader asks it every frame, and scipy.stats costs tens of
    microseconds a call (and 0.2 s to import, done here when first needed)."""
    from scipy import stats

    return float(stats.chi2.isf(p, dof))


@functools.lru_cache(maxsize=1024)
def chi2_ppf(q: float, dof: int) -> float:
    """The chi-square quantile ``q`` at ``dof`` degrees of freedom (cached)."""
    from scipy import stats

    return float(stats.chi2.ppf(q, dof))


def chi2_ppf_of(q: float, dofs: NDArray[np.int64]) -> F64:
    """:func:`chi2_ppf` of each of ``dofs`` (integers >= 1)."""
    table = np.array([chi2_ppf(q, k) if k > 0 else np.nan for k in range(int(dofs.max()) + 1)])
    return np.asarray(table[dofs], dtype=float)


F64 = NDArray[np.float64]

#: Leaving one member out must leave a redundancy to test.
MIN_DOF_EXCLUSION = 2
#: The default false-alarm probability per fix.
DEFAULT_FALSE_ALARM = 1e-3


@dataclass(frozen=True)
class Integrity:
    """The residual test of each epoch and, on an alarm, the exclusion tried."""

    fix: HeightFix  # the fix to use: the subset's where a member was excluded
    statistic: F64  # (...) T of all measurements
    dof: int
    threshold: float
    alarm: NDArray[np.bool_]  # (...) T > threshold
    excluded: NDArray[np.int64]  # (...) the member left out, -1 for none
    #: an alarm that no exclusion resolved: the fix is not to be used
    unresolved: NDArray[np.bool_]


def _statistic(
    fix: HeightFix, anchors: F64, rho: F64, height: F64, w: F64, wh: F64, with_bias: bool
) -> F64:
    pred = norm(anchors - fix.position[..., None, :])
    if with_bias:
        pred = pred + fix.bias[..., None]
    h = ecef2geodetic_rad(fix.position)[2]
    return np.asarray(np.sum(w * (rho - pred) ** 2, axis=-1) + wh * (height - h) ** 2)


def raim(
    anchors: ArrayLike,
    rho: ArrayLike,
    height_m: ArrayLike,
    *,
    sigma_range_m: ArrayLike,
    sigma_height_m: float,
    start: ArrayLike,
    with_bias: bool,
    false_alarm: float = DEFAULT_FALSE_ALARM,
    more_starts: Sequence[ArrayLike] = (),
) -> Integrity:
    """Solve, test and, on an alarm, try to exclude one member.

    ``sigma_height_m`` = inf: no baro (its row has no weight and no degree of freedom).
    ``more_starts``: other starts; per epoch the solution of least cost is kept.
    """
    if not 0.0 < false_alarm < 1.0:
        raise ValueError(f"false_alarm: expected a probability in (0, 1), got {false_alarm}")
    a = np.asarray(anchors, dtype=float)
    r = np.asarray(rho, dtype=float)
    hb = np.asarray(height_m, dtype=float)
    sig = np.broadcast_to(np.asarray(sigma_range_m, dtype=float), r.shape)
    n = r.shape[-1]
    baro = bool(np.isfinite(sigma_height_m))
    unknowns = 4 if with_bias else 3
    dof = n + int(baro) - unknowns
    if dof < 1:
        raise ValueError(
            f"no redundancy: {n} ranges{' and a baro' if baro else ''} for {unknowns} unknowns"
        )
    w = 1.0 / sig**2
    wh = np.broadcast_to(1.0 / sigma_height_m**2, hb.shape)

    def solve(sigmas: F64, from_: ArrayLike) -> HeightFix:
        return height_aided(
            a,
            r,
            hb,
            sigma_range_m=sigmas,
            sigma_height_m=sigma_height_m,
            start=from_,
            with_bias=with_bias,
        )

    full = best_of([solve(sig, s) for s in (start, *more_starts)])
    t_full = _statistic(full, a, r, hb, w, wh, with_bias)
    threshold = chi2_isf(false_alarm, dof)
    alarm = t_full > threshold
    excluded = np.full(alarm.shape, -1, dtype=np.int64)
    unresolved = alarm.copy()
    fix = full
    if np.any(alarm) and dof >= MIN_DOF_EXCLUSION:
        sub_threshold = chi2_isf(false_alarm, dof - 1)
        start_full = np.concatenate([full.position, full.bias[..., None]], axis=-1)
        subsets: list[tuple[HeightFix, F64]] = []
        for j in range(n):
            keep = np.ones(n)
            keep[j] = 0.0
            sj = np.where(keep > 0.0, sig, np.inf)
            fj = solve(sj, start_full)
            subsets.append((fj, _statistic(fj, a, r, hb, w * keep, wh, with_bias)))
        stat = np.stack([s for _, s in subsets], axis=-1)  # (..., n)
        best = np.argmin(stat, axis=-1)
        passes = alarm & (
            np.take_along_axis(stat, best[..., None], axis=-1)[..., 0] < sub_threshold
        )
        excluded = np.where(passes, best, -1)
        unresolved = alarm & ~passes
        fix = select([full, *(f for f, _ in subsets)], excluded + 1)
    return Integrity(fix, t_full, dof, threshold, alarm, excluded, unresolved)
