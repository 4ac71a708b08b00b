"""The live view in a real browser: Debian's Chromium, headless, driven over its
DevTools pipe (tests/cdp.py).

`tsitl up --view` flies a short run (a fault window in it) in lockstep and
keeps its view up; `tsitl view RUN_DIR` shows a finished one. Each time the
page is opened as a user would, and the test asks the web viewer itself what
it holds (its WebHandle saves the recording it shows) and looks at a
screenshot. Every request the page makes is checked: nothing may leave
loopback (the page's guard refuses it; the page's route would catch it).
"""

from __future__ import annotations

import base64
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ground.outputs.rerun_view import ENTITIES, rrd_rows
from tests.cdp import Browser, CdpError
from tests.conftest import free_base_port

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]

PAPER = Path(__file__).resolve().parents[1] / "emulator" / "scenarios" / "paper.toml"
FAULT = """
[[faults]]
kind = "off"
sysids = [3]
start_s = 2.0
end_s = 4.0
"""
CHROMIUM = shutil.which("chromium")
#: saves the recording the web viewer holds, as base64 (the page's own API)
SAVE = """() => {
  const a = window._handle.save_recording();
  let s = "";
  for (let i = 0; i < a.length; i += 0x8000) {
    s += String.fromCharCode.apply(null, a.subarray(i, i + 0x8000));
  }
  return btoa(s);
}"""


def _scenario(tmp_path: Path) -> Path:
    path = tmp_path / "viewed.toml"
    path.write_text(PAPER.read_text().replace('name = "paper"', 'name = "viewed"') + FAULT)
    return path


def _look(page_url: str, tmp_path: Path, frames: int, fixes: int) -> dict[str, Any]:
    """Open the page; wait until the viewer holds ``frames`` frames and ``fixes`` fixes
    (a batch's entities stream one after another: its truth can be in before its fixes);
    what it shows."""
    assert CHROMIUM is not None
    rrd = tmp_path / "from_browser.rrd"
    args = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
    with Browser(CHROMIUM, args) as browser:
        page = browser.new_page(1400, 900)
        page.goto(page_url, timeout_s=120.0)
        page.wait_for("window._handle !== undefined", timeout_s=120.0)
        rows: dict[str, int] = {}
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            try:
                rrd.write_bytes(base64.b64decode(page.evaluate(f"({SAVE})()")))
                rows = rrd_rows(str(rrd))
            except (CdpError, ValueError, RuntimeError, OSError) as exc:
                print(f"no recording yet: {type(exc).__name__}: {exc}", file=sys.stderr)
                rows = {}
            truth, fix = rows.get("/formation/truth", 0), rows.get("/fix/error", 0)
            if truth >= frames and fix >= fixes and rows.get("/faults", 0) >= 2:
                break
            time.sleep(0.5)
        time.sleep(2.0)  # let the viewer draw what it holds
        shot = tmp_path / "view.png"
        page.screenshot(shot)
        outside = page.outside
    return {"rows": rows, "shot": shot, "outside": outside}


def _fixes(run_dir: Path) -> tuple[int, int]:
    """Frames and fixes in the run's store."""
    from ground.core.store import FixStore

    store = FixStore(run_dir / "metrics.sqlite")
    try:
        rows = store.all()
    finally:
        store.close()
    return len(rows), sum(r.available for r in rows)


def _check(seen: dict[str, Any], run_dir: Path) -> None:
    from PIL import Image

    frames, fixes = _fixes(run_dir)
    assert 0 < fixes < frames  # the fault's window: frames without a fix
    rows = seen["rows"]
    assert {f"/{e}" for e in ENTITIES} <= set(rows), sorted(rows)
    assert {f"/formation/reported/uav{s}" for s in (2, 3, 4, 5)} <= set(rows)
    assert rows["/formation/truth"] == frames
    assert rows["/fix/error"] == fixes
    assert rows["/faults"] == 2
    assert seen["outside"] == []
    pixels = np.asarray(Image.open(seen["shot"]).convert("RGB"), dtype=float)
    # not blank: the panels, the points and the text make many colours and contrast
    assert pixels.std() > 10.0
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200


@pytest.mark.timeout(400)
def test_up_with_view_shows_the_formation_in_a_real_browser(tmp_path: Path) -> None:
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (make tools installs it)")
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--scenario", str(_scenario(tmp_path))]
    cmd += ["--duration", "8", "--lockstep", "--view", "--run-dir", str(run_dir)]
    cmd += ["--base-port", str(free_base_port()), "--no-progress"]
    log = (tmp_path / "up.log").open("w+")
    up = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 180
        text = ""
        while "the run is over" not in text:
            assert up.poll() is None, Path(log.name).read_text()
            assert time.monotonic() < deadline, text
            time.sleep(0.3)
            text = Path(log.name).read_text()
        match = re.search(r"the live view is at (http://127\.0\.0\.1:\d+/\S+)", text)
        assert match, text
        # the run is over: its store is whole, and what the viewer must come to hold
        seen = _look(match.group(1), tmp_path, *_fixes(run_dir))
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=60) == 0
    finally:
        if up.poll() is None:
            up.kill()
            up.wait(timeout=30)
        log.close()
    out = Path(log.name).read_text()
    assert "the view is closed" in out and "Traceback" not in out
    # member 3 was off for two seconds: three of four heard, no fix there
    _check(seen, run_dir)
    assert (tmp_path / "run" / "view" / "viewer.log").exists()


@pytest.mark.timeout(400)
def test_view_of_a_finished_run_in_a_real_browser(tmp_path: Path) -> None:
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (make tools installs it)")
    from emulator.modes.simulate import simulate
    from emulator.runtime.run.options import SimulateOptions

    run_dir = tmp_path / "run"
    opts = SimulateOptions(scenario=_scenario(tmp_path), duration_s=6.0, run_dir=run_dir)
    simulate(opts, plots=False)
    cmd = [sys.executable, "-m", "emulator.cli", "view", str(run_dir), "--for", "300"]
    view = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert view.stdout is not None
        line = view.stdout.readline()
        match = re.search(r"at (http://127\.0\.0\.1:\d+/\S+)", line)
        assert match, line
        seen = _look(match.group(1), tmp_path, *_fixes(run_dir))
    finally:
        view.send_signal(signal.SIGTERM)
        view.wait(timeout=60)
    _check(seen, run_dir)


def test_the_view_listens_on_loopback_only(tmp_path: Path) -> None:
    from emulator.view.viewer import ViewServer

    with ViewServer.start(tmp_path / "view") as server:
        out = subprocess.run(["ss", "-ltnp"], capture_output=True, text=True, check=True).stdout
        pid = str(server.process.pid)
        mine = [ln for ln in out.splitlines() if f"pid={pid}," in ln]
        assert len(mine) == 2, out
        assert all(" 127.0.0.1:" in ln for ln in mine), mine
        page = urllib.parse.urlsplit(server.page)
        assert page.hostname == "127.0.0.1" and page.port == server.web_port
    assert server.process.poll() is not None
