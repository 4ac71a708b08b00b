"""Benchmark of the live view as a browser shows it: how far the page lags the run.

Run with ``make bench-view`` (or ``.venv/bin/python bench/bench_view_browser.py
[--duration 60] [--speedup 1]``). It flies the paper's flight over UDP with
``tsitl up --view``, opens the view's page in Debian's headless Chromium (over its
DevTools pipe, tests/cdp.py), and every few seconds asks the web viewer what it
holds (its WebHandle saves the recording) and the ground's store what the run has
stored. The lag is the difference, in sim seconds of frames (at speedup 1, wall
seconds). Target (issue 29): within 2 s of the run at speedup 1. Asserts nothing.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import platform
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ground.outputs.rerun_view import rrd_rows
from tests.cdp import Browser, CdpError
from tests.conftest import free_base_port
from tests.test_view_browser import SAVE

TARGET_S = 2.0
FRAME_S = 0.1


def run_epoch(run_dir: Path) -> float | None:
    """The run's epoch (Unix s of its sim time 0), from its start handshake's epoch file;
    None until it is written."""
    try:
        return float(json.loads((run_dir / "sync" / "epoch").read_text())["epoch"])
    except (OSError, KeyError, ValueError):
        return None


def fly(duration_s: float, speedup: float, root: Path, every_s: float) -> list[float]:
    """One run with --view, watched in the browser; the lags seen, s."""
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is not installed (make tools installs it)"
    run_dir = root / f"run-{speedup:g}"
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--view", "--no-progress"]
    cmd += ["--duration", str(duration_s), "--run-dir", str(run_dir), "--speedup", str(speedup)]
    cmd += ["--base-port", str(free_base_port())]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    url = None
    for line in proc.stdout:
        if m := re.search(r"the live view is at (http://127\.0\.0\.1:\d+/\S+)", line):
            url = m.group(1)
            break
    assert url, "no view URL"
    lags: list[float] = []
    rrd = root / "held.rrd"
    args = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
    with Browser(chromium, args) as browser:
        page = browser.new_page(1400, 900)
        page.goto(url)
        page.wait_for("window._handle !== undefined")
        deadline = time.monotonic() + duration_s + 60.0
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(every_s)
            epoch = run_epoch(run_dir)
            asked = time.time()
            try:
                rrd.write_bytes(base64.b64decode(page.evaluate(f"({SAVE})()")))
                held = rrd_rows(str(rrd)).get("/formation/truth", 0)
            except (CdpError, ValueError, RuntimeError, OSError):
                continue
            if epoch is None:
                continue
            # frames whose last slot had passed when the page was asked
            flown = min(duration_s, (asked - epoch) * speedup) / FRAME_S
            lag = max(0.0, flown - held) * FRAME_S / speedup
            lags.append(lag)
            print(f"  {flown:.0f} frames flown, the page holds {held}: lag {lag:.1f} s", flush=True)
            if held >= duration_s / FRAME_S:
                break
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    return lags


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--every", type=float, default=3.0, help="seconds between two looks")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}")
    print(f"date: {time.strftime('%Y-%m-%d')}; {args.duration:g} s of the paper's flight")
    print(f"target: the page within {TARGET_S:g} s of the run at speedup 1")
    with tempfile.TemporaryDirectory(prefix="bench-view-browser-") as tmp:
        lags = fly(args.duration, args.speedup, Path(tmp), args.every)
    if not lags:
        print("no look at the page succeeded")
        return 1
    # the page loads Rerun's viewer, then takes what the run sent meanwhile: from the
    # first look at which it is within the target, the worst lag
    caught = next((i for i, lag in enumerate(lags) if lag <= TARGET_S), len(lags))
    after = lags[caught:]
    worst = max(after) if after else float("inf")
    median = statistics.median(lags)
    print(
        f"| speedup {args.speedup:g} | {len(lags)} looks every {args.every:g} s | caught up at "
        f"look {caught + 1} (lags before it: {', '.join(f'{v:.1f}' for v in lags[:caught])} s) "
        f"| then worst {worst:.1f} s, median {median:.1f} s "
        f"| {'met' if worst <= TARGET_S else 'NOT met'} |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
