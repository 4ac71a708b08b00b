"""The navigation study's checks: the residual test's rates, the filter's recovery."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from numpy.typing import NDArray

from emulator.devices.fault_plan import ClockStep
from emulator.fix.snapshot.integrity import MIN_DOF_EXCLUSION, raim
from emulator.study.navigation import (
    SIGMA_FLOOR_M,
    Draws,
    NavConfig,
    Setup,
    draw,
    estimate,
    height_starts,
)
from emulator.truth.trajectory import FlightTruth

__all__ = ["IntegrityRates", "Recovery", "integrity_rates", "recovery"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class IntegrityRates:
    """A snapshot configuration's residual test over fault-free and faulty draws."""

    configuration: str
    k: float
    fault: str
    dof: int
    false_alarm_configured: float
    false_alarm_rate: float
    detection_rate: float
    #: of the detected epochs, those that excluded the faulty member (NaN: no exclusion possible)
    correct_exclusion_rate: float

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _raim(
    d: Draws, config: NavConfig, setup: Setup, rho: F64, anchors: F64
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.bool_], int]:
    t_n, n = anchors.shape[1:3]
    a = anchors.reshape(-1, n, 3)
    r = rho.reshape(-1, n)
    sigma = np.repeat(d.sigma, t_n)[:, None] * np.ones(n)
    one_way = config.ranging == "one_way"
    baro = d.baro_m.reshape(-1)
    start, *more = height_starts(a, r, baro, one_way=one_way)
    res = raim(
        a,
        r,
        baro,
        sigma_range_m=sigma,
        sigma_height_m=setup.baro_sigma_m if config.baro else math.inf,
        start=start,
        with_bias=one_way,
        false_alarm=setup.false_alarm,
        more_starts=more,
    )
    return res.alarm, res.excluded, res.unresolved, res.dof


def integrity_rates(
    d: Draws, config: NavConfig, setup: Setup, sigmas: float = 10.0
) -> list[IntegrityRates]:
    """False alarms on ``d``; then a ``sigmas``-sigma fault on one member per draw.

    Two faults, each on member ``draw mod n`` for the whole flight: a meaconer
    (a range bias of sigmas * k) and a false position (the reported position
    moved by sigmas * k along the leader-member line, away from the leader).
    """
    one_way = config.ranging == "one_way"
    rho = d.one_way() if one_way else np.array(d.two_way())
    b_n, t_n, n = d.anchors.shape[:3]
    alarm, _, _, dof = _raim(d, config, setup, rho, d.anchors)
    k = float(d.k[0])
    out = []
    faulty = np.arange(b_n) % n
    for fault in ("meaconer", "false position"):
        r = rho.copy()
        a = d.anchors.copy()
        size = sigmas * max(k, SIGMA_FLOOR_M)
        for b in range(b_n):
            j = faulty[b]
            if fault == "meaconer":
                r[b, :, j] += size
            else:
                los = a[b, :, j] - d.truth.position[:, 0]
                a[b, :, j] += size * los / np.linalg.norm(los, axis=-1, keepdims=True)
        f_alarm, f_excl, _, _ = _raim(d, config, setup, r, a)
        f_alarm = f_alarm.reshape(b_n, t_n)
        f_excl = f_excl.reshape(b_n, t_n)
        detected = f_alarm.sum()
        correct = (f_excl == faulty[:, None]) & f_alarm
        out.append(
            IntegrityRates(
                configuration=config.name,
                k=k,
                fault=fault,
                dof=dof,
                false_alarm_configured=setup.false_alarm,
                false_alarm_rate=float(np.mean(alarm)),
                detection_rate=float(np.mean(f_alarm)),
                correct_exclusion_rate=(
                    float(correct.sum() / detected)
                    if dof >= MIN_DOF_EXCLUSION and detected
                    else math.nan
                ),
            )
        )
    return out


# -- recovery ------------------------------------------------------------------------


@dataclass(frozen=True)
class Recovery:
    """How long the filter takes to come back after an event.

    Paired with the same draws without the event (common random numbers):
    the excess error is the draw-RMS of the distance between the two runs'
    positions; the filter is back once it stays below 10% of its steady
    error (the event-free run's draw-RMS 3D error over the window).
    """

    configuration: str
    event: str
    at_s: float
    steady_m: float
    peak_excess_m: float
    recovered_after_s: float  # from the event's end; NaN: not within the run

    def to_dict(self) -> dict[str, float | str]:
        return asdict(self)


#: Back when the excess error stays below this fraction of the steady error.
RECOVERED_FRACTION = 0.1


def _recovered_after(t: F64, excess: F64, limit: float, end_s: float) -> float:
    """Seconds after ``end_s`` from which ``excess`` stays below ``limit``."""
    bad = (t >= end_s) & (excess > limit)
    if not np.any(bad):
        return 0.0
    i = int(np.nonzero(bad)[0][-1])
    if i == len(t) - 1:
        return math.nan
    return float(t[i + 1]) - end_s


def recovery(
    truth: FlightTruth, config: NavConfig, setup: Setup, k: float, event: str, at_s: float
) -> Recovery:
    """The filter through a 1 us clock step (``clock_step``) or a 10 s outage (``outage``)."""
    t = truth.t_s
    n = truth.position.shape[1] - 1
    present = None
    end_s = at_s
    clean_draws = draw(truth, setup, k, "white")
    hit = setup
    if event == "clock_step":
        hit = replace(setup, clock_faults=(ClockStep(start_s=at_s, step_s=1e-6),))
    elif event == "outage":
        end_s = at_s + 10.0
        present = np.ones((len(t), n), dtype=bool)
        present[(t >= at_s) & (t < end_s), 0] = False
    else:
        raise ValueError(f"event: expected clock_step or outage, got {event!r}")
    clean = estimate(clean_draws, config, setup)
    hit_draws = draw(truth, hit, k, "white") if hit is not setup else clean_draws
    ev = estimate(hit_draws, config, hit, present)
    err = np.linalg.norm(clean.position - truth.position[None, :, 0], axis=-1)
    steady = float(np.sqrt(np.mean(err[:, t >= at_s - 30.0] ** 2)))
    excess = np.sqrt(np.mean(np.sum((ev.position - clean.position) ** 2, axis=-1), axis=0))
    after = t >= at_s
    return Recovery(
        configuration=config.name,
        event=event,
        at_s=at_s,
        steady_m=steady,
        peak_excess_m=float(np.max(excess[after])),
        recovered_after_s=_recovered_after(t, excess, RECOVERED_FRACTION * steady, end_s),
    )
