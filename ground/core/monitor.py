"""The ground monitor, sans-I/O: joins the leader's fixes with truth by frame.

Fed with TELEMETRIC_FIX reports and the leader's SIM_TRUTH, it makes one
:class:`FixRow` per frame (the fix against truth, the error in ECEF and in
local east/north/up) and keeps running aggregates for the live table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emulator.truth.geodesy import ecef2enu_error, enu_rotation
from protocol.events import Beacon, FixReport, Truth
from protocol.status import usable
from protocol.units import PS_PER_S

__all__ = [
    "Aggregates",
    "FixRow",
    "GroundMonitor",
    "MemberRow",
    "lost_slots",
    "member_row",
    "member_rows",
]


def lost_slots(members: int, members_heard: int) -> int:
    """The member slots of one frame whose beacon the leader did not get."""
    return members - min(members_heard, members)


@dataclass(frozen=True)
class MemberRow:
    """One member's reported position of one frame against its truth: its GNSS fix or,
    GNSS denied, its own navigation solution, with the 1-sigma per axis it stated."""

    frame: int
    sysid: int
    t_s: float
    gnss_denied: bool
    err_e_m: float
    err_n_m: float
    err_u_m: float
    sigma_m: float
    #: its own cooperative fix (TELEMETRIC_FIX from its sysid) against truth, and its
    #: horizontal 1-sigma sqrt(east^2 + north^2), as the leader's; NaN when it sends none
    fix_err_e_m: float = float("nan")
    fix_err_n_m: float = float("nan")
    fix_err_u_m: float = float("nan")
    fix_sigma_h_m: float = float("nan")


def member_rows(joined: list[tuple[Beacon, Truth, FixReport | None]]) -> list[MemberRow]:
    """Members' beacons joined with their truth sidecars of the same frame (and their own
    fixes), in one vectorised pass: the errors in east/north/up at the truth."""
    if not joined:
        return []
    true = np.array([t.position for _, t, _ in joined], dtype=float)
    rot = enu_rotation(true)  # (n, 3, 3) rows east, north, up
    reported = np.array([b.position for b, _, _ in joined], dtype=float)
    nan3 = (float("nan"),) * 3
    fixes = np.array([f.position if f is not None else nan3 for _, _, f in joined], dtype=float)
    d = np.stack([reported, fixes]) - true  # (2, n, 3): the report's error, the fix's
    # rot @ d, one product and sum at a time (no BLAS: the same bits everywhere)
    err, fix_err = (
        rot[..., 0] * d[..., None, 0]
        + rot[..., 1] * d[..., None, 1]
        + rot[..., 2] * d[..., None, 2]
    )
    out = []
    for k, (b, t, f) in enumerate(joined):
        e, n, u = (float(v) for v in err[k])
        fe, fn, fu = (float(v) for v in fix_err[k])
        sig = float(f.sigma_h_m) if f is not None else float("nan")
        t_s = (t.t_ps + t.t_frac_ps) / PS_PER_S
        out.append(MemberRow(b.frame, b.sysid, t_s, b.gnss_denied, e, n, u,
                             float(b.accuracy_m), fe, fn, fu, sig))  # fmt: skip
    return out


def member_row(beacon: Beacon, truth: Truth, fix: FixReport | None = None) -> MemberRow:
    """One member's beacon joined with its truth sidecar (and its fix): :func:`member_rows`."""
    return member_rows([(beacon, truth, fix)])[0]


@dataclass(frozen=True)
class FixRow:
    """One frame's fix against truth; NaN errors where no fix was available."""

    frame: int
    t_s: float
    available: bool
    status: int
    members_used: int
    members_heard: int
    x_m: float
    y_m: float
    z_m: float
    bias_m: float
    true_x_m: float
    true_y_m: float
    true_z_m: float
    true_bias_m: float
    err_e_m: float
    err_n_m: float
    err_u_m: float
    err_m: float
    bias_err_m: float
    gdop: float
    hdop: float
    vdop: float
    residual_m: float
    #: sim seconds from the frame's last synthetic send time to its row at the ground
    latency_s: float = float("nan")
    #: the leader's horizontal and vertical 1-sigma of the fix (its covariance), m
    sigma_h_m: float = float("nan")
    sigma_v_m: float = float("nan")


@dataclass
class Aggregates:
    """Running aggregates over the fixes seen so far."""

    frames: int = 0
    fixes: int = 0
    lost_slots: int = 0
    sum_err: float = 0.0
    sum_err2: float = 0.0
    last_err: float = float("nan")

    @property
    def availability(self) -> float:
        return self.fixes / self.frames if self.frames else 0.0

    @property
    def mean(self) -> float:
        return self.sum_err / self.fixes if self.fixes else float("nan")

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_err2 / self.fixes) if self.fixes else float("nan")


def _row(fix: FixReport, truth: Truth) -> FixRow:
    available = bool(usable(fix.status, fix.members_used))
    t_s = (truth.t_ps + truth.t_frac_ps) / PS_PER_S
    tp = np.array(truth.position)
    nan = float("nan")
    if available:
        err = np.array(fix.position) - tp
        e, n, u = ecef2enu_error(err, tp)
        err_m = math.sqrt(float(err[0] * err[0] + err[1] * err[1] + err[2] * err[2]))
        bias_err = fix.bias_m - truth.bias_m
    else:
        e = n = u = err_m = bias_err = nan
    return FixRow(
        frame=fix.frame,
        t_s=t_s,
        available=available,
        status=int(fix.status),
        members_used=fix.members_used,
        members_heard=fix.members_heard,
        x_m=fix.position[0],
        y_m=fix.position[1],
        z_m=fix.position[2],
        bias_m=fix.bias_m,
        true_x_m=float(tp[0]),
        true_y_m=float(tp[1]),
        true_z_m=float(tp[2]),
        true_bias_m=truth.bias_m,
        err_e_m=e,
        err_n_m=n,
        err_u_m=u,
        err_m=err_m,
        bias_err_m=float(bias_err),
        gdop=fix.gdop,
        hdop=fix.hdop,
        vdop=fix.vdop,
        residual_m=fix.residual_m,
        sigma_h_m=fix.sigma_h_m,
        sigma_v_m=fix.sigma_v_m,
    )


class GroundMonitor:
    """Joins fix reports and the leader's truth by frame; keeps aggregates."""

    def __init__(self, members: int) -> None:
        self.members = members
        self.agg = Aggregates()
        self._fixes: dict[int, FixReport] = {}
        self._truth: dict[int, Truth] = {}

    def add_fix(self, fix: FixReport) -> FixRow | None:
        """Take a fix report; the frame's row once its truth is in too."""
        self._fixes[fix.frame] = fix
        return self._join(fix.frame)

    def add_truth(self, truth: Truth) -> FixRow | None:
        """Take the leader's truth of a frame; the frame's row once its fix is in too."""
        self._truth[truth.frame] = truth
        return self._join(truth.frame)

    def _join(self, frame: int) -> FixRow | None:
        fix, truth = self._fixes.get(frame), self._truth.get(frame)
        if fix is None or truth is None:
            return None
        del self._fixes[frame], self._truth[frame]
        row = _row(fix, truth)
        a = self.agg
        a.frames += 1
        a.lost_slots += lost_slots(self.members, fix.members_heard)
        if row.available:
            a.fixes += 1
            a.sum_err += row.err_m
            a.sum_err2 += row.err_m * row.err_m
            a.last_err = row.err_m
        return row
