"""emulator/fix/snapshot/plan_check.py: a fix held to the bound of the planned geometry."""

from __future__ import annotations

import numpy as np

from emulator.fix.snapshot.plan_check import check, planned_geometry
from emulator.truth.geodesy import enu_rotation_one

LEADER = np.array([4_000_000.0, 1_400_000.0, 4_800_000.0])


def _members(offsets: np.ndarray) -> np.ndarray:
    rot = enu_rotation_one(LEADER)
    east, north, up = rot
    fwd, right = north, east  # flying north
    return LEADER + offsets[:, :1] * fwd + offsets[:, 1:2] * right + offsets[:, 2:3] * up


def test_the_plan_puts_the_leader_where_the_offsets_say() -> None:
    offsets = np.array([[-300.0, 100.0, 0.0], [-500.0, -200.0, 5.0], [-800.0, 50.0, -3.0],
                        [-600.0, 300.0, 0.0]])  # fmt: skip
    north = enu_rotation_one(LEADER)[1]
    planned = planned_geometry(_members(offsets), offsets, 86.1 * north, LEADER + 5.0)
    assert planned is not None
    leader, members = planned
    # (the local frame taken 5 m off: a rotation of 1e-6 rad moves 800 m by 0.6 mm)
    assert np.linalg.norm(leader - LEADER) < 1e-3
    assert np.allclose(members, _members(offsets), atol=1e-3)
    assert planned_geometry(_members(offsets), offsets, np.zeros(3), LEADER) is None


def test_a_symmetric_vee_is_singular_and_the_paper_like_one_is_not() -> None:
    """A vee: along-track and the clock bias are one unknown where the leader is on its
    axis; a fix a few metres off the axis thinks itself well placed."""
    vee = np.array([[-300.0, -300.0, 0.0], [-300.0, 300.0, 0.0], [-600.0, -600.0, 0.0],
                    [-600.0, 600.0, 0.0], [-900.0, -900.0, 0.0], [-900.0, 900.0, 0.0]])  # fmt: skip
    north = enu_rotation_one(LEADER)[1]
    east = enu_rotation_one(LEADER)[0]
    anchors = _members(vee)
    planned = planned_geometry(anchors, vee, 86.1 * north, LEADER)
    assert planned is not None
    sigma = np.full(6, 0.5)
    bad, cov = check(anchors, LEADER + 20.0 * east, planned, sigma, 1.0, with_bias=True)
    assert bad
    assert not float(cov[0, 0]) < 1e6  # km-scale at least, or infinite: the honest bound
    skew = np.array([[-300.0, 80.0, 0.0], [-520.0, -140.0, 0.0], [-700.0, 260.0, 0.0],
                     [-860.0, -20.0, 0.0]])  # fmt: skip
    anchors = _members(skew)
    planned = planned_geometry(anchors, skew, 86.1 * north, LEADER)
    assert planned is not None
    bad, _ = check(anchors, LEADER + 20.0 * east, planned, np.full(4, 0.5), 1.0, with_bias=True)
    assert not bad
