"""The fix against the formation's plan: a geometry that is singular as flown.

A formation flown as planned (members held at their offsets from the leader)
has the geometry of its plan, whatever the noise. A snapshot fix linearises
the measurements at its own position, a few metres off the truth; where the
planned geometry is singular (a symmetric vee, one-way ranging: every line of
sight makes the same angle with the track, so along-track and clock bias are
one unknown), the bound at the fix is finite and far too small, and the fix
looks good. :func:`check` evaluates the bound of the same measurements in the
planned geometry (the leader where the members' reported positions and planned
offsets put it, the members at their offsets from it);
where that bound is :data:`GROWTH` times the bound at the fix or more, the
fix is DEGENERATE and the planned bound is its honest covariance.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import FrameInput
from emulator.fix.snapshot.height import covariance_at
from emulator.fix.snapshot.solve import Fix
from emulator.truth.geodesy import enu_rotation_one
from emulator.truth.portable import dot, matvec
from protocol.status import FixStatus

__all__ = ["GROWTH", "check", "hold_to_plan", "planned_geometry"]

F64 = NDArray[np.float64]

#: The planned geometry's horizontal bound this many times the fix's: DEGENERATE.
GROWTH = 10.0


def planned_geometry(
    reported: F64, offsets: F64, velocity: F64, near: F64
) -> tuple[F64, F64] | None:
    """The formation as planned: the leader where the members' reported positions (n, 3)
    and their planned (along, right, up) offsets (n, 3) put it, and the members at their
    offsets from it (n, 3), the track from the leader's inertial ``velocity`` (3,) in the
    local frame at ``near`` (3,); None where the velocity has no horizontal part."""
    rot = enu_rotation_one(near)
    east, north, up = rot[0], rot[1], rot[2]
    ve, vn = float(dot(velocity, east)), float(dot(velocity, north))
    speed = math.sqrt(ve * ve + vn * vn)
    if not speed > 0.0:
        return None
    fwd = (ve * east + vn * north) / speed
    right = (vn * east - ve * north) / speed
    moved = offsets[:, 0:1] * fwd + offsets[:, 1:2] * right + offsets[:, 2:3] * up
    leader = np.asarray((reported - moved).mean(axis=0))
    return leader, leader + moved


def _sigma_h(cov: F64, near: F64) -> float:
    """The horizontal 1-sigma of ``cov`` (4, 4) in the local frame at ``near``."""
    c = cov[:3, :3]
    if not bool(np.all(np.isfinite(c))):
        return math.inf
    rot = enu_rotation_one(near)
    e, n = rot[0], rot[1]
    var = float(dot(e, matvec(c, e)) + dot(n, matvec(c, n)))
    return math.sqrt(var) if var >= 0.0 else math.inf


def check(
    anchors: F64,
    position: F64,
    planned: tuple[F64, F64],
    sigma_m: F64,
    baro_sigma_m: float,
    *,
    with_bias: bool,
) -> tuple[bool, F64]:
    """Whether the fix at ``position`` from ``anchors`` (n, 3) is DEGENERATE against the
    plan (leader, members: :func:`planned_geometry`), and the planned bound (4, 4) of
    the same measurements (sigmas (n,), the baro's sigma or inf)."""
    common = {"sigma_range_m": sigma_m, "sigma_height_m": baro_sigma_m, "with_bias": with_bias}
    at_fix = covariance_at(anchors, position, **common)  # type: ignore[arg-type]
    leader, members = planned
    at_plan = covariance_at(members, leader, **common)  # type: ignore[arg-type]
    s_fix, s_plan = _sigma_h(at_fix, position), _sigma_h(at_plan, position)
    return not s_plan < GROWTH * s_fix, at_plan


def hold_to_plan(
    fix: Fix,
    frame: FrameInput,
    plan: Mapping[int, tuple[float, float, float]],
    velocity: F64,
    baro_sigma_m: float,
    with_bias: bool,
) -> Fix:
    """``fix`` of ``frame``, or a DEGENERATE copy with the planned bound as its covariance
    where the planned geometry (members' offsets ``plan`` by sysid, the leader's inertial
    ``velocity``) is singular for it. A frame with a member the plan lacks is left alone."""
    if any(r.sysid not in plan for r in frame.ranges):
        return fix
    anchors = np.array([r.anchor_ecef_m for r in frame.ranges], dtype=float)
    offsets = np.array([plan[r.sysid] for r in frame.ranges], dtype=float)
    planned = planned_geometry(anchors, offsets, velocity, fix.position)
    if planned is None:
        return fix
    sigma = np.array([r.sigma_m for r in frame.ranges])
    bad, cov = check(anchors, fix.position, planned, sigma, baro_sigma_m, with_bias=with_bias)
    if not bad:
        return fix
    status = np.asarray(int(fix.status) | int(FixStatus.DEGENERATE))
    return dataclasses.replace(fix, status=status, given_covariance=cov)
