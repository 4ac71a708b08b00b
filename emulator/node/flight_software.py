"""The leader's flight software: pseudo-ranges, one epoch, the fix (no truth).

Data flow of one frame (DESIGN.md), after the radio
(:mod:`emulator.node.radio`) has made its measurements:
:class:`FlightSoftware` turns the frame's measurements into pseudo-ranges
``rho_i = c (t_rx_i - t_tx_i)``, brings them to one epoch and solves the fix.
It never sees truth: its only other input is its own inertial displacement
(:class:`~emulator.devices.inertial.InertialSensor`, an emulated sensor).

Epoch alignment (the model): the ranges of one frame are received at
different instants t_i (20 ms apart; the leader moves 1.7 m per slot). The
fix epoch t_e is their mean. The leader's inertial navigation gives its own
displacement D_i = p(t_i) - p(t_e) over those few tens of milliseconds (dead
reckoning; the emulated sensor is exact by default), so each range is a range
from p(t_e) to the shifted anchor a_i - D_i. A velocity-and-acceleration
(second-order) model instead leaves the jerk term, ~1e-6 m in a turn, which
this geometry turns into centimetres. The bias moves too: b(t_i) = b(t_e) +
bdot (t_i - t_e), with bdot the slope of a straight-line fit to the last 50
fixes' biases, so rho_i + bdot (t_e - t_i) is referred to t_e.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.inertial import InertialSensor
from emulator.fix.api import (
    EstimatorError,
    EstimatorFix,
    FrameInput,
    RangeInput,
    SensorReading,
)
from emulator.fix.config import RANGE_SIGMA_FLOOR_M, Settings
from emulator.fix.filter.ekf import EkfConfig
from emulator.fix.measurements import checked_fix
from emulator.fix.registry import DEFAULT_METHOD, build
from emulator.fix.snapshot import plan_check
from emulator.fix.snapshot.integrity import DEFAULT_FALSE_ALARM
from emulator.fix.snapshot.solve import Fix
from emulator.node.clock_line import ClockLine, clock_from_both, epoch_of, line_fit
from emulator.node.radio import RangeMeasurement
from protocol.events import as_vec3
from protocol.ranging import RangingMode
from protocol.status import FixStatus
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S

__all__ = ["FixOutput", "FlightSoftware"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]


def _range_sigmas(ranges: list[RangeMeasurement]) -> F64:
    """Each range's sigma: its member's stated accuracy, never below the floor."""
    return np.maximum([m.accuracy_m for m in ranges], RANGE_SIGMA_FLOOR_M)


@dataclass(frozen=True)
class FixOutput:
    """The flight software's result for one frame."""

    frame: int
    epoch: Instant  # leader's clock
    fix: Fix | None  # None when too few ranges (or the estimator failed: ``error``)
    members_heard: int
    #: why the estimator gave no fix this frame (its exception or a bad answer)
    error: str | None = None


