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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from emulator.devices.inertial import InertialSensor
from emulator.fix import DEFAULT_METHOD, Fix, FixStatus, Method, solve_fix
from emulator.fix.ekf import JUMP_MIN_RANGES, Ekf, EkfConfig
from emulator.fix.height import HeightFix, height_aided, start_at_height
from emulator.fix.integrity import DEFAULT_FALSE_ALARM, MIN_DOF_EXCLUSION, chi2_isf, raim
from emulator.fix.plugin import Estimator, FrameInput, RangeInput, is_plugin, load_estimator
from emulator.node.radio import RangeMeasurement
from emulator.truth.portable import dot, norm
from protocol.codec import as_vec3
from protocol.status import MIN_RANGES
from protocol.timebase import Instant
from protocol.units import C_MPS

__all__ = ["ClockLine", "FixOutput", "FlightSoftware"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: A range's weight never exceeds that of this sigma, m (members stating k = 0).
RANGE_SIGMA_FLOOR_M = 0.01
#: The methods that solve with the baro's height (the EKF starts from wls_baro's fix).
HEIGHT_METHODS = ("wls_baro", "ekf")
#: A clock line (bias and rate) needs this many members.
MIN_LINE_FIT = 2


def _range_sigmas(ranges: list[RangeMeasurement]) -> F64:
    """Each range's sigma: its member's stated accuracy, never below the floor."""
    return np.maximum([m.accuracy_m for m in ranges], RANGE_SIGMA_FLOOR_M)


def _with_status(hf: HeightFix, flags: int) -> tuple[HeightFix, int]:
    """A height-aided fix and its FixStatus: ``flags`` and what the solve itself says."""
    finite = bool(np.all(np.isfinite(hf.position)))
    status = (
        flags
        | (0 if hf.converged else int(FixStatus.NOT_CONVERGED))
        | (0 if finite else int(FixStatus.DEGENERATE))
    )
    return hf, status


def _line_fit(t: F64, d: F64) -> tuple[float, float]:
    """Least-squares line ``d = c0 + c1 t`` (intercept, slope), centred on the mean of ``t``."""
    tc = t - t.mean()
    denom = float(dot(tc, tc))
    slope = float(dot(tc, d - d.mean())) / denom if denom > 0.0 else 0.0
    return float(d.mean()) - slope * float(t.mean()), slope


def _epoch_of(ranges: list[RangeMeasurement]) -> Instant:
    """The frame's fix epoch: the mean of its receptions, on the leader's clock."""
    base = ranges[0].t_rx
    offsets = np.array([m.t_rx.minus(base) for m in ranges])
    return base.plus(float(offsets.mean()))


def _fix(
    position: F64,
    bias: float,
    status: int,
    res: F64,
    sigma: F64,
    anchors: F64,
    method: str,
    covariance: F64 | None,
) -> Fix:
    """A one-epoch Fix from an estimator that has one solution (no second root)."""
    return Fix(
        position=position,
        bias=np.asarray(bias),
        status=np.asarray(status, dtype=np.int64),
        residual_rms_m=np.asarray(np.sqrt(np.mean(res**2))),
        chi2=np.asarray(np.sum((res / sigma) ** 2)),
        alt_position=position,
        alt_bias=np.asarray(bias),
        root_separation_m=np.asarray(0.0),
        iterations=np.asarray(0),
        method=method,
        anchors=anchors,
        sigma_m=np.asarray(sigma),
        given_covariance=covariance,
    )


@dataclass(frozen=True)
class ClockLine:
    """The leader's clock bias as a straight line: ``bias_m`` at ``epoch``, ``rate_mps``."""

    epoch: Instant
    bias_m: float
    rate_mps: float

    def at(self, t: Instant) -> float:
        return self.bias_m + self.rate_mps * t.minus(self.epoch)


@dataclass(frozen=True)
class FixOutput:
    """The flight software's result for one frame."""

    frame: int
    epoch: Instant  # leader's clock
    fix: Fix | None  # None when fewer than four ranges
    members_heard: int


class FlightSoftware:
    """The leader's telemetric fix, frame by frame (sans-I/O, no truth)."""

    def __init__(
        self,
        ins: InertialSensor,
        *,
        method: str = DEFAULT_METHOD,
        align: bool = True,
        bias_rate: bool = True,
        baro: Callable[[int, Instant], float] | None = None,
        baro_sigma_m: float = 1.0,
        ekf: EkfConfig | None = None,
        integrity: bool = True,
        false_alarm: float = DEFAULT_FALSE_ALARM,
    ) -> None:
        self.ins = ins
        #: method "ekf": the filter's models (None: their defaults); the filter once started
        self.ekf_config = ekf or EkfConfig()
        self.ekf: Ekf | None = None
        #: the residual test of wls_baro, the innovation gate of ekf
        self.integrity = integrity
        self.false_alarm = false_alarm
        #: a user's estimator, for a method "package.module:Name" (emulator.fix.plugin)
        self.estimator: Estimator | None = load_estimator(method) if is_plugin(method) else None
        #: the baro's reading (m above the ellipsoid) in a frame at an instant of the
        #: leader's clock: the sensor, not truth
        self.baro = baro
        self.baro_sigma_m = baro_sigma_m
        self.method = method
        self.align = align
        self.bias_rate = bias_rate
        self._history: list[tuple[Instant, F64, float]] = []  # epoch, position, bias
        self._rate: float | None = None  # _bias_rate of this history, once computed

    #: fixes in the bias-rate line; a line needs two, its scatter three
    HISTORY = 50
    MIN_LINE = 2
    MIN_SCATTER = 3

    #: a slope is used only where it is this many standard errors from zero
    RATE_SIGNIFICANCE = 3.0

    def _bias_rate(self) -> float:
        """Slope of a straight line through the last fixes' biases, m/s.

        With three fixes or more the slope counts only where it stands out of
        its own standard error (from the line's scatter): on the paper's
        formation with noisy members each fix's bias is off by tens of metres,
        and a slope fitted through that noise, times the 40 ms between a frame's
        receptions, would add metres to the ranges. Exact fixes have no scatter:
        their slope always counts.
        """
        if self._rate is None:
            self._rate = self._fit_rate()
        return self._rate

    def _fit_rate(self) -> float:
        if not self.bias_rate or len(self._history) < self.MIN_LINE:
            return 0.0
        t_ref = self._history[-1][0]
        t = np.array([h[0].minus(t_ref) for h in self._history])
        b = np.array([h[2] for h in self._history])
        tc = t - t.mean()
        denom = float(dot(tc, tc))
        if denom <= 0:
            return 0.0
        slope = float(dot(tc, b - b.mean()) / denom)
        if len(b) >= self.MIN_SCATTER:
            resid = b - b.mean() - slope * tc
            se = float(np.sqrt(dot(resid, resid) / (len(b) - 2) / denom))
            if abs(slope) < self.RATE_SIGNIFICANCE * se:
                return 0.0
        return slope

    def _remember(self, epoch: Instant, position: F64, bias: float) -> None:
        """Keep the fix for the bias rate; restart the line when the clock jumps.

        A bias further from the line's prediction than five times the line's
        own scatter (plus 1 m) is a clock step or a frequency change: the
        history restarts from the last fix, so the rate is relearnt in two
        frames instead of fifty.
        """
        h = self._history
        if len(h) >= self.MIN_SCATTER:
            t_ref = h[-1][0]
            t = np.array([x[0].minus(t_ref) for x in h])
            b = np.array([x[2] for x in h])
            slope = self._bias_rate()
            resid = b - (b.mean() + slope * (t - t.mean()))
            predicted = b.mean() + slope * (epoch.minus(t_ref) - t.mean())
            if abs(bias - predicted) > 5.0 * float(np.sqrt(np.mean(resid**2))) + 1.0:
                del h[:-1]
        h.append((epoch, position, bias))
        del h[: -self.HISTORY]
        self._rate = None

    def _plugin(
        self,
        frame: int,
        epoch: Instant,
        anchors: F64,
        rho: F64,
        prior: F64 | None,
        ranges: list[RangeMeasurement],
    ) -> Fix | None:
        """A user's estimator: the frame's measurements in, its fix (or None) out."""
        assert self.estimator is not None
        sigma = _range_sigmas(ranges)
        inputs = FrameInput(
            frame=frame,
            epoch_s=epoch.seconds,
            ranges=tuple(
                RangeInput(m.sysid, as_vec3(a), float(r), float(s))
                for m, a, r, s in zip(ranges, anchors, rho, sigma, strict=True)
            ),
            baro_height_m=self.baro(frame, epoch) if self.baro is not None else float("nan"),
            baro_sigma_m=self.baro_sigma_m,
            prior_ecef_m=None if prior is None else as_vec3(prior),
            prior_bias_m=None if prior is None else float(self._history[-1][2]),
        )
        out = self.estimator.fix(inputs)
        if out is None:
            return None
        position = np.asarray(out.position_ecef_m, dtype=float)
        bias = float(out.bias_m)
        finite = bool(np.all(np.isfinite(position)) and np.isfinite(bias))
        status = int(out.status) | (0 if finite else int(FixStatus.DEGENERATE))
        res = rho - norm(anchors - position) - bias
        cov = None if out.covariance is None else np.asarray(out.covariance, dtype=float)
        return _fix(position, bias, status, res, sigma, anchors, self.method, cov)

    def _snapshot_with_height(
        self, anchors: F64, rho: F64, height: float, sigma: F64, start: F64, *, with_bias: bool
    ) -> tuple[HeightFix, int]:
        """Height-aided least squares, tested and (on an alarm) one member excluded.

        The fix and its FixStatus: INTEGRITY when the test failed and no exclusion
        passed, EXCLUDED when one member was left out (emulator.fix.integrity),
        NOT_CONVERGED, DEGENERATE for a position that is not finite.
        """
        dof = len(rho) + 1 - (4 if with_bias else 3)
        common: dict[str, Any] = {
            "sigma_range_m": sigma,
            "sigma_height_m": self.baro_sigma_m,
            "start": start,
            "with_bias": with_bias,
        }
        flags = 0
        if not self.integrity or dof < 1:
            return _with_status(height_aided(anchors, rho, height, **common), flags)
        check = raim(anchors, rho, height, false_alarm=self.false_alarm, **common)
        if bool(check.unresolved):
            flags |= int(FixStatus.INTEGRITY)
            log.warning(
                "integrity: residual test failed (T %.1f > %.1f), no exclusion",
                float(check.statistic),
                check.threshold,
            )
        elif int(check.excluded) >= 0:
            flags |= int(FixStatus.EXCLUDED)
            log.info("integrity: member at index %d excluded", int(check.excluded))
        return _with_status(check.fix, flags)

    def _height_aided(
        self,
        frame: int,
        epoch: Instant,
        anchors: F64,
        rho: F64,
        prior: F64 | None,
        ranges: list[RangeMeasurement],
    ) -> Fix:
        """``wls_baro``: the ranges and the baro's height (emulator.fix.height)."""
        if self.baro is None:
            raise ValueError(f"method {self.method} needs the leader's baro")
        height = self.baro(frame, epoch)
        sigma = _range_sigmas(ranges)
        # from the closed form moved to the baro's height: the previous fix, carried
        # forward, lies tens of metres along this geometry's valley of near-equal
        # cost, which damped Gauss-Newton crawls along; the closed form does not
        cf = solve_fix(anchors, rho, method="closed_form")
        fallback = anchors.mean(axis=0) if prior is None else prior
        start = start_at_height(cf.position, cf.bias, height, fallback)
        hf, status = self._snapshot_with_height(anchors, rho, height, sigma, start, with_bias=True)
        res = rho - norm(anchors - hf.position) - hf.bias
        return _fix(
            hf.position, float(hf.bias), status, res, sigma, anchors, "wls_baro", hf.covariance
        )

    # -- the tracking filter (method "ekf") -------------------------------------------

    def _ekf_start(self, frame: int, first: FixOutput, *, one_way: bool) -> FixOutput:
        """Start the filter from the frame's snapshot fix (its joint covariance, inflated
        4x: the first fix is the least linear); that fix is the frame's report."""
        f = first.fix
        if f is None or not f.ok or f.given_covariance is None:
            return first
        cov = np.asarray(f.given_covariance, dtype=float).copy()
        if not one_way:  # no bias measured: any prior, it stays unobserved
            cov[3, 3] = 1.0
        self.ekf = Ekf.start(
            self.ekf_config,
            f.position[None],
            np.array([float(f.bias)]),
            4.0 * cov[None],
            self.ins.velocity(frame, first.epoch)[None],
            first.epoch.seconds,
        )
        return FixOutput(
            frame, first.epoch, dataclasses.replace(f, method="ekf"), first.members_heard
        )

    def _ekf_frame(
        self,
        frame: int,
        items: list[tuple[RangeMeasurement, float]],
        *,
        one_way: bool,
        clock: ClockLine | None = None,
    ) -> FixOutput:
        """One frame of the filter: each range at its own reception, then the baro and
        the inertial velocity at the frame's last reception (the fix's epoch)."""
        assert self.baro is not None and self.ekf is not None
        ekf = self.ekf
        order = sorted(items, key=lambda mz: mz[0].t_rx.seconds)
        sigma = _range_sigmas([m for m, _ in order])
        anchors = np.array([m.position for m, _ in order], dtype=float)
        z = np.array([r for _, r in order])
        gate = chi2_isf(self.false_alarm, 1) if self.integrity else None
        ekf.predict(order[0][0].t_rx.seconds)
        if one_way and len(order) >= JUMP_MIN_RANGES:
            ekf.clock_jump(anchors[None], z[None], sigma[None], np.ones((1, len(z)), dtype=bool))
        gated = 0
        for (m, r), a, sg in zip(order, anchors, sigma, strict=True):
            ekf.predict(m.t_rx.seconds)
            nis = ekf.update_range(a[None], [r], [sg], one_way=one_way, gate=gate)
            gated += int(not np.isfinite(nis[0]))
        epoch = order[-1][0].t_rx
        ekf.update_height([self.baro(frame, epoch)], [self.baro_sigma_m])
        ekf.update_velocity(self.ins.velocity(frame, epoch)[None], self.ekf_config.ins_sigma_mps)
        if clock is not None and np.isfinite(clock.bias_m):  # both: the clock measured directly
            ekf.update_clock([clock.at(epoch)], [RANGE_SIGMA_FLOOR_M])
        position = ekf.position[0].copy()
        bias = float(ekf.x[0, 9]) if one_way or clock is not None else 0.0
        cov = ekf.p[0][np.ix_([0, 1, 2, 9], [0, 1, 2, 9])]
        res = z - norm(anchors - position) - (bias if one_way else 0.0)
        status = int(FixStatus.EXCLUDED) if gated else 0
        if gated:
            log.info("ekf: %d range(s) of frame %d failed the innovation gate", gated, frame)
        fix = _fix(position, bias, status, res, sigma, anchors, "ekf", cov)
        self._remember(epoch, position, bias)
        return FixOutput(frame, epoch, fix, len(items))

    def clock_from_both(
        self, ranges: list[tuple[RangeMeasurement, float]]
    ) -> tuple[ClockLine, set[int]]:
        """``both``: the clock bias as a line in time (m at an epoch, m/s), and the
        members whose one-way range disagrees with their two-way one (a meaconer).

        For each member d_i = c (t_rx - t_tx) - r_i = b(t_rx_i) + timing noise: the
        members' navigation error is in both ranges and cancels. A straight line
        through d_i against t_rx_i gives b and its rate; a member whose residual
        fails the chi-square test (the radio's 1 cm timing floor, the configured
        false-alarm probability) is left out, the largest first, while two degrees
        of freedom remain.
        """
        measured = [m for m, _ in ranges]
        epoch = _epoch_of(measured)
        t = np.array([m.t_rx.minus(epoch) for m in measured])
        d = np.array([C_MPS * m.t_rx.minus(Instant(m.t_tx_ps)) - r for m, r in ranges])
        keep = np.ones(len(d), dtype=bool)
        out: set[int] = set()
        while True:
            tk, dk = t[keep], d[keep]
            if len(dk) < MIN_LINE_FIT:
                return ClockLine(epoch, float(dk.mean()) if len(dk) else float("nan"), 0.0), out
            coef = _line_fit(tk, dk)
            res = dk - (coef[0] + coef[1] * tk)
            dof = len(dk) - 2
            stat = float(np.sum((res / RANGE_SIGMA_FLOOR_M) ** 2))
            if (
                not self.integrity
                or dof < MIN_DOF_EXCLUSION
                or stat <= chi2_isf(self.false_alarm, dof)
            ):
                return ClockLine(epoch, float(coef[0]), float(coef[1])), out
            worst = int(np.flatnonzero(keep)[np.argmax(np.abs(res))])
            keep[worst] = False
            out.add(measured[worst].sysid)
            log.info(
                "both: member %d's one-way and two-way ranges disagree: left out",
                measured[worst].sysid,
            )

    def solve_two_way(
        self,
        frame: int,
        ranges: list[tuple[RangeMeasurement, float]],
        heard: int | None = None,
        *,
        both: bool = False,
        clock: ClockLine | None = None,
    ) -> FixOutput:
        """The fix from two-way ranges (no clock bias) and the baro (``wls_baro``, ``ekf``).

        The ranges are geometric distances at each member's reception instant;
        the anchors are brought to the frame's epoch with the leader's own
        displacement, as for one-way ranges. Three ranges and the height suffice.
        ``heard``: the members heard in the frame (default: those with a range);
        the run's last frame hears them all and has no range (no next frame).
        ``both``: the one-way pseudo-ranges of the same beacons give the clock
        bias (:meth:`clock_from_both`), reported with the fix (``clock``).
        """
        heard = len(ranges) if heard is None else heard
        if not ranges:
            return FixOutput(frame, Instant(0), None, heard)
        if both:  # the clock from the two kinds of range; a meaconer's member left out
            line, meaconed = self.clock_from_both(ranges)
            ranges = [(m, r) for m, r in ranges if m.sysid not in meaconed]
            out = self.solve_two_way(frame, ranges, heard, clock=line)
            if meaconed and out.fix is not None:
                status = int(out.fix.status) | int(FixStatus.EXCLUDED)
                out = dataclasses.replace(
                    out, fix=dataclasses.replace(out.fix, status=np.asarray(status))
                )
            return out
        measured = [m for m, _ in ranges]
        epoch = _epoch_of(measured)
        if len(ranges) < MIN_RANGES - 1 or self.baro is None or self.method not in HEIGHT_METHODS:
            return FixOutput(frame, epoch, None, heard)
        if self.method == "ekf" and self.ekf is not None:
            out = self._ekf_frame(frame, ranges, one_way=False, clock=clock)
            return dataclasses.replace(out, members_heard=heard)
        r = np.array([rng for _, rng in ranges])
        anchors = np.array([m.position for m in measured], dtype=float)
        at = [m.t_rx for m in measured] + ([self._history[-1][0]] if self._history else [])
        moved = self.ins.displacement(epoch, at)
        n = len(measured)
        if self.align:
            anchors = anchors - moved[:n]
        height = self.baro(frame, epoch)
        sigma = _range_sigmas(measured)
        if self._history:
            start = np.append(self._history[-1][1] - moved[n], 0.0)
        else:  # the members' centre, at the baro's height (the baro pulls it in)
            start = np.append(anchors.mean(axis=0), 0.0)
        hf, status = self._snapshot_with_height(anchors, r, height, sigma, start, with_bias=False)
        res = r - norm(anchors - hf.position)
        bias = 0.0 if clock is None else clock.at(epoch)
        fix = _fix(hf.position, bias, status, res, sigma, anchors, "wls_baro", hf.covariance)
        if fix.ok:
            self._remember(epoch, fix.position.copy(), bias)
        out = FixOutput(frame, epoch, fix, heard)
        return self._ekf_start(frame, out, one_way=False) if self.method == "ekf" else out

    def solve(self, frame: int, ranges: list[RangeMeasurement]) -> FixOutput:
        heard = len(ranges)
        if heard == 0:
            return FixOutput(frame, Instant(0), None, 0)
        epoch = _epoch_of(ranges)
        if heard < MIN_RANGES:
            return FixOutput(frame, epoch, None, heard)
        rho = np.array([C_MPS * m.t_rx.minus(Instant(m.t_tx_ps)) for m in ranges])
        if self.method == "ekf" and self.ekf is not None:  # each range at its own epoch
            return self._ekf_frame(
                frame, list(zip(ranges, rho.tolist(), strict=True)), one_way=True
            )
        anchors = np.array([m.position for m in ranges], dtype=float)
        d = np.array([epoch.minus(m.t_rx) for m in ranges])  # t_e - t_i
        # one inertial call: the displacement to every reception and to the last fix
        at = [m.t_rx for m in ranges] + ([self._history[-1][0]] if self._history else [])
        moved = self.ins.displacement(epoch, at)
        if self.align:
            anchors = anchors - moved[:heard]
            rho = rho + self._bias_rate() * d
        prior = None
        if self._history:
            # the previous fix carried forward by dead reckoning
            prior = self._history[-1][1] - moved[heard]
        if self.estimator is not None:
            fix = self._plugin(frame, epoch, anchors, rho, prior, ranges)
        elif self.method in HEIGHT_METHODS:
            fix = self._height_aided(frame, epoch, anchors, rho, prior, ranges)
        else:
            sigma = _range_sigmas(ranges)
            method = cast(Method, self.method)
            fix = solve_fix(anchors, rho, prior=prior, method=method, sigma_m=sigma)
        if fix is None:
            return FixOutput(frame, epoch, None, heard)
        if fix.ok:
            self._remember(epoch, fix.position.copy(), float(fix.bias))
        out = FixOutput(frame, epoch, fix, heard)
        return self._ekf_start(frame, out, one_way=True) if self.method == "ekf" else out
