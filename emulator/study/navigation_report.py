"""The navigation study as a whole: every run, the targets measured on them, the tables."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from emulator.devices.navigation import ErrorModel
from emulator.study.navigation import CONFIGURATIONS, Formation, Setup, draw
from emulator.study.navigation_checks import (
    IntegrityRates,
    Recovery,
    integrity_rates,
    recovery,
)
from emulator.study.navigation_score import BOUND_LIMIT_M, NavRow, run_study
from emulator.truth.trajectory import FlightTruth

__all__ = ["Target", "markdown", "run_all", "steps", "targets"]


#: The issue's targets (NAVIGATION.md): snapshot RMS within this of its bound
BOUND_TOLERANCE = 0.10
#: at k = 0.5 the best configuration with a baro: horizontal RMS and 3D mean, m
K_PAPER, TARGET_H_RMS_M, TARGET_MEAN_M = 0.5, 0.5, 0.87
#: at k = 3: its 3D mean, m (the paper's claimed 0.87 m and 5.22 m)
K_PAPER_HIGH, TARGET_MEAN_HIGH_M = 3.0, 5.22
NEES_IN_BAND = 0.95
RECOVERY_S = 5.0
DETECTION, FALSE_ALARM_FACTOR, EXCLUSION = 0.99, 2.0, 0.95


@dataclass(frozen=True)
class Target:
    """One target of the study, its measured figure and whether it is met."""

    name: str
    measured: str
    met: bool

    def to_dict(self) -> dict[str, str | bool]:
        return asdict(self)


def targets(
    rows: Sequence[NavRow],
    integrity: Sequence[IntegrityRates],
    recoveries: Sequence[Recovery],
) -> list[Target]:
    """The targets of NAVIGATION.md, each with its measured figure."""
    out: list[Target] = []
    for r in rows:
        if not r.configuration.startswith("EKF") and math.isfinite(r.rms_over_bound):
            out.append(
                Target(
                    f"{r.configuration}, k {r.k:g} {r.model}: horizontal RMS within 10% of the "
                    f"CRLB where it is < {BOUND_LIMIT_M:g} m",
                    f"RMS / bound {r.rms_over_bound:.3f} over {100 * r.epochs_under_limit:.0f}% "
                    "of the epochs",
                    abs(r.rms_over_bound - 1.0) <= BOUND_TOLERANCE,
                )
            )
    for k, model_rows in _by_k(rows).items():
        if k not in (K_PAPER, K_PAPER_HIGH):
            continue
        for model, group in model_rows.items():
            baro = [r for r in group if "baro" in r.configuration]
            if not baro:
                continue
            best = min(baro, key=lambda r: r.mean_3d_m)
            if k == K_PAPER:
                out.append(
                    Target(
                        f"best with baro, k 0.5 {model}: horizontal RMS <= 0.5 m, "
                        "3D mean <= 0.87 m",
                        f"{best.configuration}: horizontal RMS {best.rms_h_m:.3f} m, "
                        f"3D mean {best.mean_3d_m:.3f} m",
                        best.rms_h_m <= TARGET_H_RMS_M and best.mean_3d_m <= TARGET_MEAN_M,
                    )
                )
            else:
                out.append(
                    Target(
                        f"best with baro, k 3 {model}: 3D mean <= 5.22 m",
                        f"{best.configuration}: 3D mean {best.mean_3d_m:.3f} m",
                        best.mean_3d_m <= TARGET_MEAN_HIGH_M,
                    )
                )
    for r in rows:
        if r.configuration.startswith("EKF"):
            out.append(
                Target(
                    f"{r.configuration}, k {r.k:g} {r.model}: NEES in its 95% band over the flight",
                    f"{100 * r.nees_in_band:.1f}% of epochs in band, "
                    f"mean NEES {r.nees:.2f} (3 dof)",
                    r.nees_in_band >= NEES_IN_BAND,
                )
            )
    for rec in recoveries:
        out.append(
            Target(
                f"{rec.configuration}: back to its steady error < 5 s after a {rec.event}",
                f"{rec.recovered_after_s:.1f} s "
                f"(steady {rec.steady_m:.3f} m, peak excess {rec.peak_excess_m:.3f} m)",
                math.isfinite(rec.recovered_after_s) and rec.recovered_after_s < RECOVERY_S,
            )
        )
    for i in integrity:
        out.append(
            Target(
                f"integrity {i.configuration}, k {i.k:g}, {i.fault}: detection >= 99%, false "
                "alarms <= 2x configured, correct exclusion >= 95%",
                f"detection {100 * i.detection_rate:.2f}%, false alarms "
                f"{i.false_alarm_rate:.2e} (configured {i.false_alarm_configured:.0e}), "
                f"exclusion {_pct(i.correct_exclusion_rate)} (dof {i.dof})",
                i.detection_rate >= DETECTION
                and i.false_alarm_rate <= FALSE_ALARM_FACTOR * i.false_alarm_configured
                and i.correct_exclusion_rate >= EXCLUSION,
            )
        )
    return out


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f}%"


def _by_k(rows: Sequence[NavRow]) -> dict[float, dict[str, list[NavRow]]]:
    out: dict[float, dict[str, list[NavRow]]] = {}
    for r in rows:
        out.setdefault(r.k, {}).setdefault(r.model, []).append(r)
    return out


#: The study's integrity runs: the snapshot configurations with a redundancy.
INTEGRITY_CONFIGS = (
    "one-way + baro",
    "two-way + baro",
    "leader-centred one-way + baro",
    "leader-centred two-way + baro",
)
#: Its epochs: one in ``INTEGRITY_EVERY`` of the study's (epochs are independent).
INTEGRITY_EVERY = 10
#: The recovery runs: the filters through a clock step and an outage, at these times, s.
RECOVERY_EVENTS = (("clock_step", 300.0), ("outage", 600.0))
#: the window of the flight each recovery run flies: before and after the event, s
RECOVERY_WINDOW_S = (120.0, 60.0)


def _window(truth: FlightTruth, t0: float, t1: float, every: int = 1) -> FlightTruth:
    m = np.nonzero((truth.t_s >= t0) & (truth.t_s <= t1))[0][::every]
    return replace(
        truth,
        t_s=truth.t_s[m],
        position=truth.position[m],
        velocity=truth.velocity[m],
        geodetic=truth.geodetic[m],
        segment=truth.segment[m],
    )


def run_all(
    truths: dict[Formation, FlightTruth],
    ks: Sequence[float],
    models: Sequence[ErrorModel],
    setup: Setup,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[NavRow], list[IntegrityRates], list[Recovery], list[Target]]:
    """The whole study: the table, integrity, recovery, and the targets measured on them.

    ``progress`` counts steps: one per table row, integrity run and recovery run
    (:func:`steps`).
    """
    rows = run_study(truths, ks, models, setup, progress=progress)
    by_name = {c.name: c for c in CONFIGURATIONS}
    integrity: list[IntegrityRates] = []
    for name in INTEGRITY_CONFIGS:
        config = by_name[name]
        t = truths[config.formation]
        sparse = _window(t, float(t.t_s[0]), float(t.t_s[-1]), INTEGRITY_EVERY)
        for ik, k in enumerate(ks):
            if k > 0.0:
                integrity += integrity_rates(draw(sparse, setup, k, "white", ik), config, setup)
            if progress is not None:
                progress(1)
    recoveries: list[Recovery] = []
    k_rec = K_PAPER if K_PAPER in ks else max(ks)
    for config in (c for c in CONFIGURATIONS if c.estimator == "ekf"):
        t = truths[config.formation]
        for event, at_s in RECOVERY_EVENTS:
            before, after = RECOVERY_WINDOW_S
            if t.t_s[0] <= at_s - before and at_s + after <= t.t_s[-1]:
                piece = _window(t, at_s - before, at_s + after)
                recoveries.append(recovery(piece, config, setup, k_rec, event, at_s))
            if progress is not None:
                progress(1)
    return rows, integrity, recoveries, targets(rows, integrity, recoveries)


def steps(ks: Sequence[float], models: Sequence[ErrorModel]) -> int:
    """The number of progress steps of :func:`run_all`."""
    n_ekf = sum(1 for c in CONFIGURATIONS if c.estimator == "ekf")
    return (
        len(CONFIGURATIONS) * len(ks) * len(models)
        + len(INTEGRITY_CONFIGS) * len(ks)
        + n_ekf * len(RECOVERY_EVENTS)
    )


# -- the study as Markdown (docs/NAVIGATION.md) --------------------------------------------


def _f(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.3g}"


def markdown(doc: dict[str, object]) -> str:
    """The study's JSON document as Markdown tables: the rows, integrity, recovery, targets."""
    rows = doc["rows"]
    assert isinstance(rows, list)
    out = [
        f"Command: `{doc['command']}` ({doc['seeds']} seeds, {doc['rate_hz']} epochs/s, "
        f"seed {doc['seed']}).",
        "",
        "| configuration | k | model | 3D mean | 3D RMS | 3D p95 | h mean | h RMS | h p95 "
        "| h bound | RMS/bound | sigma_h | NEES | NIS/dof |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['configuration']} | {r['k']:g} | {r['model']} | "
            + " | ".join(
                _f(float(r.get(key, math.nan)))
                for key in (
                    "mean_3d_m", "rms_3d_m", "p95_3d_m", "mean_h_m", "rms_h_m", "p95_h_m",
                    "bound_h_m", "rms_over_bound", "sigma_h_m", "nees", "nis_per_dof",
                )
            )
            + " |"
        )  # fmt: skip
    integrity = doc["integrity"]
    assert isinstance(integrity, list)
    out += [
        "",
        "| integrity: configuration | k | fault | dof | false alarms (configured) | detection "
        "| correct exclusion |",
        "|---|---|---|---|---|---|---|",
    ]
    for i in integrity:
        excl = float(i["correct_exclusion_rate"])
        out.append(
            f"| {i['configuration']} | {i['k']:g} | {i['fault']} | {i['dof']} | "
            f"{float(i['false_alarm_rate']):.2e} ({float(i['false_alarm_configured']):.0e}) | "
            f"{100 * float(i['detection_rate']):.2f}% | {_pct(excl)} |"
        )
    recoveries = doc["recovery"]
    assert isinstance(recoveries, list)
    out += [
        "",
        "| recovery: configuration | event | at, s | steady 3D RMS, m | peak excess, m "
        "| back after, s |",
        "|---|---|---|---|---|---|",
    ]
    for rec in recoveries:
        out.append(
            f"| {rec['configuration']} | {rec['event']} | {float(rec['at_s']):g} | "
            f"{float(rec['steady_m']):.3f} | {float(rec['peak_excess_m']):.3f} | "
            f"{_f(float(rec['recovered_after_s']))} |"
        )
    tgts = doc["targets"]
    assert isinstance(tgts, list)
    out += ["", "| target | measured | met |", "|---|---|---|"]
    for t in tgts:
        out.append(f"| {t['name']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |")
    return "\n".join(out) + "\n"