class FlightSoftware:
    """The leader's telemetric fix, frame by frame (sans-I/O, no truth).

    What is the leader's stays here: measurement assembly (pseudo-ranges, the
    two-way ranges, the clock line of ``both``), epoch alignment with its own
    inertial displacement and bias rate, the history of fixes. The fix itself
    is the method's estimator object (emulator.fix.registry), the same one
    replay and the navigation study drive.
    """

    def __init__(
        self,
        ins: InertialSensor,
        *,
        method: str = DEFAULT_METHOD,
        mode: RangingMode = RangingMode.ONE_WAY,
        options: Mapping[str, object] | None = None,
        align: bool = True,
        bias_rate: bool = True,
        baro: Callable[[int, Instant], float] | None = None,
        baro_sigma_m: float = 1.0,
        ekf: EkfConfig | None = None,
        integrity: bool = True,
        false_alarm: float = DEFAULT_FALSE_ALARM,
        plan: Mapping[int, tuple[float, float, float]] | None = None,
    ) -> None:
        self.ins = ins
        #: the formation's planned (along, right, up) offset of each member by sysid: the
        #: snapshot fixes are held to the bound of the planned geometry (plan_check)
        self.plan = plan
        self.integrity = integrity
        self.false_alarm = false_alarm
        settings = Settings(integrity, false_alarm, ekf or EkfConfig())
        self.spec, self.estimator = build(method, mode, settings, options)
        self.needs = self.spec.needs
        self.mode = mode
        #: the baro's reading (m above the ellipsoid) in a frame at an instant of the
        #: leader's clock: the sensor, not truth
        self.baro = baro
        if self.needs.baro and baro is None:
            raise ValueError(f"method {method} needs the leader's baro")
        self.baro_sigma_m = baro_sigma_m
        self.method = method
        self.align = align
        self.bias_rate = bias_rate
        self._history: list[tuple[Instant, F64, float]] = []  # epoch, position, bias
        self._rate: float | None = None  # _bias_rate of this history, once computed
        self._last_line: tuple[F64, F64] | None = None  # _line of this history, once made
        #: frames the estimator failed (its exception or an answer the run cannot use)
        self.estimator_errors = 0

    #: fixes in the bias-rate line; a line's slope has a standard error from three
    HISTORY = 50
    MIN_SCATTER = 3

    #: a slope is used only where it is this many standard errors from zero
    RATE_SIGNIFICANCE = 3.0

    def _bias_rate(self) -> float:
        """Slope of a straight line through the last fixes' biases, m/s.

        The slope counts only where it stands out of its own standard error
        (from the line's scatter), so only from three fixes on: on the paper's
        formation with noisy members each fix's bias is off by tens of metres,
        and a slope fitted through that noise, times the 40 ms between a
        frame's receptions, would add metres to the ranges. Exact fixes have no
        scatter: their slope always counts.
        """
        if self._rate is None:
            self._rate = self._fit_rate()
        return self._rate

    def _fit_rate(self) -> float:
        if not self.bias_rate or len(self._history) < self.MIN_SCATTER:
            return 0.0  # two fixes give a slope but no standard error: nothing to test
        t, b = self._line()
        _, slope, se = line_fit(t, b)
        if se > 0.0 and abs(slope) < self.RATE_SIGNIFICANCE * se:
            return 0.0
        return slope

    def _remember(self, epoch: Instant, position: F64, bias: float) -> None:
        """Keep the fix for the bias rate; restart the line when the clock jumps.

        A bias further from the line's prediction than five times the line's
        own scatter (plus 1 m) is a clock step or a frequency change: the
        history restarts from the last fix, so the rate is relearnt in three
        frames instead of fifty.
        """
        h = self._history
        if len(h) >= self.MIN_SCATTER:
            t_ref = h[-1][0]
            t, b = self._line()
            slope = self._bias_rate()
            resid = b - (b.mean() + slope * (t - t.mean()))
            predicted = b.mean() + slope * (epoch.minus(t_ref) - t.mean())
            if abs(bias - predicted) > 5.0 * float(np.sqrt(np.mean(resid**2))) + 1.0:
                del h[:-1]
        h.append((epoch, position, bias))
        del h[: -self.HISTORY]
        self._rate = self._last_line = None

    def _line(self) -> tuple[F64, F64]:
        """The remembered fixes' epochs less the last one's (s, as Instant.minus makes
        them, all at once) and their biases; made once for each history (the rate's fit
        and the clock-step test of a frame read the same)."""
        if self._last_line is None:
            h = self._history
            t_ref = h[-1][0]
            ps = np.array([x[0].ps for x in h], dtype=np.int64) - t_ref.ps
            frac = np.array([x[0].frac for x in h]) - t_ref.frac
            self._last_line = (ps + frac) / PS_PER_S, np.array([x[2] for x in h])
        return self._last_line

    def _forget_rate(self) -> None:
        """An unusable fix after the bias rate was used: the line may be what spoiled it
        (a slope fitted to noise); it restarts from the last usable fix."""
        if len(self._history) > 1 and self._bias_rate() != 0.0:
            del self._history[:-1]
            self._rate = self._last_line = None

    # -- measurement assembly -------------------------------------------------------

    def _reading(self, frame: int, at: Instant, clock: ClockLine | None) -> SensorReading:
        """The sensors the estimator declared, read at ``at`` (the others NaN / None)."""
        height = self.baro(frame, at) if self.needs.baro and self.baro is not None else math.nan
        velocity = as_vec3(self.ins.velocity(frame, at)) if self.needs.inertial else None
        bias = clock.at(at) if clock is not None and math.isfinite(clock.bias_m) else math.nan
        return SensorReading(at.seconds, height, velocity, bias)

    def _frame_input(
        self,
        frame: int,
        measured: list[RangeMeasurement],
        two_way: list[float] | None,
        heard: int,
        clock: ClockLine | None,
    ) -> tuple[Instant, Instant, FrameInput]:
        """The frame's measurements at one epoch, as the estimator API holds them."""
        n = len(measured)
        epoch = epoch_of(measured)
        reported = np.array([m.position for m in measured], dtype=float)
        one_way = np.array([C_MPS * m.t_rx.minus(Instant(m.t_tx_ps)) for m in measured])
        pseudo = one_way
        anchors = reported
        # one inertial call: the displacement to every reception and to the last fix
        at = [m.t_rx for m in measured] + ([self._history[-1][0]] if self._history else [])
        moved = self.ins.displacement(epoch, at)
        if self.align:
            anchors = reported - moved[:n]
            if self.mode.measures_bias:
                d = np.array([epoch.minus(m.t_rx) for m in measured])  # t_e - t_i
                pseudo = one_way + self._bias_rate() * d
        prior = None
        prior_bias = None
        if self._history:  # the previous fix carried forward by dead reckoning
            prior = as_vec3(self._history[-1][1] - moved[n])
            prior_bias = float(self._history[-1][2])
        sigma = _range_sigmas(measured)
        nan = math.nan
        two = [nan] * n if two_way is None else two_way
        if not self.mode.measures_bias:
            one_way = pseudo = np.full(n, nan)
        ranges = tuple(
            RangeInput(
                sysid=m.sysid,
                reported_ecef_m=as_vec3(r),
                anchor_ecef_m=as_vec3(a),
                sigma_m=float(s),
                t_rx_s=m.t_rx.seconds,
                t_tx_s=m.t_tx_ps * 1e-12,
                one_way_m=float(o),
                pseudorange_m=float(p),
                two_way_m=float(w),
            )
            for m, r, a, s, o, p, w in zip(
                measured, reported, anchors, sigma, one_way, pseudo, two, strict=True
            )
        )
        last = max(measured, key=lambda m: m.t_rx.seconds).t_rx
        return (
            epoch,
            last,
            FrameInput(
                frame=frame,
                mode=self.mode,
                epoch_s=epoch.seconds,
                ranges=ranges,
                at_epoch=self._reading(frame, epoch, clock),
                at_last_rx=self._reading(frame, last, clock),
                baro_sigma_m=self.baro_sigma_m,
                members_heard=heard,
                prior_ecef_m=prior,
                prior_bias_m=prior_bias,
            ),
        )

    # -- the estimator ----------------------------------------------------------------

    def _against_plan(self, frame: int, epoch: Instant, inputs: FrameInput, fix: Fix) -> Fix:
        """A snapshot fix whose planned geometry is singular: DEGENERATE, with the planned
        bound as its covariance (emulator.fix.snapshot.plan_check)."""
        assert self.plan is not None
        velocity = self.ins.velocity(frame, epoch)
        out = plan_check.hold_to_plan(
            fix, inputs, self.plan, velocity, self.baro_sigma_m, self.mode.measures_bias
        )
        if out is not fix:
            log.info("frame %d: the planned geometry is singular for this fix (DEGENERATE)", frame)
        return out

    def _estimate(self, frame: FrameInput) -> tuple[Fix | None, bool, str | None]:
        """The estimator's fix of the frame, whether it stands at the last reception
        (else at the epoch), and why it failed (None when it did not)."""
        if self.spec.builtin:  # our own: an exception is a bug, and surfaces
            out = self.estimator.fix(frame)
            if out is None:
                return None, False, None
            return out.solution, out.epoch == "last_rx", None
        try:
            out = self.estimator.fix(frame)
            if out is None:
                return None, False, None
            if not isinstance(out, EstimatorFix):
                raise EstimatorError(f"fix() returned {type(out).__name__}, not EstimatorFix")
            return checked_fix(frame, out, self.method), out.epoch == "last_rx", None
        # a plug-in is code we do not know: whatever it raises costs its frame, not the run
        except Exception as exc:
            self.estimator_errors += 1
            why = f"{type(exc).__name__}: {exc}"
            if self.estimator_errors == 1:
                log.exception(
                    "method %s failed in frame %d (run goes on)", self.method, frame.frame
                )
            else:
                log.debug("method %s failed in frame %d: %s", self.method, frame.frame, why)
            return None, False, why

    def _run(
        self,
        frame: int,
        measured: list[RangeMeasurement],
        two_way: list[float] | None,
        heard: int,
        clock: ClockLine | None = None,
    ) -> FixOutput:
        epoch, last, inputs = self._frame_input(frame, measured, two_way, heard, clock)
        fix, at_last, error = self._estimate(inputs)
        if fix is None:
            return FixOutput(frame, epoch, None, heard, error=error)
        # (a height-aided snapshot: without a height, a fix kilometres off in height
        # (VDOP in the thousands) sees another geometry, and the test would say so)
        if self.plan is not None and self.needs.baro and not self.needs.tracking and fix.ok:
            fix = self._against_plan(frame, epoch, inputs, fix)
        at = last if at_last else epoch
        if bool(fix.ok):
            self._remember(at, fix.position.copy(), float(fix.bias))
        else:
            self._forget_rate()
        return FixOutput(frame, at, fix, heard)

    # -- the frame's entry points -----------------------------------------------------

    def solve_two_way(
        self,
        frame: int,
        ranges: list[tuple[RangeMeasurement, float]],
        heard: int | None = None,
    ) -> FixOutput:
        """The fix from two-way ranges (no clock bias) and the baro.

        The ranges are geometric distances at each member's reception instant;
        the anchors are brought to the frame's epoch with the leader's own
        displacement, as for one-way ranges. Three ranges and the height suffice.
        ``heard``: the members heard in the frame (default: those with a range);
        the run's last frame hears them all and has no range (no next frame).
        Mode ``both``: the one-way pseudo-ranges of the same beacons give the clock
        bias (:meth:`clock_from_both`), reported with the fix, and a member whose
        two ranges disagree is left out (EXCLUDED).
        """
        heard = len(ranges) if heard is None else heard
        if not ranges:
            return FixOutput(frame, Instant(0), None, heard)
        clock = None
        meaconed: set[int] = set()
        if self.mode is RangingMode.BOTH:
            clock, meaconed = clock_from_both(
                ranges, integrity=self.integrity, false_alarm=self.false_alarm
            )
            ranges = [(m, r) for m, r in ranges if m.sysid not in meaconed]
        if len(ranges) < self.needs.ranges_needed(self.mode):
            epoch = epoch_of([m for m, _ in ranges]) if ranges else Instant(0)
            return FixOutput(frame, epoch, None, heard)
        out = self._run(frame, [m for m, _ in ranges], [r for _, r in ranges], heard, clock)
        if meaconed and out.fix is not None:
            status = int(out.fix.status) | int(FixStatus.EXCLUDED)
            out = dataclasses.replace(
                out, fix=dataclasses.replace(out.fix, status=np.asarray(status))
            )
        return out

    def solve(self, frame: int, ranges: list[RangeMeasurement]) -> FixOutput:
        """The fix from the frame's one-way pseudo-ranges."""
        heard = len(ranges)
        if heard == 0:
            return FixOutput(frame, Instant(0), None, 0)
        if heard < self.needs.ranges_needed(self.mode):
            return FixOutput(frame, epoch_of(ranges), None, heard)
        return self._run(frame, ranges, None, heard)
