"""One RunLayout per run: what simulate, replay, the processes and the tests start from."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from emulator.fix.registry import MethodError
from emulator.node.config import schedule_of
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import SimulateOptions, UpOptions
from protocol.dialect import load_dialect
from protocol.ports import uav_port


def test_the_in_memory_plan() -> None:
    layout = RunLayout.of(SimulateOptions(duration_s=2.0, k=0.5))
    sc = load_scenario()
    assert tuple(layout.nodes) == sc.sysids and layout.leader.is_leader
    assert all(c.k == 0.5 and c.duration_s == 2.0 for c in layout.nodes.values())
    # the ground holds the run's TDMA schedule, not numbers of its own
    assert layout.ground.tdma == schedule_of(sc) and layout.ground.members == 4
    assert layout.ground.last_send_offset_s == pytest.approx(0.081)
    assert layout.ground.grace_s == 0.0 and layout.ground.expected_frames == 20
    assert layout.signing() is None
    net, uavs, ground = layout.in_memory(load_dialect())
    assert set(uavs) == set(sc.sysids) and ground.config is layout.ground
    assert net.run() > 1.9  # the layout flies to its last frame, and every frame has its row
    assert len(ground.take_rows()) == 20


def test_the_udp_plan_has_the_port_plan(tmp_path: Path) -> None:
    key = tmp_path / "k"
    key.write_text("a passphrase for the test\n")
    opts = UpOptions(duration_s=2.0, base_port=31000, signing_key_file=key)
    layout = RunLayout.of(opts)
    assert layout.peers.uav(3) == ("127.0.0.1", uav_port(31000, 3))
    assert layout.ground.grace_s > 0.0  # over UDP a fix may come late
    assert layout.signing() is not None


def test_a_plan_with_a_method_it_cannot_run_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "tw.toml"
    path.write_text('extends = "two-way-baro.toml"\n')
    with pytest.raises(MethodError, match="'closed_form' cannot run here"):
        RunLayout.of(SimulateOptions(scenario=path, method="closed_form"))
    RunLayout.of(SimulateOptions(scenario=path))  # its own wls_baro runs


def test_the_ground_loads_no_solver() -> None:
    """emulator/__init__.py is lazy: ground/ imports the geodesy, never scipy."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c",
         "import ground.core.monitor, ground.outputs.report"],
        capture_output=True, text=True, check=True, cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    modules = {line.split("|")[-1].strip() for line in out.stderr.splitlines() if "|" in line}
    assert "emulator.truth.geodesy" in modules
    assert not any(m.split(".")[0] == "scipy" for m in modules)
    assert "emulator.fix" not in modules


def test_the_default_scenario_is_shipped() -> None:
    assert DEFAULT_SCENARIO.name == "paper.toml" and DEFAULT_SCENARIO.is_file()
