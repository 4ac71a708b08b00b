"""The navigation configurations over UDP: real processes at the demo's speedup, the
same digest as in memory, no lost slots, the covariance in the summary and plots."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emulator.cli import main
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from tests.conftest import free_base_port, gcs_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

#: Each configuration, flown in lockstep: a paced run's lost slots depend on the
#: machine (two-way-ekf at 25x lost 701 slots on a fresh 2-core clone), and how fast
#: a machine keeps up is a benchmark's figure (bench/bench_flight.py), not a test's.
SCENARIOS = ("two-way-ekf", "two-way-baro", "leader-centred-baro")


def summary(run_dir: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((run_dir / "summary.json").read_text())  # type: ignore[no-any-return]


def memory_and_udp(tmp_path: Path, scenario: Path, duration_s: float) -> tuple[dict, dict]:  # type: ignore[type-arg]
    """The summaries of ``scenario`` flown in memory and over UDP in lockstep, from 300 s."""
    common = ["--scenario", str(scenario), "--start", "300", "--duration", str(duration_s)]
    assert main(["simulate", *common, "--run-dir", str(tmp_path / "memory")]) == 0
    port = free_base_port()
    argv = ["up", *common, "--run-dir", str(tmp_path / "udp"), "--base-port", str(port)]
    argv += ["--gcs", f"127.0.0.1:{gcs_port(port)}", "--no-progress", "--lockstep"]
    assert main(argv) == 0
    return summary(tmp_path / "memory"), summary(tmp_path / "udp")


@pytest.mark.parametrize("name", SCENARIOS)
def test_configuration_over_udp_is_the_in_memory_run(tmp_path: Path, name: str) -> None:
    scenario = DEFAULT_SCENARIO.parent / f"{name}.toml"
    sc = load_scenario(scenario)
    assert sc.name == name and sc.navigation.k == 0.5  # the file extends another
    memory, udp = memory_and_udp(tmp_path, scenario, 20)
    assert udp["lost_slots"] == 0
    assert udp["digest"] == memory["digest"]
    assert udp["fixes"] >= 199  # two-way: the run's last frame has no next frame
    assert udp["within_3sigma_h"] > 0.95  # errors inside their own stated covariance
    assert (tmp_path / "udp" / "consistency.png").stat().st_size > 0


def test_both_mode_over_udp_holds_the_slots_and_is_the_in_memory_run(tmp_path: Path) -> None:
    """Mode both: each member holds its slot for the leader's beacon, as in two_way (it
    did only for exactly "two_way"), so over UDP in lockstep nothing is lost and the
    digest is the in-memory run's."""
    scenario = tmp_path / "both.toml"
    scenario.write_text('extends = "two-way-baro.toml"\nname = "both"\n[ranging]\nmode = "both"\n')
    memory, udp = memory_and_udp(tmp_path, scenario, 10)
    assert udp["lost_slots"] == 0 and udp["fixes"] >= 99
    assert udp["digest"] == memory["digest"]
    assert udp["bias_error_rms_m"] < 0.1  # both measures the clock: centimetres
