"""emulator/node/config.py: what one UAV process flies, and its errors."""

from __future__ import annotations

import pytest

from emulator import FormationFlight, Scenario
from emulator.node import NodeConfig


def test_node_rejects_unknown_sysid_and_empty_runs(
    paper: Scenario, flight: FormationFlight
) -> None:
    with pytest.raises(ValueError, match="sysid 9 is not in the scenario"):
        NodeConfig(paper, 9)
    with pytest.raises(ValueError, match="no whole TDMA frame"):
        NodeConfig(paper, 1, start_s=2000.0, duration_s=1.0).frames(flight)
    with pytest.raises(ValueError, match="method: expected one of paper, closed_form, wls"):
        NodeConfig(paper, 1, method="lsq")  # type: ignore[arg-type]
