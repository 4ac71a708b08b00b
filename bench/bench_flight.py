"""Benchmark of the networked emulator: the whole paper flight over UDP on loopback.

Run with ``make bench-flight`` (or ``.venv/bin/python bench/bench_flight.py
[--speedup 25,40,75] [--lockstep] [--simulate] [--busy 3]``). For each speedup it runs
`tsitl up` over the whole flight (11,250 frames, 1125 s of sim time) and
prints the wall time, the lost slots, the fix latency after each frame's last
slot (median and p99, wall ms) and the CPU time of every process; with
``--lockstep`` the same flight in lockstep, alone and then ``--busy`` times
with two busy loops on both cores; with ``--simulate`` the flight in memory
(``tsitl simulate``, its own process, timed all in). Asserts nothing; prints every target with
its figure and the machine. Targets (issue 20): paced at 75, no slot lost in
3 of 3 runs (``--repeat``) and at most 16 s all in, with the highest lossless
speedup tried; the fix latency p99 at most 2 ms at speedup 25; lockstep in at
most 15 s; the six processes' CPU for the flight at most 17 s (1.5 ms a
frame); ``tsitl simulate`` of the whole flight in at most 10 s, with the UDP runs'
digest; under load, lockstep loses no slot and gives the paced digest.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from emulator.cli import main as tsitl
from emulator.processes.profiling import top_functions


def run(
    speedup: float,
    base_port: int,
    profile: Path | None = None,
    duration: float | None = None,
    *,
    lockstep: bool = False,
) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        argv = ["up", "--speedup", str(speedup), "--run-dir", str(run_dir)]
        argv += ["--base-port", str(base_port), "--out", f"127.0.0.1:{base_port + 299}"]
        argv += ["--no-progress"] + (["--lockstep"] if lockstep else [])
        argv += [] if profile is None else ["--profile-dir", str(profile)]
        argv += [] if duration is None else ["--duration", str(duration)]
        t0 = time.perf_counter()
        code = tsitl(argv)
        wall = time.perf_counter() - t0
        summary = json.loads((run_dir / "summary.json").read_text())
        cpu = {}  # each process's CPU for the flight (not its imports and set-up)
        for log in sorted((run_dir / "logs").glob("uav*.log")):
            m = re.search(r"([0-9.]+) s flying", log.read_text())
            cpu[log.stem] = float(m.group(1)) if m else float("nan")
        cpu["ground"] = summary.get("ground_cpu_flying_s", float("nan"))
        return {"code": code, "wall_s": wall, "summary": summary, "cpu_s": cpu}


def _busy_loop(stop_at: float) -> None:
    while time.time() < stop_at:
        pass


def _show(title: str, r: dict[str, object]) -> dict[str, object]:
    s = r["summary"]
    assert isinstance(s, dict)
    print(
        f"\n{title}: exit {r['code']}, wall {r['wall_s']:.1f} s in all "
        f"(the ground's part: {s['wall_s']:.1f} s)"
    )
    print(
        f"  frames {s['frames']}, fixes {s['fixes']}, lost slots {s['lost_slots']}, "
        f"availability {s['availability']}"
    )
    if title.startswith("lockstep"):  # no wall clock in the run: its latency is sim time
        print("  fix latency: none to measure (lockstep: sim time waits for the fix)")
    else:
        med = s.get("fix_latency_median_ms", float("nan"))
        p99 = s.get("fix_latency_p99_ms", float("nan"))
        print(f"  fix latency after the last slot: median {med:.2f} ms, p99 {p99:.2f} ms (wall)")
    err = f"error mean {s['error_mean_m']:.3g} m, rms {s['error_rms_m']:.3g} m"
    print(f"  {err}; digest {s['digest'][:16]}")
    cpu = r["cpu_s"]
    assert isinstance(cpu, dict)
    total = sum(cpu.values())
    print(
        "  cpu s for the flight: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items())
        + f"; all {total:.1f} ({total / max(1, int(s['frames'])) * 1e3:.2f} ms a frame)"
    )  # fmt: skip
    return s


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _paced(args: argparse.Namespace, port: Iterator[int], digests: dict[str, str]) -> None:
    """Every speedup of ``--speedup`` paced (the highest ``--repeat`` times), and its targets."""
    speedups = [float(v) for v in args.speedup.split(",") if v]
    lossless: list[float] = []
    for sp in speedups:
        runs = args.repeat if sp == max(speedups) else 1
        walls, lost = [], []
        for n in range(runs):
            r = run(sp, next(port), duration=args.duration)
            s = _show(f"speedup {sp:g}" + (f", run {n + 1} of {runs}" if runs > 1 else ""), r)
            digests.setdefault(f"speedup {sp:g}", s["digest"])
            walls.append(float(r["wall_s"]))  # type: ignore[arg-type]
            lost.append(int(s["lost_slots"]))
        if not any(lost):
            lossless.append(sp)
        if sp == 25:
            p99 = s.get("fix_latency_p99_ms", float("nan"))
            print(
                f"  target fix latency p99 <= 2 ms at speedup 25: {p99:.2f} ms, "
                f"{_verdict(p99 <= 2.0)}"
            )
        if sp >= 75:
            clean = sum(1 for x in lost if x == 0)
            ok = clean == runs and max(walls) <= 16.0
            print(
                f"  target speedup {sp:g}: 0 lost in {runs} of {runs} runs, <= 16 s all in: "
                f"{clean} of {runs} lossless, walls {', '.join(f'{w:.1f}' for w in walls)} s, "
                f"{_verdict(ok)}"
            )
    best = f"{max(lossless):g}" if lossless else "none"
    print(
        f"\nhighest lossless speedup tried: {best} (tried {', '.join(f'{x:g}' for x in speedups)})"
    )


def _simulate(duration: float | None, digests: dict[str, str]) -> None:
    """``tsitl simulate`` as a user runs it (its own process: imports, figures and all),
    with the ground in its own process (the default on 2 cores) and all in one; its
    target and whether its digest is the UDP runs'."""
    walls: dict[int, float] = {}
    for processes in (2, 1):
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / "run"
            argv = [sys.executable, "-m", "emulator.cli", "simulate", "--run-dir", str(run_dir)]
            argv += ["--processes", str(processes)]
            argv += [] if duration is None else ["--duration", str(duration)]
            t0 = time.perf_counter()
            code = subprocess.run(argv, capture_output=True, check=False).returncode
            walls[processes] = wall = time.perf_counter() - t0
            summary = json.loads((run_dir / "summary.json").read_text())
        print(f"\nsimulate --processes {processes}: exit {code}, wall {wall:.1f} s in all")
        digest = summary["digest"]
        print(f"  frames {summary['frames']}, fixes {summary['fixes']}, digest {digest[:16]}")
        same = {k: v == digest for k, v in digests.items()}
        print(f"  the same digest as over UDP: {same}")
    print(f"  the ground in its own process: {walls[2] / walls[1]:.2f}x the wall of one process")
    wall = walls[2]
    print(f"  target simulate whole flight <= 10 s: {wall:.1f} s, {_verdict(wall <= 10.0)}")


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--speedup", default="25,40,75", help="comma-separated speedups")
    parser.add_argument("--lockstep", action="store_true", help="also fly it in lockstep")
    parser.add_argument(
        "--simulate", action="store_true", help="also fly it in memory (tsitl simulate)"
    )
    parser.add_argument("--busy", type=int, default=3, help="lockstep runs under two busy loops")
    parser.add_argument("--repeat", type=int, default=3, help="runs at the highest speedup")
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
    digests: dict[str, str] = {}
    port = iter(range(19600, 60000, 400))
    _paced(args, port, digests)
    if args.lockstep:
        _lockstep(args, port, digests)
    if args.simulate:  # last: its digest against every UDP run's
        _simulate(args.duration, digests)
    return 0


