"""Parameter campaigns: a grid of in-memory runs on Dask, one tidy table out.

A grid file (TOML) names a scenario, the options every run shares, the axes
to vary (any option of `tsitl simulate`: seed, k, model, method, duration_s,
start_s, align) and named scenario variants, each a table laid over the
scenario as a scenario's ``extends`` does (tables merge, arrays replace: a
variant's ``faults`` is its whole fault list)::

    [campaign]
    scenario = "paper.toml"      # relative to this file, or a packaged scenario
    duration_s = 30.0            # options every cell shares

    [grid]                       # the cells are the product of these lists
    seed = [1, 2, 3]
    k = [0.0, 0.5]
    method = ["closed_form", "wls"]

    [variants.ideal]             # optional; without them, the scenario as it is
    [variants.drift_1ppm.leader_clock]
    drift = 1.0e-6

Each cell is one `tsitl simulate` (deterministic, one core, no plots) run
by a Dask worker: by default on a :class:`distributed.LocalCluster` of the
machine's cores started inside the campaign (nothing to start by hand), or
on an existing cluster given by its scheduler's address. A finished cell's
row is written at once to OUT/cells/<key>.json (the key hashes what defines
the cell), so a killed campaign, started again, runs only the cells it has
no row for. At the end OUT/results.parquet and OUT/results.csv hold one row
per cell: its axes, its metrics and its digest (a re-run of the cell gives
the same digest), and OUT/campaign.png plots the error against the first
numeric axis.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.truth.config import ConfigError, read_toml
from protocol.extras import require

__all__ = [
    "AXES",
    "METRICS",
    "Cell",
    "Grid",
    "cells_table",
    "load_grid",
    "run_campaign",
    "run_cell",
    "write_table",
]

log = logging.getLogger(__name__)

#: the options of `tsitl simulate` a grid may vary or fix, and their types
AXES: dict[str, type] = {
    "seed": int,
    "k": float,
    "model": str,
    "method": str,
    "duration_s": float,
    "start_s": float,
    "align": bool,
}
#: what each row carries of its run's summary
#: below this availability a cell is greyed out in campaign.png
AVAILABLE_FROM = 0.9

METRICS = (
    "frames",
    "fixes",
    "availability",
    "error_mean_m",
    "error_rms_m",
    "error_p95_m",
    "bias_error_rms_m",
    "lost_slots",
    "digest",
)
_SECTIONS = {"campaign", "grid", "variants"}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of a campaign: its options and the scenario variant it flies."""

    options: tuple[tuple[str, Any], ...]
    variant: str = ""
    overlay: str = "{}"  # the variant's table, as canonical JSON

    @property
    def key(self) -> str:
        """Hash of what defines the cell: its row's file name and identity."""
        text = json.dumps(
            {"options": self.options, "variant": self.variant, "overlay": self.overlay},
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def axes(self) -> dict[str, Any]:
        return {"variant": self.variant, **dict(self.options)}


@dataclasses.dataclass(frozen=True)
class Grid:
    """A parsed grid file: the scenario, the shared options, the axes and the variants."""

    scenario: Path
    fixed: tuple[tuple[str, Any], ...]
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    variants: tuple[tuple[str, str], ...] = ()  # name, overlay as canonical JSON

    def cells(self) -> list[Cell]:
        """Every cell: the product of the axes, for each variant (or the scenario as is)."""
        names = [n for n, _ in self.axes]
        variants = self.variants or (("", "{}"),)
        out = []
        for (variant, overlay), values in itertools.product(
            variants, itertools.product(*(v for _, v in self.axes))
        ):
            options = tuple(sorted((*self.fixed, *zip(names, values, strict=True))))
            out.append(Cell(options, variant, overlay))
        return out


def _typed(name: str, value: Any, path: Path, key: str) -> Any:
    want = AXES[name]
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, want) or (want is int and isinstance(value, bool)):
        raise ConfigError(str(path), key, f"expected {want.__name__}, got {value!r}")
    return value


