"""The shipped docker-compose.yml on a real Docker engine: the five UAVs and the ground
as containers fly 60 s of the paper's flight, signed, in lockstep (the in-memory
digest) and paced, a GCS on the host sees the five vehicles, and `down` leaves nothing.

`make test-compose` sets it up: Debian's dockerd (started if none runs, stopped after),
the base image by debootstrap (kept in the engine), the wheelhouse and the image. On
this machine the containers share the host's network namespace and talk over loopback:
the test writes a compose file from the shipped one with every service on the host's
network and its peers and GCS at 127.0.0.1, its commands otherwise as shipped. No
traffic leaves loopback. The bridge topology is tests/test_compose.py's (network
namespaces).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
import tomllib
import uuid
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.conftest import free_base_port, gcs_port

pytestmark = [pytest.mark.slow, pytest.mark.compose, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parent.parent
IMAGE = "telemetric-sitl"
LOOPBACK = "127.0.0.1"
UAVS = (1, 2, 3, 4, 5)


def _compose() -> list[str]:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return ["docker", "compose"]


@pytest.fixture(scope="module")
def engine() -> None:
    """A Docker engine that answers, with the image built; else skip (CI: fail)."""
    if (
        shutil.which("docker") is None
        or subprocess.run(
            ["docker", "info"], capture_output=True, check=False, timeout=60
        ).returncode
    ):
        why = "no Docker engine answers (make test-compose starts Debian's dockerd)"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    built = subprocess.run(
        ["docker", "image", "inspect", IMAGE], capture_output=True, check=False, timeout=60
    )
    assert built.returncode == 0, f"no {IMAGE} image: make test-compose builds it"


def host_compose(out: Path, base: int, gcs: int, runs: Path) -> Path:
    """The shipped file with every service on the host's network and its peers, its
    GCS and its run directory here; commands otherwise unchanged."""
    doc: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    doc.pop("networks", None)
    for service in doc["services"].values():
        service.pop("networks", None)
        service.pop("extra_hosts", None)
        service["network_mode"] = "host"
        service["build"]["context"] = str(ROOT)
        service["volumes"] = [
            f"{runs}:/app/runs" if v == "./runs:/app/runs" else v for v in service["volumes"]
        ]
        command = service.get("command", "")
        if "--sync-dir" in command:
            for shipped, here in (
                ("--bind 0.0.0.0", f"--bind {LOOPBACK}"),
                ('--uav-host "uav{sysid}"', f"--uav-host {LOOPBACK}"),
                ("--ground-host ground", f"--ground-host {LOOPBACK}"),
                ("--out host.docker.internal:14550", f"--out {LOOPBACK}:{gcs}"),
            ):
                assert shipped in command, (shipped, command)
                command = command.replace(shipped, here)
            service["command"] = f"{command} --base-port {base}"
    path = out / "docker-compose.host.yml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Gcs:
    """pymavlink's mavutil on the host, listening where the ground forwards."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.link = mavutil.mavlink_connection(f"udpin:{LOOPBACK}:{port}", dialect="common")
        self.seen: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        deadline = time.monotonic() + 600.0  # bounded: the test's own timeout is longer
        while not self._stop.is_set() and time.monotonic() < deadline:
            msg = self.link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None:
                self.seen.add(msg.get_srcSystem())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.link.close()


def _run(argv: list[str], env: dict[str, str], timeout: float = 300) -> str:
    done = subprocess.run(
        argv, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert done.returncode == 0, f"{' '.join(argv)}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def _left(project: str) -> dict[str, list[str]]:
    """The project's containers, networks and volumes still in the engine."""
    label = f"label=com.docker.compose.project={project}"
    out = {}
    for kind, cmd in (
        ("containers", ["docker", "ps", "-aq", "--filter", label]),
        ("networks", ["docker", "network", "ls", "-q", "--filter", label]),
        ("volumes", ["docker", "volume", "ls", "-q", "--filter", label]),
    ):
        out[kind] = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.split()
    return out


def fly(tmp: Path, pace: str) -> tuple[dict[str, Any], set[int], dict[str, list[str]]]:
    """`up` of the shipped file for 60 s at ``pace``; the ground's summary, the sysids a
    GCS on the host heard, what `down` left behind."""
    base = free_base_port()
    runs = tmp / "runs"
    runs.mkdir(parents=True)
    path = host_compose(tmp, base, gcs_port(base), runs)
    project = f"tsitl-test-{uuid.uuid4().hex[:8]}"
    env = {**os.environ, "TSITL_PACE": pace, "TSITL_FLAGS": "--duration 60"}
    compose = [*_compose(), "-p", project, "-f", str(path)]
    gcs = Gcs(gcs_port(base))
    try:
        _run([*compose, "up", "-d", "--no-build"], env)
        (ground,) = _run([*compose, "ps", "-q", "ground"], env).split()
        code = _run(["docker", "wait", ground], env, timeout=600).strip()
        logs = subprocess.run([*compose, "logs", "--no-color"], env=env, capture_output=True,
                              text=True, check=False).stdout  # fmt: skip
        assert code == "0", logs[-4000:]
        summary = json.loads((runs / "compose" / "summary.json").read_text())
    finally:
        gcs.close()
        subprocess.run([*compose, "down", "-v", "--remove-orphans"], env=env,
                       capture_output=True, check=False, timeout=300)  # fmt: skip
    return summary, gcs.seen, _left(project)


def _reference_60s() -> str:
    refs = tomllib.loads((ROOT / "emulator" / "scenarios" / "digests.toml").read_text())
    (ref,) = [r for r in refs["run"] if r["scenario"] == "paper.toml" and r.get("duration_s") == 60]
    return str(ref["digest"])


def test_compose_in_lockstep_gives_the_in_memory_digest(engine: None, tmp_path: Path) -> None:
    summary, seen, left = fly(tmp_path, "--lockstep")
    assert summary["complete"] and summary["frames"] == 600
    assert summary["lost_slots"] == 0 and summary["warnings"] == []
    assert summary["digest"] == _reference_60s()
    assert seen >= set(UAVS), seen  # a GCS on the host sees the five vehicles
    assert left == {"containers": [], "networks": [], "volumes": []}


def test_compose_paced_flies_the_minute(engine: None, tmp_path: Path) -> None:
    summary, seen, left = fly(tmp_path, "--speedup 25")
    assert summary["frames"] == 600 and summary["availability"] > 0.9
    # a slot lost by a busy host is said, never hidden
    assert (summary["lost_slots_unexplained"] == 0) == (summary["warnings"] == [])
    assert seen >= set(UAVS), seen
    assert left == {"containers": [], "networks": [], "volumes": []}
