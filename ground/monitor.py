"""The ground monitor, sans-I/O: joins the leader's fixes with truth by frame.

Fed with ``receive_datagram(data, now_s)``; it returns rows for the store,
keeps running aggregates, and forwards every UAV's MAVLink frames (less the
simulation-only SIM_TRUTH) to the GCS, routing what the GCS sends back to the
target sysid. Destinations are names, as for the UAV node: "gcs", "uavN".
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from emulator.fix import FixStatus
from protocol.codec import Decoder, FixReport, Other, Truth

__all__ = ["Aggregates", "FixRow", "GroundMonitor"]

log = logging.getLogger(__name__)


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


@dataclass
class Aggregates:
    """Running aggregates over the fixes seen so far."""

    frames: int = 0
    fixes: int = 0
    lost_slots: int = 0
    sum_err: float = 0.0
    sum_err2: float = 0.0
    sum_bias2: float = 0.0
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


class GroundMonitor:
    """Collects fixes and truth; forwards MAVLink between the UAVs and a GCS."""

    def __init__(self, leader_sysid: int, sysids: tuple[int, ...], members: int) -> None:
        self.leader = leader_sysid
        self.sysids = sysids
        self.members = members
        self.decoder = Decoder()
        self.agg = Aggregates()
        self._fixes: dict[int, FixReport] = {}
        self._truth: dict[int, Truth] = {}
        self._rows: list[FixRow] = []
        self._out: list[tuple[str, bytes]] = []
        self.gcs_routed = 0

    def datagrams_to_send(self) -> list[tuple[str, bytes]]:
        out, self._out = self._out, []
        return out

    def rows(self) -> list[FixRow]:
        """New rows since the last call."""
        out, self._rows = self._rows, []
        return out

    def receive_datagram(self, data: bytes, now_s: float) -> None:
        pairs = self.decoder.decode_raw(data)
        forward = []
        for ev, raw in pairs:
            if ev.sysid not in self.sysids:
                self._route_from_gcs(ev, raw)
                continue
            if isinstance(ev, Truth):
                if ev.sysid == self.leader:
                    self._truth[ev.frame] = ev
                    self._join(ev.frame)
                continue  # simulation only: never forwarded
            if isinstance(ev, FixReport):
                self._fixes[ev.frame] = ev
                self._join(ev.frame)
            forward.append(raw)
        if forward:
            data = b"".join(forward)
            self._out.append(("gcs", data))
            self._out.append(("clients", data))  # GCS clients that spoke to us

    def _route_from_gcs(self, ev: object, raw: bytes) -> None:
        target = (
            getattr(getattr(ev, "msg", None), "target_system", None)
            if isinstance(ev, Other)
            else None
        )
        if target is None:
            return
        targets = self.sysids if target == 0 else ((target,) if target in self.sysids else ())
        self._out.append(("register-sender", b""))
        for sysid in targets:
            self._out.append((f"uav{sysid}", raw))
            self.gcs_routed += 1

    def _join(self, frame: int) -> None:
        fix, truth = self._fixes.get(frame), self._truth.get(frame)
        if fix is None or truth is None:
            return
        del self._fixes[frame], self._truth[frame]
        available = fix.members_used >= 4 and not (
            fix.status & (FixStatus.UNAVAILABLE | FixStatus.DEGENERATE | FixStatus.NOT_CONVERGED)
        )
        t_s = (truth.t_ps + truth.t_frac_ps) / 1e12
        tp = np.array(truth.position)
        nan = float("nan")
        if available:
            err = np.array(fix.position) - tp
            lat, lon, _ = pymap3d.ecef2geodetic(*tp)
            e, n, u = pymap3d.ecef2enuv(err[0], err[1], err[2], lat, lon)
            err_m = float(np.linalg.norm(err))
            bias_err = fix.bias_m - truth.bias_m
        else:
            e = n = u = err_m = bias_err = nan
        row = FixRow(
            frame=frame,
            t_s=t_s,
            available=bool(available),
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
            err_e_m=float(e),
            err_n_m=float(n),
            err_u_m=float(u),
            err_m=err_m,
            bias_err_m=float(bias_err),
            gdop=fix.gdop,
            hdop=fix.hdop,
            vdop=fix.vdop,
            residual_m=fix.residual_m,
        )
        self._rows.append(row)
        a = self.agg
        a.frames += 1
        a.lost_slots += self.members - min(fix.members_heard, self.members)
        if available:
            a.fixes += 1
            a.sum_err += err_m
            a.sum_err2 += err_m * err_m
            a.sum_bias2 += float(bias_err) ** 2
            a.last_err = err_m