def _section(path: Path, table: dict[str, object], name: str) -> dict[str, Any]:
    value = table.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(str(path), name, "expected a table")
    return dict(value)


def _scenario_of(path: Path, name: Any) -> Path:
    if name is None:
        return DEFAULT_SCENARIO
    if not isinstance(name, str):
        raise ConfigError(str(path), "campaign.scenario", f"expected a file name, got {name!r}")
    local, packaged = path.parent / name, DEFAULT_SCENARIO.parent / name
    scenario = local if local.exists() else packaged
    if not scenario.exists():
        raise ConfigError(str(path), "campaign.scenario", f"no file {name!r} here or packaged")
    return scenario


def _axes_of(path: Path, grid: dict[str, Any], fixed: dict[str, Any]) -> list[tuple[str, Any]]:
    axes = []
    for name, values in grid.items():
        key = f"grid.{name}"
        if name not in AXES:
            raise ConfigError(str(path), key, f"unknown axis; known: {', '.join(AXES)}")
        if name in fixed:
            raise ConfigError(str(path), key, "also fixed in [campaign]")
        if not isinstance(values, list) or not values:
            raise ConfigError(str(path), key, "expected a non-empty list of values")
        typed = tuple(_typed(name, v, path, f"{key}[{i}]") for i, v in enumerate(values))
        axes.append((name, typed))
    return axes


def load_grid(path: Path) -> Grid:
    """Read and check a grid file; errors name the file, the key and what was expected."""
    table = read_toml(path)
    unknown = set(table) - _SECTIONS
    if unknown:
        known = ", ".join(sorted(_SECTIONS))
        raise ConfigError(str(path), sorted(unknown)[0], f"unknown section; known: {known}")
    camp = _section(path, table, "campaign")
    scenario = _scenario_of(path, camp.pop("scenario", None))
    fixed = []
    for name, value in camp.items():
        key = f"campaign.{name}"
        if name not in AXES:
            raise ConfigError(str(path), key, f"unknown option; known: {', '.join(AXES)}")
        fixed.append((name, _typed(name, value, path, key)))
    axes = _axes_of(path, _section(path, table, "grid"), camp)
    variants = []
    for name, overlay in _section(path, table, "variants").items():
        if not isinstance(overlay, dict):
            raise ConfigError(str(path), f"variants.{name}", "expected a table")
        variants.append((name, json.dumps(overlay, sort_keys=True)))
    grid = Grid(scenario, tuple(sorted(fixed)), tuple(axes), tuple(variants))
    # every cell's options checked, and each variant with each method built: a bad
    # cell fails now, naming it, not on a worker after the cluster started
    seen: set[tuple[str, object]] = set()
    for cell in grid.cells():
        _check_options(cell)
        which = (cell.variant, dict(cell.options).get("method"))
        if which not in seen:
            seen.add(which)
            _check_cell(grid, cell)
    return grid


def _check_options(cell: Cell) -> None:
    """The cell's own values (k, model, duration, seed, method's spelling) are valid."""
    from emulator.runtime.run.options import SimulateOptions

    try:
        SimulateOptions(**dict(cell.options))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"cell {cell.axes()}", "", str(exc)) from None


def _cell_options(scenario: Path, cell: Cell, run_dir: Path) -> Any:
    from emulator.runtime.run.options import SimulateOptions

    overlay = json.loads(cell.overlay)
    path = scenario
    if overlay:
        path = run_dir / "scenario.toml"
        run_dir.mkdir(parents=True, exist_ok=True)
        path.write_text(tomli_w.dumps({"extends": str(scenario.resolve()), **overlay}))
    return SimulateOptions(scenario=path, run_dir=run_dir / "run", **dict(cell.options))


