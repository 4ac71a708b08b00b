"""Benchmark of the networked emulator: the whole paper flight over UDP on loopback.

Run with ``make bench-flight`` (or ``.venv/bin/python bench/bench_flight.py
[--speedup 25,30]``). For each speedup it runs `tsitl up` over the whole
flight (11,250 frames, 1125 s of sim time) and prints the wall time, the lost
slots, the fix latency after each frame's last slot (median and p99, wall
ms) and the CPU time of every process. Asserts nothing. Target (issue 4):
the whole flight in at most 60 s of wall time with zero lost slots.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

from emulator.cli import main as tsitl
from emulator.runtime.profiling import top_functions


def run(
    speedup: float, base_port: int, profile: Path | None = None, duration: float | None = None
) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        argv = ["up", "--speedup", str(speedup), "--run-dir", str(run_dir)]
        argv += ["--base-port", str(base_port), "--out", f"127.0.0.1:{base_port + 99}"]
        argv += ["--no-progress"]
        argv += [] if profile is None else ["--profile-dir", str(profile)]
        argv += [] if duration is None else ["--duration", str(duration)]
        t0 = time.perf_counter()
        code = tsitl(argv)
        wall = time.perf_counter() - t0
        summary = json.loads((run_dir / "summary.json").read_text())
        cpu = {}
        for log in sorted((run_dir / "logs").glob("uav*.log")):
            m = re.search(r"cpu ([0-9.]+) s", log.read_text())
            cpu[log.stem] = float(m.group(1)) if m else float("nan")
        cpu["ground"] = summary.get("ground_cpu_s", float("nan"))
        return {"code": code, "wall_s": wall, "summary": summary, "cpu_s": cpu}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--speedup", default="25", help="comma-separated speedups")
    parser.add_argument(
        "--profile",
        type=Path,
        default=None,
        help="profile every process into this folder (at the first speedup) and print "
        "each role's top functions by own time; cProfile slows Python about twofold",
    )
    parser.add_argument("--duration", type=float, default=None, help="sim s (default: all)")
    parser.add_argument("--top", type=int, default=12, help="functions shown per role")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; python {sys.version.split()[0]}")
    if args.profile is not None:
        return profile_roles(float(args.speedup.split(",")[0]), args.profile, args)
    for i, sp in enumerate(float(v) for v in args.speedup.split(",")):
        r = run(sp, 19600 + 400 * i)
        s = r["summary"]
        assert isinstance(s, dict)
        print(
            f"\nspeedup {sp:g}: exit {r['code']}, wall {r['wall_s']:.1f} s in all "
            f"(the ground's part: {s['wall_s']:.1f} s)"
        )
        print(
            f"  frames {s['frames']}, fixes {s['fixes']}, lost slots {s['lost_slots']}, "
            f"availability {s['availability']}"
        )
        med = s.get("fix_latency_median_ms", float("nan"))
        p99 = s.get("fix_latency_p99_ms", float("nan"))
        print(f"  fix latency after the last slot: median {med:.2f} ms, p99 {p99:.2f} ms (wall)")
        err = f"error mean {s['error_mean_m']:.3g} m, rms {s['error_rms_m']:.3g} m"
        print(f"  {err}; digest {s['digest'][:16]}")
        cpu = r["cpu_s"]
        assert isinstance(cpu, dict)
        print("  cpu s: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()))
        verdict = "met" if r["wall_s"] <= 60.0 and s["lost_slots"] == 0 else "NOT met"
        print(f"  target <= 60 s wall with zero lost slots: {verdict}")
    return 0


def profile_roles(speedup: float, folder: Path, args: argparse.Namespace) -> int:
    """One run under cProfile; the top functions of every role."""
    r = run(speedup, 19600, profile=folder, duration=args.duration)
    s = r["summary"]
    assert isinstance(s, dict)
    print(f"speedup {speedup:g} under cProfile: lost slots {s['lost_slots']}, profiles in {folder}")
    for role in ("uav1", "uav2", "ground"):
        total, rows = top_functions(folder / f"{role}.prof", args.top)
        print(f"\n{role}: {total:.1f} s profiled; top {len(rows)} by own time")
        print(f"  {'own s':>7} {'cum s':>7} {'calls':>9}  function")
        for f in rows:
            print(f"  {f.own_s:7.2f} {f.cumulative_s:7.2f} {f.calls:9d}  {f.where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
