"""emulator/fix/snapshot/bounds.py: the Cramer-Rao bound of each measurement set on Table 1."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import Scenario
from emulator.fix.snapshot.bounds import Configuration, enu_sigma


def table1(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Table 1: the leader's and the members' start points, ECEF m."""
    return scenario.leader.start_ecef_m, np.array([m.start_ecef_m for m in scenario.members])


@pytest.mark.parametrize(
    ("config", "expected"),
    [
        (Configuration("one_way"), (45.3, 1.01, 1408.0)),
        (Configuration("one_way", 1.0), (34.6, 0.97, 1.0)),
        (Configuration("two_way"), (0.544, 0.876, 1067.0)),
        (Configuration("two_way", 1.0), (0.353, 0.354, 1.0)),
    ],
)
def test_table_1_bounds_at_k_half(
    paper: Scenario, config: Configuration, expected: tuple[float, float, float]
) -> None:
    leader, members = table1(paper)
    assert enu_sigma(members, leader, config, 0.5) == pytest.approx(expected, rel=0.01)


def test_dops_are_the_bound_at_unit_sigma(paper: Scenario) -> None:
    from emulator import dop

    leader, members = table1(paper)
    d = dop(members, leader)
    e, n, u = enu_sigma(members, leader, Configuration("one_way"))
    assert (e, n, u) == pytest.approx((float(d.edop), float(d.ndop), float(d.vdop)), rel=1e-6)
    assert (e, u) == pytest.approx((90.7, 2816.0), rel=0.01)  # DESIGN.md's figures
