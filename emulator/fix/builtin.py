"""The built-in estimators: one object per method, one implementation per method.

Each snapshot method has a vectorised :meth:`solve` over epochs
(:class:`Measurements` with any leading axes) and a per-frame :meth:`fix`
that is :meth:`solve` of the frame as a batch of one: the leader and replay
call ``fix``, the navigation study calls ``solve`` on thousands of epochs, and
the two give the same bits (tests/test_estimators.py, over the whole flight).
The tracking filter steps B filters at once (:meth:`EkfEstimator.step`); the
leader's filter is the case B = 1.

Methods (:mod:`emulator.fix.registry` holds the names and what each needs):

- ``paper``, ``closed_form``, ``wls``: one-way snapshot fixes of the ranges
  alone (:func:`emulator.fix.solve_fix`);
- ``wls_baro``: height-aided least squares with the leader's baro, tested by
  the residual test with one member's exclusion (emulator.fix.integrity);
  one-way (the bias solved) or two-way (no bias; ``both``: reported from the
  clock line);
- ``ekf``: the extended Kalman filter (emulator.fix.ekf), started from the
  first usable ``wls_baro`` fix, then one scalar update per range at its own
  reception, the baro, the inertial velocity and (``both``) the clock.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import (
    EstimatorFix,
    FrameInput,
    Needs,
)
from emulator.fix.ekf import JUMP_MIN_RANGES, Ekf, EkfConfig
from emulator.fix.height import HeightFix, best_of, centre_start, height_aided, start_at_height
from emulator.fix.integrity import DEFAULT_FALSE_ALARM, chi2_isf, raim
from emulator.fix.measurements import Measurements, answer, one_root_fix
from emulator.fix.solve import Fix, SnapshotMethod, solve_fix
from emulator.truth.portable import norm
from protocol.ranging import RangingMode
from protocol.status import FixStatus

__all__ = [
    "RANGE_SIGMA_FLOOR_M",
    "EkfEstimator",
    "EkfStep",
    "Measurements",
    "Settings",
    "Snapshot",
    "WlsBaro",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: A range's weight never exceeds that of this sigma, m (members stating k = 0).
RANGE_SIGMA_FLOOR_M = 0.01
ALL_MODES = frozenset(RangingMode)


@dataclass(frozen=True)
class Settings:
    """What the built-ins are built from: the scenario's ``[fix]`` and the leader's models."""

    #: the residual test of wls_baro, the innovation gate of ekf
    integrity: bool = True
    false_alarm: float = DEFAULT_FALSE_ALARM
    ekf: EkfConfig = field(default_factory=EkfConfig)


class Snapshot:
    """``paper``, ``closed_form``, ``wls``: a one-way fix of the frame's ranges alone."""

    needs = Needs(modes=frozenset({RangingMode.ONE_WAY}))

    def __init__(self, method: SnapshotMethod) -> None:
        self.method: SnapshotMethod = method

    def solve(self, m: Measurements) -> Fix:
        return solve_fix(m.anchors, m.ranges, prior=m.prior, method=self.method, sigma_m=m.sigma)

    def fix(self, frame: FrameInput) -> EstimatorFix:
        return answer(self.solve(Measurements.of(frame)))