def _check_cell(grid: Grid, cell: Cell) -> None:
    """The cell's scenario loads and its leader can run its method (the registry's one
    check, as for a single run): before any cell is sent to a worker."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            opts = _cell_options(grid.scenario, cell, Path(tmp))
            sc = opts.load_scenario()
            opts.node_config(sc, sc.leader.sysid)
        except ValueError as exc:  # ConfigError and MethodError too
            raise ConfigError(f"variant {cell.variant!r}", "", str(exc)) from None


def run_cell(cell: Cell, scenario: str) -> dict[str, Any]:
    """One cell, in memory, in a temporary folder: its row (axes, metrics, cpu_s)."""
    from emulator.modes.simulate import simulate

    t0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        summary = simulate(_cell_options(Path(scenario), cell, Path(tmp)), plots=False)
    row: dict[str, Any] = {"key": cell.key, **cell.axes()}
    row.update({m: summary.get(m) for m in METRICS})
    row["cpu_s"] = time.process_time() - t0
    return row


def _rows_done(cells_dir: Path, keys: set[str]) -> dict[str, dict[str, Any]]:
    done = {}
    for path in cells_dir.glob("*.json"):
        if path.stem in keys:
            done[path.stem] = json.loads(path.read_text())
    return done


def _write_row(cells_dir: Path, row: dict[str, Any]) -> None:
    tmp = cells_dir / f".{row['key']}.json.part"
    tmp.write_text(json.dumps(row, sort_keys=True))
    os.replace(tmp, cells_dir / f"{row['key']}.json")  # whole or absent, if killed


def _client(scheduler: str | None, workers: int | None) -> Any:
    distributed = require("distributed", "campaign")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster

    logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO is not the user's
    if scheduler is not None:
        return Client(scheduler)
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,  # a cell is single-threaded numpy and Python: one core each
        processes=True,
        host="127.0.0.1",  # scheduler and workers on loopback, on ports the OS picks
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.WARNING,
    )
    return Client(cluster)


def run_campaign(
    grid: Grid,
    out_dir: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
) -> dict[str, Any]:
    """Run the cells ``out_dir`` has no row for; write the table; what was done.

    ``on_row(row, done, total)`` is called as each cell finishes (progress).
    """
    as_completed = require("distributed", "campaign").as_completed

    cells = grid.cells()
    keys = {c.key for c in cells}
    if len(keys) != len(cells):
        raise ValueError("two cells of the grid are the same run: an axis repeats a value")
    cells_dir = out_dir / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    done = _rows_done(cells_dir, keys)
    todo = [c for c in cells if c.key not in done]
    t0 = time.perf_counter()
    ran = 0
    if todo:
        with _client(scheduler, workers) as client:
            futures = client.map(run_cell, todo, scenario=str(grid.scenario), pure=False)
            for fut in as_completed(futures):
                row = fut.result()
                _write_row(cells_dir, row)
                done[row["key"]] = row
                ran += 1
                if on_row is not None:
                    on_row(row, len(done), len(cells))
    rows = [done[c.key] for c in cells]
    write_table(rows, out_dir)
    return {
        "cells": len(cells),
        "ran": ran,
        "resumed": len(cells) - ran,
        "wall_s": time.perf_counter() - t0,
        "cpu_s": sum(float(r.get("cpu_s") or 0.0) for r in rows),
        "out": str(out_dir),
    }


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The key, the axes (variant first), the metrics, the cell's CPU time."""
    tail = [*METRICS, "cpu_s"]
    seen: dict[str, None] = {"key": None, "variant": None}
    for r in rows:
        seen.update(dict.fromkeys(sorted(c for c in r if c not in tail)))
    return [*seen, *(c for c in tail if any(c in r for r in rows))]


