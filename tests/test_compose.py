"""docker-compose.yml is valid, and its multi-host topology works in network namespaces."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from emulator.modes.simulate import simulate
from emulator.runtime.run.options import SimulateOptions
from emulator.runtime.shells.sync import release, reset
from protocol.signing import new_key_file

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_compose_file_is_valid() -> None:
    # `make test` installs Debian's docker-compose where it can (the `tools` target)
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.skip("docker-compose is not installed (make tools installs it as root)")
    out = subprocess.run(
        [exe, "config"], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
    )
    assert out.returncode == 0, out.stderr
    services = subprocess.run(
        [exe, "config", "--services"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    ).stdout.split()
    assert set(services) == {"uav1", "uav2", "uav3", "uav4", "uav5", "ground", "sync", "keygen"}
    flat = " ".join(out.stdout.split()).replace('"', "")
    for n in range(1, 6):
        assert f"uav --sysid {n} " in flat
    # peers are addressed by service name, on one network
    assert flat.count("--uav-host uav{sysid} --ground-host ground") == 6
    # every process signs with the key the keygen service writes before they start
    assert flat.count("--signing-key /sync/signing.key") == 6
    assert "keygen --replace /sync/signing.key" in flat
    assert flat.count("condition: service_completed_successfully") == 7
    assert flat.count("formation: null") == 7
    assert flat.count("--speedup 25 ") == 6
    # every process that sends to the GCS on the host can resolve it
    assert flat.count("--out host.docker.internal:14550") == 6
    assert flat.count("host.docker.internal:host-gateway") >= 6
    # the image's base is a build argument, python:3.11-slim unless TSITL_BASE names one
    assert flat.count("BASE: python:3.11-slim") == 8
    # TSITL_PACE=--lockstep: every process in lockstep, the clock's port exposed
    env = {**os.environ, "TSITL_PACE": "--lockstep"}
    locked = subprocess.run(
        [exe, "config"], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False, env=env
    )
    assert locked.returncode == 0, locked.stderr
    assert locked.stdout.count("--lockstep") == 6 and "--speedup" not in locked.stdout
    assert "14901/udp" in locked.stdout


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("lockstep", [False, True], ids=["paced", "lockstep"])
def test_six_processes_in_six_network_namespaces(tmp_path: Path, lockstep: bool) -> None:  # noqa: PLR0915 - one end-to-end run, step by step
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = f"{os.getpid() % 10000}"
    bridge = f"brts{tag}"
    names = [f"tsu{tag}-{n}" for n in range(1, 6)] + [f"tsg{tag}"]
    ips = [f"10.213.0.{n}" for n in range(1, 6)] + ["10.213.0.100"]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        _ip("link", "add", bridge, "type", "bridge")
        _ip("link", "set", bridge, "up")
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create a bridge here: {exc.stderr!r}")
    try:
        for i, (ns, ip) in enumerate(zip(names, ips, strict=True)):
            _ip("netns", "add", ns)
            host, peer = f"vh{tag}{i}", f"vp{tag}{i}"
            _ip("link", "add", host, "type", "veth", "peer", "name", peer)
            _ip("link", "set", peer, "netns", ns)
            _ip("link", "set", host, "master", bridge)
            _ip("link", "set", host, "up")
            _ip("-n", ns, "addr", "add", f"{ip}/24", "dev", peer)
            _ip("-n", ns, "link", "set", peer, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        sync = tmp_path / "sync"
        reset(sync)
        run_dir = tmp_path / "run"
        common = ["--duration", "10", "--speedup", "10", "--sync-dir", str(sync)]
        common += ["--uav-host", "10.213.0.{sysid}", "--ground-host", "10.213.0.100"]
        common += ["--gcs", "127.0.0.1:14550"]  # the ground namespace's own loopback
        key = new_key_file(tmp_path / "signing.key")  # signed, as compose runs it
        common += ["--signing-key", str(key)]
        if lockstep:  # the clock in the ground's namespace, its grants over the bridge
            common += ["--lockstep"]
        exe = [sys.executable, "-m", "emulator.cli"]
        for n in range(1, 6):
            cmd = ["ip", "netns", "exec", names[n - 1], *exe, "uav", "--sysid", str(n)]
            cmd += ["--bind", ips[n - 1], *common]
            procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        cmd = ["ip", "netns", "exec", names[5], *exe, "ground", "--run-dir", str(run_dir)]
        cmd += ["--no-progress", "--bind", ips[5], *common]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        release(
            sync,
            6,
            timeout_s=120.0,
            failed=lambda: next(
                (f"exit {p.returncode}" for p in procs if p.poll() is not None), None
            ),
        )
        deadline = time.time() + 120.0
        for p in procs:
            p.wait(timeout=max(1.0, deadline - time.time()))
        outputs = [p.stdout.read().decode() if p.stdout else "" for p in procs]
        assert all(p.returncode == 0 for p in procs), outputs
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["frames"] == 100
        # paced, a busy machine may fall behind: then the run says so, in words
        assert (summary["lost_slots"] > 0) == bool(summary["warnings"])
        if lockstep:  # nothing lost, and the same run as in memory, to the digest
            assert summary["lost_slots"] == 0
            assert summary["availability"] == 1.0
            assert summary["bias_error_rms_m"] <= 0.01
            mem = simulate(SimulateOptions(duration_s=10.0, run_dir=tmp_path / "mem"), plots=False)
            assert summary["digest"] == mem["digest"]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for ns in names:
            subprocess.run(
                ["ip", "netns", "delete", ns], capture_output=True, timeout=30, check=False
            )
        subprocess.run(
            ["ip", "link", "delete", bridge], capture_output=True, timeout=30, check=False
        )