class WlsBaro:
    """``wls_baro``: height-aided least squares (the ranges and the baro), tested."""

    needs = Needs(modes=ALL_MODES, baro=True)

    def __init__(self, settings: Settings | None = None) -> None:
        self.settings = settings or Settings()

    def _tested(
        self, m: Measurements, start: F64, *, with_bias: bool, more_starts: tuple[F64, ...] = ()
    ) -> tuple[HeightFix, I64, I64]:
        """The fix (of least cost from ``start`` and ``more_starts``), its FixStatus and the
        members it used: INTEGRITY when the residual test failed and no exclusion
        passed, EXCLUDED when one member was left out, NOT_CONVERGED, DEGENERATE for a
        position that is not finite."""
        n = m.ranges.shape[-1]
        dof = n + 1 - (4 if with_bias else 3)
        common = {
            "sigma_range_m": m.sigma,
            "sigma_height_m": m.baro_sigma_m,
            "start": start,
            "with_bias": with_bias,
        }
        s = self.settings
        if not s.integrity or dof < 1:
            fixes = [
                height_aided(m.anchors, m.ranges, m.height_m, **{**common, "start": st})  # type: ignore[arg-type]
                for st in (start, *more_starts)
            ]
            hf = fixes[0] if len(fixes) == 1 else best_of(fixes)
            flags = np.zeros(np.shape(hf.bias), dtype=np.int64)
            used = np.full(np.shape(hf.bias), n, dtype=np.int64)
        else:
            check = raim(
                m.anchors,
                m.ranges,
                m.height_m,
                sigma_range_m=m.sigma,
                sigma_height_m=m.baro_sigma_m,
                start=start,
                with_bias=with_bias,
                false_alarm=s.false_alarm,
                more_starts=more_starts,
            )
            hf = check.fix
            excluded = np.asarray(check.excluded)
            unresolved = np.asarray(check.unresolved)
            flags = np.where(
                unresolved,
                int(FixStatus.INTEGRITY),
                np.where(excluded >= 0, int(FixStatus.EXCLUDED), 0),
            ).astype(np.int64)
            used = (n - (excluded >= 0)).astype(np.int64)
            if unresolved.ndim == 0:  # one frame: say what happened
                if bool(unresolved):
                    log.warning(
                        "integrity: residual test failed (T %.1f > %.1f), no exclusion",
                        float(check.statistic),
                        check.threshold,
                    )
                elif int(excluded) >= 0:
                    log.info("integrity: member at index %d excluded", int(excluded))
        finite = np.all(np.isfinite(hf.position), axis=-1)
        status = (
            flags
            | np.where(hf.converged, 0, int(FixStatus.NOT_CONVERGED))
            | np.where(finite, 0, int(FixStatus.DEGENERATE))
        )
        return hf, np.asarray(status, dtype=np.int64), used

    def solve(self, m: Measurements) -> Fix:
        if m.mode is RangingMode.ONE_WAY:
            # from the closed form moved to the baro's height: the previous fix, carried
            # forward, lies tens of metres along this geometry's valley of near-equal
            # cost, which damped Gauss-Newton crawls along; the closed form does not
            cf = solve_fix(m.anchors, m.ranges, method="closed_form")
            fallback = m.anchors.mean(axis=-2) if m.prior is None else m.prior
            start = start_at_height(cf.position, cf.bias, m.height_m, fallback)
            # and from the members' centre at that height: on noisy ranges (k = 3) the
            # closed form can land in another valley, kilometres off, the centre not
            centre = centre_start(m.anchors, m.ranges, m.height_m, with_bias=True)
            hf, status, used = self._tested(m, start, with_bias=True, more_starts=(centre,))
            res = m.ranges - norm(m.anchors - hf.position[..., None, :]) - hf.bias[..., None]
            bias = hf.bias
        else:
            base = m.anchors.mean(axis=-2) if m.prior is None else m.prior
            start = np.concatenate([base, np.zeros((*base.shape[:-1], 1))], axis=-1)
            hf, status, used = self._tested(m, start, with_bias=False)
            res = m.ranges - norm(m.anchors - hf.position[..., None, :])
            shape = np.shape(hf.bias)
            bias = np.zeros(shape) if m.clock_bias_m is None else np.asarray(m.clock_bias_m)
        return one_root_fix(hf.position, bias, status, res, m, "wls_baro", hf.covariance, used)

    def fix(self, frame: FrameInput) -> EstimatorFix:
        return answer(self.solve(Measurements.of(frame)))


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
        nis += ekf.update_velocity(velocity, s.ekf.ins_sigma_mps)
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
