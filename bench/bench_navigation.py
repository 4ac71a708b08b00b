"""Benchmark of the navigation study: every configuration against its bound (issue 10).

Run with ``make bench-navigation`` (or ``.venv/bin/python bench/bench_navigation.py
[--draws 20] [--out DIR]``). It runs ``tsitl sweep --navigation`` over the whole
paper flight at the frame rate (11,251 epochs), k = 0.1, 0.5 and 3, both error
models and ``--draws`` seeds, and prints each target of docs/NAVIGATION.md with
its measured figure, met or missed, and the wall time and machine. Asserts
nothing: a target out of reach is reported with its figure.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from emulator.cli import main as tsitl


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, default=20, help="seeds per configuration (default 20)")
    p.add_argument("--out", type=Path, default=None, help="keep the JSON, Markdown and plot here")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        code = tsitl(
            ["sweep", "--navigation", "--k", "0.1,0.5,3", "--model", "both", "--draws",
             str(args.draws), "--json", str(out / "navigation.json"), "--markdown",
             str(out / "navigation.md"), "--plots", str(out)]
        )  # fmt: skip
        wall = time.perf_counter() - t0
        if code != 0:
            return code
        doc = json.loads((out / "navigation.json").read_text())
    targets = doc["targets"]
    met = sum(1 for t in targets if t["met"])
    print(f"\nmachine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {sys.version.split()[0]}")  # fmt: skip
    print(f"navigation study: {len(doc['rows'])} rows, {args.draws} seeds, wall {wall:.0f} s")
    print(f"targets met: {met} of {len(targets)} (each printed above with its figure)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
