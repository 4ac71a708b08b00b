"""`tsitl trajectory`, `tsitl sweep` and `tsitl demo`: functions with typed parameters.

The argparse handlers in :mod:`emulator.cli` only map flags to these; the
demo calls them directly.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from emulator.devices.navigation import ErrorModel
from emulator.fix.snapshot.solve import SNAPSHOT_METHODS as METHODS
from emulator.fix.snapshot.solve import SnapshotMethod as Method
from emulator.plan.scenario import Scenario, load_scenario
from emulator.truth.trajectory import FormationFlight

__all__ = [
    "cooperative_geometry",
    "geometry",
    "scenario_with",
    "sweep",
    "trajectory",
]

#: The k values of the demo's short study (the paper's 0.5 and 3, and exact data).
#: The sweep's table is at least this wide, so that no column wraps.
TABLE_WIDTH = 120


def _write_json(doc: dict[str, Any], path: Path, *, say: bool = True) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    if say:
        print(f"json -> {path}")


def scenario_with(
    path: Path | None, straight: Literal["geodesic", "ecef_chord"] | None = None
) -> Scenario:
    """The scenario file with the command-line overrides applied."""
    scenario = load_scenario(path)
    if straight is not None:
        flight = dataclasses.replace(scenario.flight, straight=straight)
        scenario = dataclasses.replace(scenario, flight=flight)
    return scenario


def trajectory(scenario: Scenario, *, rate_hz: float, csv: Path, plot: Path | None) -> int:
    """Write the truth tracks (CSV, and a plot like Figure 3)."""
    from emulator.study.truth_plots import plot_tracks
    from emulator.truth.tracks import write_csv

    flight = FormationFlight(scenario)
    truth = flight.states(flight.times(rate_hz))
    rows = write_csv(truth, csv)
    print(
        f"{scenario.name}: {flight.duration_s:.1f} s of flight, {len(truth.t_s)} epochs at "
        f"{rate_hz:g} Hz, {rows} rows -> {csv}"
    )
    if plot is not None:
        plot_tracks(truth, [u.name for u in scenario.uavs], plot)
        print(f"plot -> {plot}")
    return 0


def sweep(
    scenario: Scenario,
    *,
    ks: Sequence[float],
    methods: Sequence[Method],
    draws: int,
    model: ErrorModel,
    seed: int | None,
    rate_hz: float,
    json_path: Path,
    plots: Path | None,
    command: str,
) -> int:
    """The paper's error study: Monte Carlo over k, a JSON of rows, a table, plots."""
    from emulator.study.sweep import run_sweep
    from emulator.study.sweep_plots import plot_against_k, plot_trace

    for m in methods:
        if m not in METHODS:
            raise ValueError(f"unknown method {m!r}; expected one of {', '.join(METHODS)}")
    flight = FormationFlight(scenario)
    truth = flight.states(flight.times(rate_hz))
    seed = scenario.seed if seed is None else seed
    with Progress(
        TextColumn("sweep"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} draws"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task("sweep", total=len(ks) * len(methods) * draws)
        rows, traces = run_sweep(
            truth,
            ks,
            methods,
            draws=draws,
            model=model,
            seed=seed,
            progress=lambda n: bar.advance(task, n),
        )
    doc = {
        "scenario": scenario.name,
        "straight": scenario.flight.straight,
        "seed": seed,
        "rate_hz": rate_hz,
        "command": command,
        "rows": [r.to_dict() for r in rows],
    }
    _write_json(doc, json_path, say=False)
    table = Table(title=f"k sweep, model {model}, {draws} draws x {len(truth.t_s)} epochs")
    for col in ("k", "method", "mean m", "var m²", "rms m", "p95 m", "|Δd| min-max m"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            f"{r.k:g}",
            r.method,
            f"{r.error_mean_m:.4g}",
            f"{r.error_var_m2:.4g}",
            f"{r.error_rms_m:.4g}",
            f"{r.error_p95_m:.4g}",
            f"{r.range_error_min_m:.3g}-{r.range_error_max_m:.3g}",
        )
    Console(width=max(TABLE_WIDTH, Console().width)).print(table)
    print(f"json -> {json_path}")
    if plots is not None:
        names = [m.name for m in scenario.members]
        for k in ks:
            plot_trace([t for t in traces if t.k == k], names, plots)
        plot_against_k(rows, plots)
        print(f"plots -> {plots}/")
    return 0


def geometry(
    scenario: Scenario, *, k_m: float, rate_hz: float, plot: Path | None, json_path: Path | None
) -> int:
    """The Cramér-Rao bound along the flight per configuration, and what would help."""
    from emulator.study.geometry import along_flight, formation_variants

    if not (k_m > 0.0 and rate_hz > 0.0):
        raise ValueError(f"--k {k_m} and --rate {rate_hz}: expected numbers > 0")
    flight = FormationFlight(scenario)
    truth = flight.states(flight.times(rate_hz))
    bounds = along_flight(truth, k_m)
    console = Console(width=max(TABLE_WIDTH, Console().width))
    table = Table(title=f"{scenario.name}: 1-sigma bound along the flight, range error {k_m:g} m")
    for col in ("configuration", "east m (median, max)", "north m", "up m"):
        table.add_column(col, justify="right")
    for name, sigma in bounds.items():
        cells = [f"{np.median(sigma[:, i]):.3g}, {np.max(sigma[:, i]):.3g}" for i in range(3)]
        table.add_row(name, *cells)
    console.print(table)
    variants = formation_variants(truth.position[0, 0], truth.position[0, 1:], k_m)
    names = list(bounds)
    vt = Table(title="the formation at the start, changed (east / north / up 1-sigma, m)")
    vt.add_column("formation")
    for name in names:
        vt.add_column(name, justify="right")
    for v in variants:
        vt.add_row(v.name, *("/".join(f"{x:.3g}" for x in v.sigma_enu_m[n]) for n in names))
    console.print(vt)
    one_way = names[0]
    best = min(variants, key=lambda v: float(np.hypot(*v.sigma_enu_m[one_way][:2])))
    horiz = float(np.hypot(*best.sigma_enu_m[one_way][:2]))
    print(f"for one-way ranging the bound favours: {best.name} (horizontal {horiz:.3g} m)")
    if json_path is not None:
        doc = {
            "scenario": scenario.name,
            "k_m": k_m,
            "rate_hz": rate_hz,
            "along_flight": {
                n: {"median_enu_m": np.median(b, axis=0).tolist(), "max_enu_m": b.max(0).tolist()}
                for n, b in bounds.items()
            },
            "variants": [
                {"name": v.name, "sigma_enu_m": {n: v.sigma_enu_m[n].tolist() for n in names}}
                for v in variants
            ],
        }
        _write_json(doc, json_path)
    if plot is not None:
        from emulator.study.geometry_plots import plot_bounds

        print(f"plot -> {plot_bounds(truth.t_s, bounds, k_m, plot)}")
    return 0


def campaign(
    grid_path: Path,
    out: Path,
    *,
    scheduler: str | None,
    workers: int | None,
    dry_run: bool,
    progress: bool,
) -> int:
    """`tsitl campaign`: the grid's cells on Dask, the table written; prints what was done."""
    from emulator.study.campaign import cells_table, load_grid, run_campaign

    grid = load_grid(grid_path)
    cells = grid.cells()
    if dry_run:
        for row in cells_table(cells):
            print(" ".join(f"{k}={v}" for k, v in row.items()))
        print(f"{len(cells)} cells")
        return 0
    where = scheduler or f"a local Dask cluster of {workers or os.cpu_count()} workers"
    print(f"tsitl campaign: {len(cells)} cells of {grid_path} on {where}, into {out}", flush=True)
    with Progress(
        TextColumn("campaign"), BarColumn(), TextColumn("{task.completed}/{task.total} cells"),
        TimeRemainingColumn(), console=Console(stderr=True), disable=not progress,
    ) as bar:  # fmt: skip
        task = bar.add_task("cells", total=len(cells))

        def on_row(row: dict[str, object], done: int, total: int) -> None:
            bar.update(task, completed=done)

        result = run_campaign(grid, out, scheduler=scheduler, workers=workers, on_row=on_row)
    print(
        f"{result['cells']} cells: {result['ran']} run now, {result['resumed']} kept from "
        f"before; {result['wall_s']:.1f} s wall, {result['cpu_s']:.1f} cell CPU s"
    )
    print(f"-> {out}/results.parquet, results.csv, campaign.png")
    return 0


def cooperative_geometry(
    scenario: Scenario,
    *,
    k_m: float,
    rate_hz: float,
    keep: Sequence[int] | None,
    jam_at_s: float,
    duration_s: float | None,
    plot: Path | None,
    json_path: Path | None,
) -> int:
    """Every UAV's cooperative bound along the flight: snapshot and with the inertial model.

    Every pair ranges two-way (the radio's link budget), every UAV has the
    scenario's baro and an inertial unit (the scenario's, or the study's when it
    is exact); GNSS is what the scenario's gnss_jammer faults leave, or, with
    ``keep``, only those UAVs' from ``jam_at_s`` on.
    """
    from emulator.devices.gnss import gnss_jammers
    from emulator.models.inertial import MODELLED
    from emulator.study import cooperative as coop
    from emulator.study import cooperative_bounds as bounds

    if not (k_m > 0.0 and rate_hz > 0.0):
        raise ValueError(f"--k {k_m} and --rate {rate_hz}: expected numbers > 0")
    flight = FormationFlight(scenario)
    ins = scenario.sensors.inertial
    motion = MODELLED if ins.exact else ins
    sysids = scenario.sysids
    if keep is not None:
        unknown = [s for s in keep if s not in sysids]
        if unknown:
            raise ValueError(f"--keep {unknown}: not UAVs of the scenario {list(sysids)}")
        jammers: tuple[Any, ...] = (coop.jam_all_but(sysids, keep, jam_at_s),)
    else:
        jammers = gnss_jammers(scenario.faults)
    duration = flight.duration_s if duration_s is None else min(duration_s, flight.duration_s)
    setup = coop.CoopSetup(
        k_m=k_m, baro_sigma_m=scenario.sensors.baro.sigma_m, motion=motion,
        radio=scenario.radio, jammers=jammers, rate_hz=rate_hz, duration_s=duration, seeds=1,
    )  # fmt: skip
    b = bounds.network_bounds(flight, setup)
    console = Console(width=max(TABLE_WIDTH, Console().width))
    title = (
        f"{scenario.name}: every UAV's cooperative bound, GNSS k {k_m:g} m, baro "
        f"{setup.baro_sigma_m:g} m, two-way ranges between all {len(b.sysids)} UAVs"
    )
    table = Table(title=title)
    for col in ("UAV", "no GNSS, % of epochs", "snapshot h m (median, max)", "snapshot v m",
                "with inertial h m (median, max)", "with inertial v m"):  # fmt: skip
        table.add_column(col, justify="right")

    def cell(x: np.ndarray) -> str:
        finite = x[np.isfinite(x)]
        if len(finite) < len(x) // 2:
            return "unbounded"
        worst = "inf" if not np.isfinite(x).all() else f"{np.max(x):.3g}"
        return f"{np.median(x):.3g}, {worst}"

    rows = []
    for i, s in enumerate(b.sysids):
        share = 100.0 * float(b.denied[:, i].mean())
        table.add_row(str(s), f"{share:.0f}", cell(b.snapshot_h_m[:, i]),
                      cell(b.snapshot_v_m[:, i]), cell(b.motion_h_m[:, i]),
                      cell(b.motion_v_m[:, i]))  # fmt: skip
        rows.append({
            "sysid": s, "denied_share": share,
            "snapshot_h_median_m": float(np.median(b.snapshot_h_m[:, i])),
            "motion_h_median_m": float(np.median(b.motion_h_m[:, i])),
            "motion_h_end_m": float(b.motion_h_m[-1, i]),
        })  # fmt: skip
    console.print(table)
    if not np.isfinite(b.snapshot_h_m).any():
        print("no UAV has GNSS: the snapshot leaves the formation's translation and its rotation"
              " about the vertical free; only the inertial model bounds them")  # fmt: skip
    if json_path is not None:
        doc = {"scenario": scenario.name, "k_m": k_m, "rate_hz": rate_hz, "uavs": rows}
        _write_json(doc, json_path)
    if plot is not None:
        from emulator.study.cooperative_plots import plot_network_bounds

        print(f"plot -> {plot_network_bounds(b, plot)}")
    return 0
