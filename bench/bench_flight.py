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


def run(speedup: float, base_port: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        code = tsitl(
            [
                "up",
                "--speedup",
                str(speedup),
                "--run-dir",
                str(run_dir),
                "--base-port",
                str(base_port),
                "--gcs",
                f"127.0.0.1:{base_port + 99}",
                "--no-progress",
            ]
        )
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
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; python {sys.version.split()[0]}")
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


if __name__ == "__main__":
    sys.exit(main())
