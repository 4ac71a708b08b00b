"""``ekf`` as an estimator: the leader's tracking filter, stepped frame by frame.

It starts from the first usable ``wls_baro`` fix (emulator.fix.snapshot.estimators),
then makes one scalar update per range at its own reception, the baro, the
inertial velocity and (``both``) the clock (emulator.fix.filter.ekf). B
filters step at once (:meth:`EkfEstimator.step`); the leader's filter is the
case B = 1.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import EstimatorFix, FrameInput, Needs
from emulator.fix.config import ALL_MODES, RANGE_SIGMA_FLOOR_M, Settings
from emulator.fix.filter.ekf import JUMP_MIN_RANGES, Ekf
from emulator.fix.measurements import Measurements, answer, one_root_fix
from emulator.fix.snapshot.integrity import chi2_isf
from emulator.fix.snapshot.solve import Fix
from emulator.fix.snapshot.wls_baro import WlsBaro
from emulator.truth.portable import norm
from protocol.ranging import RangingMode
from protocol.status import FixStatus

__all__ = ["EkfEstimator", "EkfStep"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class EkfStep:
    """One step of B filters: the state reported and the step's consistency."""

    position: F64  # (B, 3)
    bias: F64  # (B,)
    covariance: F64  # (B, 4, 4) of x, y, z, b
    gated: I64  # (B,) ranges the innovation gate refused
    nis: F64  # (B,) the summed NIS of the updates made
    dof: I64  # (B,) their degrees of freedom


class EkfEstimator:
    """``ekf``: the tracking filter, started from the first usable ``wls_baro`` fix."""

    needs = Needs(modes=ALL_MODES, baro=True, inertial=True, tracking=True)

    def __init__(self, settings: Settings | None = None) -> None:
        self.settings = settings or Settings()
        self.snapshot = WlsBaro(self.settings)
        self.filter: Ekf | None = None

    def start(self, first: Fix, velocity: F64, t_s: float, mode: RangingMode) -> None:
        """B filters from B first fixes (their joint covariance inflated 4x: the first fix
        is the least linear) and the inertial velocity (B, 3) at ``t_s``."""
        cov = np.asarray(first.covariance, dtype=float).copy()
        if mode is not RangingMode.ONE_WAY:  # no bias solved: any prior, it stays unobserved
            cov[..., 3, 3] = 1.0
        pos = np.array(first.position, ndmin=2)
        self.filter = Ekf.start(
            self.settings.ekf,
            pos,
            np.asarray(first.bias, dtype=float).reshape(pos.shape[0]),
            4.0 * cov.reshape(pos.shape[0], 4, 4),
            velocity,
            t_s,
        )

    def step(
        self,
        mode: RangingMode,
        anchors: F64,
        z: F64,
        sigma: F64,
        t_rx: F64,
        height_m: F64,
        baro_sigma_m: float,
        velocity: F64,
        clock_bias_m: F64 | None = None,
        present: NDArray[np.bool_] | None = None,
    ) -> EkfStep:
        """One frame of B filters: each range at its own reception ``t_rx`` (B, n), in slot
        order, then the baro (B,) and the inertial velocity (B, 3) at the last reception,
        and the clock (both). ``present`` (n,): the ranges heard (all by default)."""
        assert self.filter is not None
        ekf = self.filter
        s = self.settings
        one_way = mode is RangingMode.ONE_WAY
        n = z.shape[-1]
        have = np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool)
        gate = chi2_isf(s.false_alarm, 1) if s.integrity else None
        b_n = z.shape[0]
        nis = np.zeros(b_n)
        dof = np.zeros(b_n, dtype=np.int64)
        gated = np.zeros(b_n, dtype=np.int64)
        ekf.predict(t_rx[:, 0])
        if one_way and int(have.sum()) >= JUMP_MIN_RANGES:
            ekf.clock_jump(anchors, z, sigma, np.broadcast_to(have, z.shape))
        for j in range(n):
            if not have[j]:
                continue
            ekf.predict(t_rx[:, j])
            r = ekf.update_range(anchors[:, j], z[:, j], sigma[:, j], one_way=one_way, gate=gate)
            ok = np.isfinite(r)
            gated += ~ok
            nis += np.where(ok, r, 0.0)
            dof += ok
        nis += ekf.update_height(height_m, [baro_sigma_m])
        nis += ekf.update_velocity(velocity, s.ekf.inertial.velocity_sigma_mps)
        dof += 4
        if clock_bias_m is not None:
            nis += ekf.update_clock(clock_bias_m, [RANGE_SIGMA_FLOOR_M])
            dof += 1
        bias = ekf.x[:, 9].copy() if mode.measures_bias else np.zeros(b_n)
        cov = ekf.p[:, [0, 1, 2, 9]][:, :, [0, 1, 2, 9]]
        return EkfStep(ekf.position.copy(), bias, cov, gated, nis, dof)

    def fix(self, frame: FrameInput) -> EstimatorFix | None:
        if self.filter is None:
            first = self.snapshot.solve(Measurements.of(frame))
            if not bool(first.ok) or first.given_covariance is None:
                return answer(first)
            vel = frame.at_epoch.velocity_ecef_mps
            assert vel is not None, "ekf needs the inertial velocity"
            self.start(first, np.array(vel)[None], frame.epoch_s, frame.mode)
            return answer(dataclasses.replace(first, method="ekf"))
        order = sorted(frame.ranges, key=lambda r: r.t_rx_s)
        anchors = np.array([r.reported_ecef_m for r in order], dtype=float)
        if frame.mode is RangingMode.ONE_WAY:
            z = np.array([r.one_way_m for r in order])
        else:
            z = np.array([r.two_way_m for r in order])
        sigma = np.array([r.sigma_m for r in order])
        last = frame.at_last_rx
        assert last.velocity_ecef_mps is not None, "ekf needs the inertial velocity"
        clock = last.clock_bias_m
        step = self.step(
            frame.mode,
            anchors[None],
            z[None],
            sigma[None],
            np.array([[r.t_rx_s for r in order]]),
            np.array([last.baro_height_m]),
            frame.baro_sigma_m,
            np.array(last.velocity_ecef_mps)[None],
            clock_bias_m=None if math.isnan(clock) else np.array([clock]),
        )
        position, bias = step.position[0], float(step.bias[0])
        res = z - norm(anchors - position) - (bias if frame.mode is RangingMode.ONE_WAY else 0.0)
        gated = int(step.gated[0])
        if gated:
            log.info("ekf: %d range(s) of frame %d failed the innovation gate", gated, frame.frame)
        m = Measurements(frame.mode, anchors, z, sigma, np.asarray(last.baro_height_m), 0.0)
        fix = one_root_fix(
            position,
            np.asarray(bias),
            np.asarray(int(FixStatus.EXCLUDED) if gated else 0),
            res,
            m,
            "ekf",
            step.covariance[0],
            np.asarray(len(order) - gated),
        )
        return answer(fix, epoch="last_rx")
