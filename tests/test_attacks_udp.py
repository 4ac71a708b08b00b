"""Issue 19 over loopback: an attacker process on the host against real runs of `tsitl up`.

Forged lockstep traffic (the old 17-byte grants, grants and reports under a
guessed key, "done" reports and finishes, a seq of 0xFFFFFFFF, bit flips) never
ends, stalls or advances a run; every refusal reaches summary.json; a full disk
stops the ground with one error naming the file.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from emulator.modes.simulate import simulate
from emulator.runtime.run.options import SimulateOptions
from protocol import lockstep
from protocol.lockstep import Auth, Finish, Grant, Report
from protocol.ports import clock_port, ground_port, uav_port
from tests.conftest import free_base_port, gcs_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

ARGS = ["--start", "100", "--duration", "30", "--k", "0.5", "--model", "white"]


def _up(run_dir: Path, base: int, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "emulator.cli", "up", "--run-dir", str(run_dir)]
    argv += ["--base-port", str(base), "--gcs", f"127.0.0.1:{gcs_port(base)}", "--no-progress"]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=240, check=False)


def _attack_lockstep(run_dir: Path, base: int, stop: threading.Event, sent: list[int]) -> None:
    """Every kind of forged lockstep message at the clock and every UAV, for the run."""
    targets = [("127.0.0.1", uav_port(base, s)) for s in range(1, 6)]
    clock = ("127.0.0.1", clock_port(base))
    guessed = Auth(b"\x07" * 32, bytes(16))
    n = 6
    done = Report(1, 2**31, 0, True, math.inf, (0,) * n, (0,) * n)
    greedy = Report(2, 2**32 - 1, 0, False, 0.0, (0,) * n, (0,) * n)
    while not (run_dir / "sync" / "epoch").exists() and not stop.is_set():
        time.sleep(0.02)
    old_grant = lockstep.MAGIC + b"\x01" + struct.pack("<Id", 0, 1e9)  # the old 17 bytes
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(4000):
            if stop.is_set():
                break
            c = 2**40 + i
            burst = [
                (old_grant, targets[i % 5]),
                (lockstep.encode(Grant(i % 50, 1e9), guessed, c), targets[i % 5]),
                (lockstep.encode(Finish(0), guessed, c), targets[i % 5]),
                (lockstep.encode(done, guessed, c), clock),
                (lockstep.encode(greedy, guessed, c), clock),
                (lockstep.MAGIC + os.urandom(40), clock),
                (lockstep.MAGIC + os.urandom(60), targets[(i + 2) % 5]),
            ]
            for data, addr in burst:
                s.sendto(data, addr)
                sent[0] += 1
            time.sleep(0.002)


def test_forged_lockstep_traffic_changes_nothing_and_is_counted(tmp_path: Path) -> None:
    expected = simulate(
        SimulateOptions(
            start_s=100.0, duration_s=30.0, k=0.5, model="white", run_dir=tmp_path / "mem"
        ),
        plots=False,
    )
    base = free_base_port()
    run_dir = tmp_path / "attacked"
    stop, sent = threading.Event(), [0]
    attacker = threading.Thread(target=_attack_lockstep, args=(run_dir, base, stop, sent))
    attacker.start()
    try:
        out = _up(run_dir, base, *ARGS, "--lockstep")
    finally:
        stop.set()
        attacker.join(timeout=10.0)
    assert out.returncode == 0, out.stderr[-3000:]
    s: dict[str, Any] = json.loads((run_dir / "summary.json").read_text())
    assert sent[0] > 1000
    assert s["digest"] == expected["digest"] and s["complete"] is True
    assert s["frames"] == 300 and s["lost_slots"] == 0 and s["lockstep"]["finished"]
    refused = s["rejected_total"]  # without the run's nonce its tags are "of another run"
    for reason in ("other run", "malformed", "out of layout"):
        assert refused.get(f"lockstep {reason}", 0) > 0, reason
    # the UAVs' own refusals are in the summary too, by process
    uavs = s["processes"]
    assert set(uavs) == {f"uav{n}" for n in range(1, 6)}
    assert all(p["lockstep_rejected"].get("out of layout", 0) > 0 for p in uavs.values())
    assert "refused:" in out.stdout


def test_a_signed_run_is_the_default_and_counts_what_each_process_refused(
    tmp_path: Path,
) -> None:
    """`tsitl up` signs by default with a key of its own (mode 0600); an unsigned
    beacon at the leader is refused, and its count is in summary.json's processes."""
    base = free_base_port()
    run_dir = tmp_path / "signed"
    stop = threading.Event()

    def unsigned_beacons() -> None:
        from protocol.codec import Encoder
        from protocol.dialect import load_dialect
        from protocol.events import Beacon

        data = Encoder(load_dialect(), 3).encode(
            [Beacon(3, 1005, 2, 10**14, (3.98e6, 1.42e6, 4.76e6), 0.0)]
        )
        while not (run_dir / "sync" / "epoch").exists() and not stop.is_set():
            time.sleep(0.02)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(200):
                if stop.is_set():
                    break
                s.sendto(data, ("127.0.0.1", uav_port(base, 1)))
                s.sendto(data, ("127.0.0.1", ground_port(base)))
                time.sleep(0.01)

    t = threading.Thread(target=unsigned_beacons)
    t.start()
    try:
        out = _up(run_dir, base, "--start", "100", "--duration", "10", "--lockstep")
    finally:
        stop.set()
        t.join(timeout=10.0)
    assert out.returncode == 0, out.stderr[-3000:]
    key = run_dir / "signing.key"
    assert key.stat().st_mode & 0o777 == 0o600 and len(key.read_text().strip()) == 32
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["processes"]["uav1"]["rejected"]["unsigned"] > 0
    assert s["rejected"]["unsigned"] > 0 and s["rejected_total"]["unsigned"] > 0
    assert s["lost_slots"] == 0 and s["availability"] == 1.0
    both = _up(tmp_path / "x", base, "--no-signing", "--signing-key", str(key))
    assert both.returncode == 2 and "--no-signing, but the run has a signing key" in both.stderr


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("mount") is None, reason="needs root to mount a tmpfs"
)
def test_a_full_disk_stops_the_ground_with_one_error_naming_the_file(tmp_path: Path) -> None:
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(tiny)],
        capture_output=True,
        check=False,
        timeout=30,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr!r}")
    try:
        out = _up(tiny / "run", free_base_port(), "--duration", "120", "--lockstep")
    finally:
        subprocess.run(["umount", "-l", str(tiny)], check=False, timeout=30)
    assert out.returncode == 1
    err = out.stderr
    assert "the ground cannot write" in err and str(tiny / "run") in err
    assert "Traceback" not in err and "Exception in callback" not in err
    assert "ground exited with code 1" in err
