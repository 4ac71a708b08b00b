"""The navigation study's score: each configuration's error against its bound."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from emulator.devices.navigation import ErrorModel
from emulator.fix.snapshot.bounds import enu_sigma
from emulator.study.navigation import (
    CONFIGURATIONS,
    SIGMA_FLOOR_M,
    Draws,
    Estimate,
    Formation,
    NavConfig,
    Setup,
    draw,
    estimate,
)
from emulator.truth.geodesy import enu_rotation
from emulator.truth.trajectory import FlightTruth

__all__ = ["BOUND_LIMIT_M", "NavRow", "run_study", "score"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: The snapshot-versus-bound comparison keeps epochs whose horizontal bound is below this, m.
BOUND_LIMIT_M = 10.0


@dataclass(frozen=True)
class NavRow:
    """One configuration at one k and error model, over all draws and epochs."""

    configuration: str
    k: float
    model: str
    draws: int
    epochs: int
    mean_3d_m: float
    rms_3d_m: float
    p95_3d_m: float
    mean_h_m: float
    rms_h_m: float
    p95_h_m: float
    #: the horizontal bound (RMS over epochs) of the measurement set, snapshot CRLB
    bound_h_m: float
    #: RMS over bound where the bound is below BOUND_LIMIT_M (NaN where it never is)
    rms_over_bound: float
    epochs_under_limit: float
    #: the estimator's own horizontal sigma (RMS over epochs), and its mean NEES (3 dof)
    sigma_h_m: float
    nees: float
    #: fraction of epochs whose draw-averaged NEES lies in its 95% chi-square band
    nees_in_band: float
    #: the filter's normalised innovations squared per degree of freedom (1 when
    #: consistent; NaN for a snapshot, which has no innovations)
    nis_per_dof: float = math.nan

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _enu(truth: FlightTruth) -> F64:
    return enu_rotation(truth.position[:, 0])  # (T, 3, 3) rows east, north, up


def _nees(err: F64, cov: F64) -> F64:
    """e' P^-1 e per epoch; NaN where P is not finite or not positive definite."""
    good = np.all(np.isfinite(cov), axis=(-2, -1))
    safe = np.where(good[..., None, None], cov, np.eye(3))
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        w, v = np.linalg.eigh(safe)
        proj = np.einsum("...ji,...j->...i", v, err)
        out = np.sum(proj**2 / w, axis=-1)
    return np.asarray(np.where(good & np.all(w > 0.0, axis=-1), out, np.nan))


def score(d: Draws, config: NavConfig, setup: Setup, est: Estimate, model: str) -> NavRow:
    """The row of one configuration's estimate (every draw of ``d`` has the same k)."""
    truth = d.truth
    rot = _enu(truth)
    err = est.position - truth.position[None, :, 0]
    e = np.einsum("tij,btj->bti", rot, err)
    n3 = np.linalg.norm(e, axis=-1)
    nh = np.linalg.norm(e[..., :2], axis=-1)
    k = float(d.k[0])
    bound = enu_sigma(
        truth.position[:, 1:],
        truth.position[:, 0],
        config.bound(setup.baro_sigma_m),
        max(k, SIGMA_FLOOR_M),
    )
    bh = np.sqrt(bound[:, 0] ** 2 + bound[:, 1] ** 2)  # (T,)
    under = bh < BOUND_LIMIT_M
    ratio = math.nan
    if np.any(under):
        ratio = float(np.sqrt(np.mean(nh[:, under] ** 2)) / np.sqrt(np.mean(bh[under] ** 2)))
    cov_enu = np.einsum("tij,btjk,tlk->btil", rot, est.covariance, rot)
    with np.errstate(invalid="ignore"):
        sig_h = np.sqrt(cov_enu[..., 0, 0] + cov_enu[..., 1, 1])
    nees = _nees(err, est.covariance)
    b_n = err.shape[0]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * b_n) / b_n
    avg = np.mean(nees, axis=0)
    return NavRow(
        configuration=config.name,
        k=k,
        model=model,
        draws=b_n,
        epochs=err.shape[1],
        mean_3d_m=float(n3.mean()),
        rms_3d_m=float(np.sqrt(np.mean(n3**2))),
        p95_3d_m=float(np.quantile(n3, 0.95)),
        mean_h_m=float(nh.mean()),
        rms_h_m=float(np.sqrt(np.mean(nh**2))),
        p95_h_m=float(np.quantile(nh, 0.95)),
        bound_h_m=float(np.sqrt(np.mean(bh**2))),
        rms_over_bound=ratio,
        epochs_under_limit=float(np.mean(under)),
        sigma_h_m=float(np.sqrt(np.nanmean(sig_h**2))),
        nees=float(np.nanmean(nees)),
        nees_in_band=float(np.mean((avg >= lo) & (avg <= hi))),
        nis_per_dof=(
            math.nan
            if est.nis is None or est.nis_dof is None
            else float(np.nansum(est.nis) / np.sum(est.nis_dof))
        ),
    )


def run_study(
    truths: dict[Formation, FlightTruth],
    ks: Sequence[float],
    models: Sequence[ErrorModel],
    setup: Setup,
    configs: Sequence[NavConfig] = CONFIGURATIONS,
    progress: Callable[[int], None] | None = None,
) -> list[NavRow]:
    """Every configuration at every k and error model. ``progress`` after each one."""
    for k in ks:
        if not (math.isfinite(k) and k >= 0.0):
            raise ValueError(f"k must be a finite number >= 0, got {k}")
    rows: list[NavRow] = []
    cache: dict[tuple[Formation, int, str], Draws] = {}
    for config in configs:
        truth = truths[config.formation]
        for ik, k in enumerate(ks):
            for model in models:
                key = (config.formation, ik, model)
                if key not in cache:
                    cache[key] = draw(truth, setup, k, model, ik)
                d = cache[key]
                row = score(d, config, setup, estimate(d, config, setup), model)
                rows.append(row)
                log.info("%s k=%g %s: rms_h %.3g m", config.name, k, model, row.rms_h_m)
                if progress is not None:
                    progress(1)
    return rows
