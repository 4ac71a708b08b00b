"""Benchmark of formations of N members: the cost curve and the fix against N.

Run with ``make bench-formation`` (or ``.venv/bin/python bench/bench_formation.py
[--n 4,8,16,32,50] [--duration 20]``). Two parts, each printed as a table:

1. Cost: for each N, a ring of N members around the leader with a baro
   (``leader-centred-baro.toml`` with ``[formation] pattern = "leader_centred"``)
   flown by `tsitl up`, one process per UAV, paced at speedup 1 and then in
   lockstep: wall time of the flight, start-up, lost slots, and the CPU seconds
   per sim second of the leader, of all members and of the ground, counted
   from the start of the flight (the imports and set-up apart).
2. Accuracy, in memory (`tsitl simulate`, the same digest as over UDP): the
   paper's flight from 950 s (the end of the straight leg, the roll-in and the
   first turn) for N members in a ring and in a vee, ranging one-way (with a
   baro: ``wls_baro``) and two-way (``two-way-baro.toml``), k = 0.5 m white:
   the 3D RMS error and the availability.

Asserts nothing. Targets: N = 50 in real time at 10 Hz with 0 lost slots on 2
cores (issue 12); N = 50 in lockstep at least 5x real time (issue 20, its sim
seconds over the flight's wall seconds); the accuracy against N is a figure,
not a target.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import platform
import re
import sqlite3
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from emulator.cli import main as tsitl
from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.options import SimulateOptions

SCENARIOS = Path(DEFAULT_SCENARIO).parent


def scenario(folder: Path, base: str, pattern: str, n: int) -> Path:
    path = folder / f"{base}-{pattern}-{n}.toml"
    path.write_text(
        f'extends = "{SCENARIOS / (base + ".toml")}"\nname = "{pattern}-{n}"\n'
        f'[formation]\npattern = "{pattern}"\nmembers = {n}\nspacing_m = 300.0\n'
    )
    return path


def fly(path: Path, port: int, duration: float, *, lockstep: bool) -> dict[str, float]:
    """One `tsitl up` run; its figures."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        argv = ["up", "--scenario", str(path), "--duration", str(duration), "--speedup", "1"]
        argv += ["--run-dir", str(run_dir), "--base-port", str(port), "--no-progress"]
        argv += ["--out", f"127.0.0.1:{port + 299}"] + (["--lockstep"] if lockstep else [])
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # the table, not every run's lines
            code = tsitl(argv)
        wall = time.perf_counter() - t0
        s = json.loads((run_dir / "summary.json").read_text())
        flying = {}
        for log in (run_dir / "logs").glob("uav*.log"):
            m = re.search(r"([0-9.]+) s flying", log.read_text())
            flying[int(log.stem[3:])] = float(m.group(1)) if m else float("nan")
        return {
            "code": code,
            "wall_s": wall,
            "flight_s": s["wall_s"],
            "lost": s["lost_slots"],
            "availability": s["availability"],
            "leader_cpu": flying.pop(1, float("nan")),
            "members_cpu": sum(flying.values()),
            "ground_cpu": s.get("ground_cpu_flying_s", float("nan")),
            "digest": s["digest"],
        }


def accuracy(args: tuple[Path, str]) -> tuple[str, dict[str, object]]:
    """One in-memory run: its summary, with the horizontal RMS of its usable fixes."""
    path, key = args
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        opts = SimulateOptions(
            scenario=path, start_s=950.0, duration_s=60.0, k=0.5, model="white", run_dir=run_dir
        )
        summary = simulate(opts, plots=False)
        with sqlite3.connect(run_dir / "metrics.sqlite") as db:
            en = db.execute("SELECT err_e_m, err_n_m FROM fixes WHERE available").fetchall()
        h = [e * e + n * n for e, n in en]
        summary["horizontal_rms_m"] = math.sqrt(sum(h) / len(h)) if h else None
        return key, summary


