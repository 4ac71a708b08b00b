"""Benchmark of the GCS view: what MAVProxy measures of a run, and replaying its recording.

Run with ``make bench-gcs`` (or ``.venv/bin/python bench/bench_gcs.py
[--duration 90]``). It flies the paper's flight over UDP at speedup 1 with
MAVProxy on the GCS output recording its own tlog (``--forward-ranging``),
fetches every UAV's parameters ``--fetches`` times each through MAVProxy's
``param fetch``, and prints the fetch times (min/median/max), MAVProxy's
``link`` loss at the end, then replays the run's flight.tlog and MAVProxy's
tlog and prints each replay's speed (sim seconds per wall second) and
whether its digest is the run's. Asserts nothing. Targets (issue 11): 0%
loss, a parameter fetch in under 2 s, replay digest equal to the run's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from emulator.cli import main as tsitl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' MAVProxy driver
from tests.conftest import free_base_port, gcs_port
from tests.mavproxy_driver import MavProxy

#: pymavlink's own minimum gap between two PARAM_REQUEST_LIST on one link (2 s), after
#: MAVProxy's own fetch when a vehicle is selected, and a margin
PYMAVLINK_FETCH_GAP_S = 4.0


def _summary(run_dir: Path) -> dict[str, Any]:
    return dict(json.loads((run_dir / "summary.json").read_text()))


def fly(tmp: Path, duration: float, fetches: int) -> dict[str, Any]:
    base = free_base_port()
    mp = MavProxy(gcs_port(base), tmp, logfile=tmp / "mavproxy.tlog")
    argv = ["up", "--run-dir", str(tmp / "run"), "--base-port", str(base), "--no-progress"]
    argv += ["--out", f"127.0.0.1:{gcs_port(base)}", "--forward-ranging"]
    argv += ["--duration", str(duration), "--speedup", "1"]
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(tsitl(argv)), daemon=True)
    thread.start()
    end = time.monotonic() + duration - 3.0  # `link` while the run is still live
    times: list[float] = []
    try:
        mp.wait_for_vehicles({1, 2, 3, 4, 5}, timeout=60.0)
        for i in range(fetches):
            for sysid in (1, 2, 3, 4, 5):
                mp.send(f"vehicle {sysid}")
                mp.expect(rf"Set vehicle {sysid}", timeout=10.0)
                # MAVProxy fetches a vehicle's parameters by itself when it first selects
                # it, and pymavlink sends PARAM_REQUEST_LIST at most once in 2 s on a link
                # (its param_fetch_all): a fetch sooner would wait for MAVProxy's retry
                time.sleep(PYMAVLINK_FETCH_GAP_S)
                sent = mp.send("param fetch")
                n = 4 if sysid == 1 else 5  # the leader has no SIM_NAV_K
                got, _ = mp.expect(rf"Received {n} parameters", timeout=30.0, after=sent)
                times.append(got - sent)
            print(f"  fetch round {i + 1}/{fetches}: {times[-5:]}", flush=True)
        time.sleep(max(1.0, end - time.monotonic()))
        link = mp.link()
        thread.join(timeout=duration + 120.0)
    finally:
        mp.close()
    return {"code": result, "fetch_s": times, "link": link}


def replay(tmp: Path, name: str, tlog: Path | None) -> dict[str, Any]:
    argv = ["replay", str(tmp / "run"), "--run-dir", str(tmp / name)]
    argv += [] if tlog is None else ["--tlog", str(tlog)]
    t0 = time.perf_counter()
    code = tsitl(argv)
    wall = time.perf_counter() - t0
    return {"code": code, "wall_s": wall, **_summary(tmp / name)}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=90.0, help="sim seconds flown")
    parser.add_argument("--fetches", type=int, default=4, help="param fetches of each UAV")
    parser.add_argument("--keep", type=Path, default=None, help="keep the runs in this folder")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name) if args.keep is None else args.keep
        tmp.mkdir(parents=True, exist_ok=True)
        r = fly(tmp, args.duration, args.fetches)
        run = _summary(tmp / "run")
        fetch = r["fetch_s"]
        packets, lost, loss = r["link"]
        print(f"run: exit {r['code']}, frames {run['frames']}, lost slots {run['lost_slots']}")
        print(
            f"MAVProxy param fetch ({len(fetch)} fetches): min {min(fetch) * 1e3:.0f} ms, "
            f"median {statistics.median(fetch) * 1e3:.0f} ms, max {max(fetch) * 1e3:.0f} ms "
            f"(target < 2000 ms)"
        )
        print(f"MAVProxy link: {packets} packets, {lost} lost, {loss}% loss (target 0%)")
        for label, tlog in (("flight.tlog", None), ("MAVProxy's tlog", tmp / "mavproxy.tlog")):
            rep = replay(tmp, "rep-" + ("own" if tlog is None else "mavproxy"), tlog)
            same = rep["digest"] == run["digest"]
            print(
                f"replay of {label}: {rep['replay_sim_s_per_wall_s']:.0f} sim s per wall s "
                f"({rep['wall_s']:.1f} s wall), digest {rep['digest'][:16]} "
                f"{'=' if same else '!='} the run's {run['digest'][:16]}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