def write_table(rows: Sequence[Mapping[str, Any]], out_dir: Path) -> None:
    """results.parquet, results.csv and campaign.png of the campaign's rows."""
    pa = require("pyarrow", "campaign")
    pq = require("pyarrow.parquet", "campaign")

    columns = _columns(rows)
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    pq.write_table(table, out_dir / "results.parquet")
    with open(out_dir / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    _plot(rows, out_dir / "campaign.png")


def _numeric_axis(rows: Sequence[Mapping[str, Any]]) -> str | None:
    for name in ("k", "duration_s", "start_s", "seed"):
        values = {r.get(name) for r in rows}
        if len(values) > 1 and all(isinstance(v, int | float) for v in values):
            return name
    return None


def _plot(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """RMS error (median over the other axes, the spread as a band) against the first
    numeric axis that varies, a line per method and variant, with each point's
    availability below it; a bar chart without one. A point or bar whose availability
    is under :data:`AVAILABLE_FROM` is grey: its error is over too few fixes to compare."""
    import matplotlib.pyplot as plt

    from emulator.study.figures import save_figure  # it chose the Agg backend

    fig, (ax, ax_av) = plt.subplots(2, 1, figsize=(8, 6.5), height_ratios=(2, 1), sharex=True)
    x_name = _numeric_axis(rows)
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        label = " ".join(str(v) for v in (r.get("method"), r.get("variant")) if v)
        groups.setdefault(label or "all", []).append(r)
    for label, members in groups.items():
        if x_name is None:
            errs = [float(r["error_rms_m"]) for r in members if _finite(r.get("error_rms_m"))]
            avail = min(float(r.get("availability", 0.0)) for r in members)
            grey = avail < AVAILABLE_FROM
            ax.bar(label, max(errs) if errs else 0.0, color="0.75" if grey else None)
            ax_av.bar(label, avail, color="0.75" if grey else None)
            continue
        xs = sorted({float(r[x_name]) for r in members})
        med, lo, hi, av = [], [], [], []
        for x in xs:
            cell = [r for r in members if float(r[x_name]) == x]
            errs = sorted(float(r["error_rms_m"]) for r in cell if _finite(r.get("error_rms_m")))
            med.append(errs[len(errs) // 2] if errs else math.nan)
            lo.append(errs[0] if errs else math.nan)
            hi.append(errs[-1] if errs else math.nan)
            av.append(min(float(r.get("availability", 0.0)) for r in cell))
        (line,) = ax.plot(xs, med, "-", label=label)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        low = [a < AVAILABLE_FROM for a in av]
        for x, m, is_low in zip(xs, med, low, strict=True):
            style = {"mfc": "white", "mec": "0.6"} if is_low else {"color": line.get_color()}
            ax.plot([x], [m], "o", **style)
        ax_av.plot(xs, av, "o-", color=line.get_color(), label=label)
    units = {"k": "k, m", "duration_s": "duration, s", "start_s": "start, s", "seed": "seed"}
    ax_av.set_xlabel(units.get(x_name or "", "method, variant"))
    ax.set_ylabel("fix error RMS, m")
    ax_av.set_ylabel("availability (least)")
    ax_av.axhline(AVAILABLE_FROM, color="0.5", ls="--", lw=0.8)
    ax_av.set_ylim(-0.03, 1.03)
    if any(_finite(r.get("error_rms_m")) and float(r["error_rms_m"]) > 0 for r in rows):
        ax.set_yscale("symlog", linthresh=1e-6)
    ax.set_ylim(bottom=0.0)  # an RMS: the symlog's auto limits would run below zero
    ax.set_title(
        f"campaign: {len(rows)} runs (band: min to max over the other axes; "
        f"grey: availability under {AVAILABLE_FROM:g})"
    )
    for a in (ax, ax_av):
        a.grid(True, alpha=0.3)
    if x_name is not None:
        ax.legend(fontsize=8)
    save_figure(fig, path)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def cells_table(cells: Iterable[Cell]) -> list[dict[str, Any]]:
    """The cells' axes, for a dry run."""
    return [{"key": c.key, **c.axes()} for c in cells]
