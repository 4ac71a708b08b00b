"""`tsitl sweep --navigation`: the navigation study, its table, targets and plots."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from emulator.devices.navigation import ErrorModel
from emulator.plan.scenario import Scenario, load_scenario
from emulator.truth.trajectory import FlightTruth, FormationFlight

__all__ = ["navigation", "navigation_table"]

NAVIGATION_TABLE_WIDTH = 150


def navigation(
    scenario: Scenario,
    *,
    ks: Sequence[float],
    models: Sequence[ErrorModel],
    seeds: int,
    seed: int | None,
    rate_hz: float,
    json_path: Path,
    plots: Path | None,
    command: str,
    markdown_path: Path | None = None,
) -> int:
    """The navigation study: every configuration against its bound, integrity, recovery."""
    from emulator.plan.scenario import DEFAULT_SCENARIO
    from emulator.study import navigation as nav
    from emulator.study import navigation_report as report
    from emulator.study.navigation_plots import plot_configurations

    leader_centred = load_scenario(DEFAULT_SCENARIO.parent / "leader-centred.toml")
    truths: dict[nav.Formation, FlightTruth] = {}
    for name, sc in (("paper", scenario), ("leader-centred", leader_centred)):
        flight = FormationFlight(sc)
        truths[name] = flight.states(flight.times(rate_hz))  # type: ignore[index]
    seed = scenario.seed if seed is None else seed
    setup = nav.Setup(seeds=seeds, seed=seed, clock=scenario.leader_clock)
    with Progress(
        TextColumn("navigation study"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task("study", total=report.steps(ks, models))
        rows, integrity, recoveries, targets = report.run_all(
            truths, ks, models, setup, progress=lambda n: bar.advance(task, n)
        )
    doc = {
        "scenario": scenario.name,
        "seed": seed,
        "seeds": seeds,
        "rate_hz": rate_hz,
        "command": command,
        "rows": [r.to_dict() for r in rows],
        "integrity": [r.to_dict() for r in integrity],
        "recovery": [r.to_dict() for r in recoveries],
        "targets": [t.to_dict() for t in targets],
    }
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(doc, indent=2) + "\n")
    console = Console(width=max(NAVIGATION_TABLE_WIDTH, Console().width))
    console.print(navigation_table(rows, seeds, len(truths["paper"].t_s)))
    for t in targets:
        print(f"{'met   ' if t.met else 'MISSED'} {t.name}: {t.measured}")
    print(f"json -> {json_path}")
    if markdown_path is not None:
        markdown_path.parent.mkdir(parents=True, exist_ok=True)
        markdown_path.write_text(report.markdown(doc))
        print(f"markdown -> {markdown_path}")
    if plots is not None:
        print(f"plot -> {plot_configurations(rows, plots / 'configurations.png')}")
    return 0


def navigation_table(rows: Sequence[object], seeds: int, epochs: int) -> Table:
    """The study's rows as a rich table (the same columns as NAVIGATION.md)."""
    from emulator.study.navigation_score import NavRow

    table = Table(title=f"navigation study, {seeds} seeds x {epochs} epochs")
    cols = (
        "configuration",
        "k",
        "model",
        "3D mean",
        "3D rms",
        "3D p95",
        "h mean",
        "h rms",
        "h p95",
        "h bound",
        "rms/bound",
        "NEES",
    )
    for col in cols:
        if col == "configuration":
            table.add_column(col, justify="left", no_wrap=True)
        else:
            table.add_column(col, justify="right")
    for r in rows:
        assert isinstance(r, NavRow)
        table.add_row(
            r.configuration,
            f"{r.k:g}",
            r.model,
            *(
                f"{v:.3g}"
                for v in (
                    r.mean_3d_m,
                    r.rms_3d_m,
                    r.p95_3d_m,
                    r.mean_h_m,
                    r.rms_h_m,
                    r.p95_h_m,
                    r.bound_h_m,
                )
            ),
            "-" if r.rms_over_bound != r.rms_over_bound else f"{r.rms_over_bound:.3f}",
            f"{r.nees:.3g}",
        )
    return table
