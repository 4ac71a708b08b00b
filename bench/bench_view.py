"""Benchmark of the live view: how often the ground sends the viewer what it has.

Run with ``make bench-view`` (or ``.venv/bin/python bench/bench_view.py
[--duration 60] [--speedup 1,25] [--lockstep]``). For each pace it flies the
paper's flight over UDP with ``tsitl -v up --view``, reads the ground's log of
every batch it sent to Rerun's viewer (wall and sim time), and prints the
update rate (batches per wall second over the flight), the longest wall gap
between two batches and the longest sim lag of the view behind the run at a
batch. Then it stops the held view (SIGINT). Target (issue 21): updated at
2 Hz or more at any speedup, i.e. no gap over 0.5 s. Asserts nothing.
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.conftest import free_base_port

BATCH = re.compile(r"view: (\d+) frames sent \(batch (\d+)\) at wall ([\d.]+), sim ([\d.]+)")
TARGET_HZ = 2.0


def fly(duration_s: float, speedup: float | None, root: Path) -> dict[str, float]:
    """One run with --view; its batches' figures."""
    run_dir = root / f"run-{speedup or 'lockstep'}"
    cmd = [sys.executable, "-m", "emulator.cli", "-v", "up", "--view", "--no-progress"]
    cmd += ["--duration", str(duration_s), "--run-dir", str(run_dir)]
    cmd += ["--base-port", str(free_base_port())]
    cmd += ["--lockstep"] if speedup is None else ["--speedup", str(speedup)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if "the run is over" in line:
            break
    proc.send_signal(signal.SIGINT)
    lines += proc.stdout.readlines()
    proc.wait(timeout=60)
    batches = [(float(m[2]), float(m[3]), int(m[0])) for m in BATCH.findall("".join(lines))]
    if len(batches) < 2:  # a rate needs two
        return {"batches": float(len(batches))}
    walls = [b[0] for b in batches]
    gaps = [b - a for a, b in itertools.pairwise(walls)]
    span = walls[-1] - walls[0]
    return {
        "batches": float(len(batches)),
        "frames": float(sum(b[2] for b in batches)),
        "rate_hz": (len(batches) - 1) / span if span > 0 else float("inf"),
        # while the run flies; the last batch is the ground's final flush at its end
        "max_gap_s": max(gaps[:-1]) if len(gaps) > 1 else gaps[0],
        "last_gap_s": gaps[-1],
        "wall_s": span,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--speedup", default="1,25", help="comma-separated paces")
    ap.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()
    paces: list[float | None] = [float(v) for v in args.speedup.split(",") if v]
    if args.lockstep:
        paces.append(None)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}")
    print(f"date: {time.strftime('%Y-%m-%d')}; {args.duration:g} s of the paper's flight a run")
    print(f"target: updated at {TARGET_HZ:g} Hz or more (no gap over {1 / TARGET_HZ:g} s)")
    print(
        "| pace | batches | frames | update rate, Hz | longest gap in flight, s "
        "| gap to the final flush, s | met |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        for pace in paces:
            r = fly(args.duration, pace, Path(tmp))
            name = "lockstep" if pace is None else f"speedup {pace:g}"
            if "rate_hz" not in r:
                print(f"| {name} | {r['batches']:.0f} | - | - | - | - | no |")
                continue
            met = r["max_gap_s"] <= 1 / TARGET_HZ + 0.05
            print(
                f"| {name} | {r['batches']:.0f} | {r['frames']:.0f} | {r['rate_hz']:.2f} "
                f"| {r['max_gap_s']:.3f} | {r['last_gap_s']:.3f} | {'yes' if met else 'no'} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