def _lockstep(args: argparse.Namespace, port: Iterator[int], digests: dict[str, str]) -> None:
    """The flight in lockstep, its targets, then ``--busy`` runs beside two busy loops."""
    r = run(1.0, next(port), duration=args.duration, lockstep=True)
    s = _show("lockstep", r)
    digests["lockstep"] = s["digest"]
    wall = float(r["wall_s"])  # type: ignore[arg-type]
    print(f"  target lockstep whole flight <= 15 s: {wall:.1f} s, {_verdict(wall <= 15.0)}")
    cpu = sum(r["cpu_s"].values())  # type: ignore[attr-defined]
    print(
        f"  target six processes' CPU for the flight <= 17 s (1.5 ms a frame): {cpu:.1f} s, "
        f"{_verdict(cpu <= 17.0)}"
    )
    reference = digests.get("speedup 25", s["digest"])
    same = [s["digest"] == reference]
    lost = [s["lost_slots"]]
    import multiprocessing

    for n in range(args.busy):
        stop_at = time.time() + 600.0
        loops = [multiprocessing.Process(target=_busy_loop, args=(stop_at,)) for _ in range(2)]
        for p in loops:
            p.start()
        try:
            r = run(1.0, next(port), duration=args.duration, lockstep=True)
        finally:
            for p in loops:
                p.terminate()
                p.join()
        s = _show(f"lockstep under two busy loops, run {n + 1}", r)
        same.append(s["digest"] == reference)
        lost.append(s["lost_slots"])
    print(
        f"\ntarget lockstep under load: 0 lost slots and the paced digest every time: "
        f"lost {lost}, same digest {same}, {_verdict(all(same) and not any(lost))}"
    )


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