def _cost(args: argparse.Namespace, ns: list[int], folder: Path) -> None:
    """The cost table: each N paced at speedup 1 and in lockstep, and the N = 50 targets."""
    print(f"\ncost: a ring of N with a baro, {args.duration:g} sim s, one process per UAV")
    head = (
        f"{'N':>3} {'pace':>9} {'wall s':>7} {'flight s':>9} {'lost':>5} "
        f"{'cpu/sim-s: leader':>18} {'members':>8} {'ground':>7} {'all':>6}"
    )
    print(head)
    port = iter(range(20000, 60000, 400))
    realtime_50: dict[str, float] | None = None
    lockstep_50: dict[str, float] | None = None
    for n in ns:
        path = scenario(folder, "leader-centred-baro", "leader_centred", n)
        for lockstep in (False, True):
            r = fly(path, next(port), args.duration, lockstep=lockstep)
            per = {k: r[k] / args.duration for k in ("leader_cpu", "members_cpu", "ground_cpu")}
            print(
                f"{n:>3} {'lockstep' if lockstep else 'speedup 1':>9} {r['wall_s']:>7.1f} "
                f"{r['flight_s']:>9.1f} {r['lost']:>5} {per['leader_cpu']:>18.3f} "
                f"{per['members_cpu']:>8.3f} {per['ground_cpu']:>7.3f} "
                f"{sum(per.values()):>6.3f}"
            )
            if n == 50 and not lockstep:
                realtime_50 = r
            if n == 50 and lockstep:
                lockstep_50 = r
    if realtime_50 is not None:
        ok = realtime_50["lost"] == 0 and realtime_50["availability"] == 1.0
        print(
            f"target N = 50 in real time at 10 Hz, 0 lost slots: "
            f"{realtime_50['lost']} lost, availability {realtime_50['availability']}, "
            f"{'met' if ok else 'NOT met'}"
        )
    if lockstep_50 is not None:
        pace = args.duration / lockstep_50["flight_s"]
        ok = lockstep_50["lost"] == 0 and pace >= 5.0
        print(
            f"target N = 50 in lockstep at least 5x real time (issue 20): {pace:.2f}x, "
            f"{lockstep_50['lost']} lost, {'met' if ok else 'NOT met'}"
        )


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", default="4,8,16,32,50", help="comma-separated member counts")
    parser.add_argument("--duration", type=float, default=20.0, help="sim s of each UDP run")
    parser.add_argument("--no-accuracy", action="store_true", help="the cost curve only")
    parser.add_argument("--no-cost", action="store_true", help="the accuracy table only")
    args = parser.parse_args()
    ns = [int(v) for v in args.n.split(",")]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.no_cost:
            _cost(args, ns, folder)
        if args.no_accuracy:
            return 0
        jobs = []
        for base, mode in (
            ("leader-centred-baro", "one-way + baro"),
            ("two-way-baro", "two-way + baro"),
        ):
            for pattern in ("leader_centred", "vee"):
                for n in ns:
                    key = f"{mode}|{pattern}|{n}"
                    jobs.append((scenario(folder, base, pattern, n), key))
        with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            results = dict(pool.map(accuracy, jobs))
        print(
            "\naccuracy: 950-1010 s of the paper's flight, k = 0.5 m white: horizontal RMS m / "
            "3D RMS m (availability); the baro's 1 m sigma sets the vertical"
        )
        print(f"{'ranging':<16}{'pattern':<16}" + "".join(f"{'N=' + str(n):>22}" for n in ns))
        for mode in ("one-way + baro", "two-way + baro"):
            for pattern in ("leader_centred", "vee"):
                cells = []
                for n in ns:
                    s = results[f"{mode}|{pattern}|{n}"]
                    text = [
                        "-" if s[k] is None else f"{float(s[k]):.3g}"  # type: ignore[arg-type]
                        for k in ("horizontal_rms_m", "error_rms_m")
                    ]
                    avail = float(s["availability"])  # type: ignore[arg-type]
                    cells.append(f"{text[0]} / {text[1]} ({avail:.2f})")
                print(f"{mode:<16}{pattern:<16}" + "".join(f"{c:>22}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
