"""A member's flight software: its own estimator, fed by its sensors and its radio.

It never sees truth: it gets the beacons its radio heard (emulator.node.member_radio),
its inertial displacement since its last step, its GNSS fix (None while a
``gnss_jammer`` denies it) and its baro height, and steps its estimator once a
frame in its slot (emulator.coop.network.MemberEstimator: covariance
intersection with ``[navigation] cooperative = "coop_ci"``, else dead
reckoning). What its beacon then reports: its GNSS fix while it has one,
else its own solution with the covariance it states.

Which beacons a step uses: those of two frames before (frame f - 2 at the
slot of frame f). A lockstep grant spans one frame, so a beacon of the
frame before may or may not be in when the slot fires over UDP; two frames
back it always is, in memory and over UDP alike, and the run's digest is
the same. The range was measured when the neighbour sent; the estimator
stands at this member's slot, so the neighbour's position is carried
forward by this member's own inertial displacement since then (exact to the
sensor's bias times 0.2 s, millimetres), which leaves the range a range
between the two at the neighbour's send time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.coop.network import HeardRange, MemberEstimator, MemberStep
from emulator.devices.inertial import InertialSensor
from emulator.node.member_radio import Heard
from protocol.covariance import Cov6, pack_covariance

__all__ = ["BEACON_AGE_FRAMES", "MemberFlightSoftware", "Reported"]

F64 = NDArray[np.float64]

#: a step in frame f uses the beacons of frame f - BEACON_AGE_FRAMES (module text)
BEACON_AGE_FRAMES = 2


@dataclass(frozen=True)
class Reported:
    """What a member's beacon reports of its position in one frame."""

    position: F64  # (3,) ECEF m
    accuracy_m: float  # 1-sigma per axis (the largest), m
    covariance_m2: Cov6 | None  # None: accuracy_m^2 I (its GNSS receiver's)
    #: its own cooperative fix and covariance, for TELEMETRIC_FIX (None: not cooperative)
    fix: tuple[F64, F64] | None


class MemberFlightSoftware:
    """One member's flight software (the module's text).

    ``ins`` is its inertial sensor (the neighbours' positions are carried to
    the slot by what it measures), ``frames`` the frames of its run.
    """

    def __init__(
        self,
        estimator: MemberEstimator,
        ins: InertialSensor,
        *,
        frames: range,
        frame_s: float,
        gnss_sigma_m: float,
        baro_sigma_m: float,
    ) -> None:
        self.estimator = estimator
        self.ins = ins
        self.frames = frames
        self.frame_s = frame_s
        self.gnss_sigma_m = gnss_sigma_m
        self.baro_sigma_m = baro_sigma_m
        #: heard beacons by frame, then sender
        self._heard: dict[int, dict[int, Heard]] = {}
        self._last_frame: int | None = None
        #: ranges used by the last step
        self.used = 0

    @property
    def cooperative(self) -> bool:
        return self.estimator.cooperative

    def needs_motion(self, denied: bool) -> bool:
        """Whether this frame's step needs the inertial displacement since the last one."""
        return self._last_frame is not None and self.estimator.needs_motion(denied)

    def hear(self, heard: Heard) -> None:
        """A neighbour's beacon, as the radio measured it."""
        self._heard.setdefault(heard.frame, {})[heard.sysid] = heard

    def step(
        self, frame: int, t_s: float, displacement: F64 | None, gnss: F64 | None, baro_m: float
    ) -> Reported:
        """The estimator at this member's slot of ``frame`` (sim time ``t_s``), with the
        inertial displacement since its last step (None: not needed), its GNSS fix (None:
        denied) and its baro; what its beacon reports."""
        last = self._last_frame
        dt = 0.0 if last is None else (frame - last) * self.frame_s
        disp = np.zeros(3) if displacement is None else displacement
        ranges: list[HeardRange] = []
        if self.cooperative:
            for h in self._heard.pop(frame - BEACON_AGE_FRAMES, {}).values():
                # the neighbour's position carried to now by this member's own displacement
                moved = self.ins.moved(h.t_tx_s, t_s, frame - self.frames.start)
                ranges.append((h.range_m, h.range_var_m2, h.position + moved, h.covariance))
            for old in [f for f in self._heard if f < frame - BEACON_AGE_FRAMES]:
                del self._heard[old]
        measured = MemberStep(dt, disp, gnss, self.gnss_sigma_m, baro_m, self.baro_sigma_m,
                              tuple(ranges))  # fmt: skip
        pos, cov = self.estimator.step(measured)
        self._last_frame = frame
        self.used = len(ranges)
        fix = (pos, cov) if self.cooperative else None
        if gnss is not None:
            return Reported(gnss, self.gnss_sigma_m, None, fix)
        sigma = float(np.sqrt(max(cov[0, 0], cov[1, 1], cov[2, 2])))
        return Reported(pos, sigma, pack_covariance(cov), fix)
