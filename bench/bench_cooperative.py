"""Benchmark of cooperative positioning under GNSS jamming (issue 22): every target, measured.

Run with ``make bench-cooperative`` (or ``.venv/bin/python bench/bench_cooperative.py
[--seeds 4] [--duration 300] [--json FILE]``). Two formations, the paper's
(Tables 1-2, the first 300 s: the straight leg) and a ring of 8 members
around the leader (``[formation] pattern = "leader_centred"``, 300 m), each
UAV with a 1 m baro, the inertial sensor of emulator.models.inertial.MODELLED,
GNSS of k = 0.5 m white, two-way ranging between every pair at the radio's
link budget. A GNSS jammer takes every UAV's GNSS at 10 s but, in the first
case, two members' (the first two); in the second, everyone's. Scored from
30 s on, for the factor-graph smoother (coop_smoother), the distributed
filter with covariance intersection (coop_ci) and, for contrast, the naive
distributed filter (coop_naive). Then the table at k = 0.1, 0.5 and 3, and
the cost of the ranges (N(N - 1) / 2 a frame).

It prints each target with its figure, met or not, and the machine; it
asserts nothing.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from emulator import FormationFlight
from emulator.coop.network import all_pairs
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.study import cooperative as coop
from emulator.study import cooperative_bounds as bounds

METHODS = ("coop_smoother", "coop_ci", "coop_naive")
JAM_AT_S, SCORE_FROM_S = 10.0, 30.0
#: the smoother's marginal covariances once a second (each costs what an update does);
#: its NEES is taken at those epochs
OPTIONS: dict[str, dict[str, object]] = {"coop_smoother": {"covariance_every": 10}}


def flight_of(geometry: str) -> FormationFlight:
    if geometry == "paper":
        return FormationFlight(load_scenario())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ring-8.toml"
        path.write_text(
            f'extends = "{DEFAULT_SCENARIO}"\nname = "ring-8"\n'
            '[formation]\npattern = "leader_centred"\nmembers = 8\nspacing_m = 300.0\n'
        )
        return FormationFlight(load_scenario(path))


def case(args: tuple[str, str, float, int, float]) -> bounds.CaseResult:
    geometry, gnss, k, seeds, duration = args
    flight = flight_of(geometry)
    sysids = flight.states([0.0]).sysids
    keep = sysids[1:3] if gnss == "two keep" else ()
    setup = coop.CoopSetup(
        k_m=k,
        jammers=(coop.jam_all_but(sysids, keep, JAM_AT_S),),
        duration_s=duration,
        seeds=seeds,
    )
    return bounds.evaluate(
        f"{geometry}, {gnss}, k {k:g}", flight, setup, METHODS, from_s=SCORE_FROM_S
    )


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def report_main(
    results: dict[tuple[str, str, float], bounds.CaseResult], seeds: int
) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for geometry in ("paper", "ring of 8"):
        r = results[(geometry, "two keep", 0.5)]
        sm, ci = r.scores["coop_smoother"], r.scores["coop_ci"]
        den = sm.denied
        worst = float(np.max(sm.rms_h_m[den] / sm.snapshot_h_m[den]))
        worst_ci = float(np.max(ci.rms_h_m[den] / ci.snapshot_h_m[den]))
        print(f"\n{geometry}, two members keep GNSS, k = 0.5 (denied: {int(den.sum())} UAVs)")
        print(
            f"  denied UAVs' horizontal RMS / snapshot bound, worst: smoother {worst:.2f}, "
            f"filter {worst_ci:.2f} (target <= 1.2: {verdict(max(worst, worst_ci) <= 1.2)})"
        )
        below = bool(np.all(sm.rms_h_m <= ci.rms_h_m))
        print(f"  smoother at or below the filter, every UAV: {verdict(below)}")
        print(f"    smoother {np.round(sm.rms_h_m, 3).tolist()} m")
        print(f"    filter   {np.round(ci.rms_h_m, 3).tolist()} m")
        print(
            f"  motion bound {np.round(sm.motion_h_m, 3).tolist()} m; "
            f"snapshot bound {np.round(sm.snapshot_h_m, 3).tolist()} m"
        )
        rows.append(
            {
                "case": f"{geometry}, two keep",
                "worst_ratio_smoother": worst,
                "worst_ratio_filter": worst_ci,
                "smoother_below_filter": below,
            }
        )
        for name, s in (
            ("smoother", sm),
            ("filter (CI)", ci),
            ("naive filter", r.scores["coop_naive"]),
        ):
            lo, hi = s.nees_band
            ok = lo <= s.nees <= hi
            print(
                f"  NEES {name}: {s.nees:.2f} in [{lo:.2f}, {hi:.2f}]: {verdict(ok)} "
                f"({100 * s.nees_inside:.0f} % of epochs inside)"
            )
    return rows + report_none(results, seeds)


def report_none(
    results: dict[tuple[str, str, float], bounds.CaseResult], seeds: int
) -> list[dict[str, object]]:
    """The targets with no UAV keeping GNSS: relative positions, drift, NEES."""
    from scipy.stats import chi2

    rows: list[dict[str, object]] = []
    for geometry in ("paper", "ring of 8"):
        r = results[(geometry, "none keep", 0.5)]
        span = f"from {JAM_AT_S:g} s to {r.setup.duration_s:g} s"
        print(f"{geometry}, no UAV keeps GNSS, k = 0.5 ({span})")
        for name in ("coop_smoother", "coop_ci"):
            s = r.scores[name]
            limit = s.drift_bound_m * float(np.sqrt(chi2.ppf(0.975, 2 * seeds) / (2 * seeds)))
            print(
                f"  {name}: relative positions 3-D RMS {s.relative_rms_m:.3f} m, their bound "
                f"{s.relative_bound_m:.3f} m (target <= 1 m: {verdict(s.relative_rms_m <= 1.0)}); "
                f"formation drift at the end {s.drift_end_m:.2f} m, the inertial model's bound "
                f"{s.drift_bound_m:.2f} m (within its 97.5 % point {limit:.2f} m: "
                f"{verdict(s.drift_end_m <= limit)})"
            )
            lo, hi = s.nees_band
            print(f"    NEES {s.nees:.2f} in [{lo:.2f}, {hi:.2f}]: {verdict(lo <= s.nees <= hi)}")
            rows.append(
                {
                    "case": f"{geometry}, none keep, {name}",
                    "relative_rms_m": s.relative_rms_m,
                    "relative_bound_m": s.relative_bound_m,
                    "drift_end_m": s.drift_end_m,
                    "drift_bound_m": s.drift_bound_m,
                    "nees": s.nees,
                }
            )
    return rows


def report_table(
    results: dict[tuple[str, str, float], bounds.CaseResult],
) -> list[dict[str, object]]:
    print("\nThe denied UAVs' horizontal RMS, m (mean over them), two members keeping GNSS:")
    print(
        f"{'formation':<11} {'k m':>5} {'snapshot CRB':>13} {'motion CRB':>11} "
        f"{'filter (CI)':>12} {'smoother':>9} {'naive':>7}"
    )
    rows: list[dict[str, object]] = []
    for geometry in ("paper", "ring of 8"):
        for k in (0.1, 0.5, 3.0):
            r = results[(geometry, "two keep", k)]
            sm = r.scores["coop_smoother"]
            den = sm.denied
            vals = {
                "snapshot": float(np.mean(sm.snapshot_h_m[den])),
                "motion": float(np.mean(sm.motion_h_m[den])),
                "filter": float(np.mean(r.scores["coop_ci"].rms_h_m[den])),
                "smoother": float(np.mean(sm.rms_h_m[den])),
                "naive": float(np.mean(r.scores["coop_naive"].rms_h_m[den])),
            }
            print(
                f"{geometry:<11} {k:>5g} {vals['snapshot']:>13.3f} {vals['motion']:>11.3f} "
                f"{vals['filter']:>12.3f} {vals['smoother']:>9.3f} {vals['naive']:>7.3f}"
            )
            rows.append({"formation": geometry, "k_m": k, **vals})
    return rows


def cost_of_ranges() -> list[dict[str, float]]:
    """The ranges of one frame: N(N - 1) / 2 double-sided exchanges, and the smoother's
    and the filter's time per epoch against N (one seed, 20 s, exact data)."""
    print("\nranges a frame and the estimators' cost per epoch, every covariance each epoch"
          " (ring formations, 20 s):")  # fmt: skip
    out = []
    for members in (4, 8, 16):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "ring.toml"
            path.write_text(
                f'extends = "{DEFAULT_SCENARIO}"\nname = "ring-{members}"\n'
                f'[formation]\npattern = "leader_centred"\nmembers = {members}\nspacing_m = 300.0\n'
            )
            flight = FormationFlight(load_scenario(path))
        n = members + 1
        setup = coop.CoopSetup(duration_s=20.0, seeds=1)
        r = bounds.evaluate(
            f"ring {members}", flight, setup, ("coop_smoother", "coop_ci"), from_s=5.0
        )
        pairs = len(all_pairs(n))
        sm, ci = r.per_epoch_s["coop_smoother"], r.per_epoch_s["coop_ci"]
        print(
            f"  N = {n:>2}: {pairs:>3} ranges a frame; smoother {1e3 * sm:.1f} ms, "
            f"filter {1e3 * ci:.2f} ms an epoch (a frame is 100 ms)"
        )
        out.append({"uavs": n, "ranges": pairs, "smoother_ms": 1e3 * sm, "filter_ms": 1e3 * ci})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4, help="draws per case (default 4)")
    p.add_argument("--duration", type=float, default=300.0, help="sim seconds (default 300)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--json", type=Path, default=None, help="write the figures here too")
    p.add_argument(
        "--only", choices=("all", "none-keep"), default="all",
        help="none-keep: only the cases where no UAV keeps GNSS (their targets alone)",
    )  # fmt: skip
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    jobs = [(g, "two keep", k, args.seeds, args.duration)
            for g in ("paper", "ring of 8") for k in (0.5, 0.1, 3.0)]  # fmt: skip
    jobs += [(g, "none keep", 0.5, args.seeds, args.duration) for g in ("paper", "ring of 8")]
    if args.only == "none-keep":
        jobs = [j for j in jobs if j[1] == "none keep"]
    results: dict[tuple[str, str, float], bounds.CaseResult] = {}
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(case, j): j for j in jobs}
        for i, fut in enumerate(concurrent.futures.as_completed(futures), 1):
            g, gnss, k, _, _ = futures[fut]
            results[(g, gnss, k)] = fut.result()
            print(f"[{i}/{len(jobs)}] {g}, {gnss}, k {k:g}: {time.perf_counter() - t0:.0f} s",
                  flush=True)  # fmt: skip
    print(
        f"\n{args.seeds} draws a case, {args.duration:g} s at 10 Hz, jammer at {JAM_AT_S:g} s, "
        f"scored from {SCORE_FROM_S:g} s"
    )
    if args.only == "none-keep":
        doc: dict[str, object] = {"main": report_none(results, args.seeds)}
    else:
        doc = {"main": report_main(results, args.seeds), "table": report_table(results),
               "cost": cost_of_ranges()}  # fmt: skip
    wall = time.perf_counter() - t0
    print(
        f"\nwall {wall:.0f} s; machine: {platform.machine()}, {os.cpu_count()} cores; "
        f"python {sys.version.split()[0]}; {time.strftime('%Y-%m-%d')}"
    )
    if args.json is not None:
        args.json.write_text(json.dumps({**doc, "wall_s": wall, "seeds": args.seeds}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
