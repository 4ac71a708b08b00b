"""Benchmark of campaigns: the same grid on one Dask worker and on every core.

Run with ``make bench-campaign`` (or ``.venv/bin/python bench/bench_campaign.py
[--cells 16] [--duration 30]``). A grid of in-memory runs (`tsitl simulate`,
one core each) goes to a local Dask cluster of one worker, then of the
machine's cores, each time from nothing (no row kept); it prints the wall
time of each (the cluster's start included, and without it) and the
speed-up. Asserts nothing. Target (issue 12): >= 1.8x on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.study.campaign import Grid, run_campaign


def timed(grid: Grid, workers: int) -> tuple[float, float]:
    """(wall s all in, wall s of the cells alone) of one fresh campaign."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_campaign(grid, Path(tmp), workers=workers)
        return time.perf_counter() - t0, float(result["wall_s"])


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cells", type=int, default=16, help="seeds in the grid")
    parser.add_argument("--duration", type=float, default=30.0, help="sim s of each run")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f"machine: {platform.machine()}, {cores} cores; python {sys.version.split()[0]}")
    seeds = tuple(range(1, args.cells + 1))
    axes = (("seed", seeds), ("k", (0.5,)), ("model", ("white",)))
    grid = Grid(DEFAULT_SCENARIO, (("duration_s", args.duration),), axes)
    print(f"grid: {len(grid.cells())} runs of {args.duration:g} s of flight each")
    one, one_cells = timed(grid, 1)
    print(f"1 worker: {one:.1f} s wall ({one_cells:.1f} s from the first task to the table)")
    many, many_cells = timed(grid, cores)
    print(f"{cores} workers: {many:.1f} s wall ({many_cells:.1f} s from the first task)")
    verdict = "met" if one / many >= 1.8 else "NOT met"
    print(f"speed-up: {one / many:.2f}x all in, {one_cells / many_cells:.2f}x of the cells")
    print(f"target >= 1.8x on 2 cores: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
