"""Clocks: a deterministic part, a two-state oscillator, injected faults.

local - true = offset + drift t + x(t) + faults(t) + noise, where x(t) is the
phase of a two-state (phase, frequency) oscillator driven by white frequency
noise and random-walk frequency noise with Allan parameters h0 and h-2:
q1 = h0 / 2, q2 = 2 pi^2 h-2, and over a step dt the process noise
covariance [[q1 dt + q2 dt^3 / 3, q2 dt^2 / 2], [q2 dt^2 / 2, q2 dt]]
(Brown & Hwang, Introduction to Random Signals and Applied Kalman
Filtering, sec. 9.3). The process is drawn once a frame from the seed and
interpolated linearly in between.

Faults add: offset steps, frequency offsets in ppm over a window, frequency
ramps (ppm/s), and frequency changes made at runtime (SIM_CLK_PPM,
SIM_CLK_STEP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from emulator.devices.config import ClockConfig
from emulator.devices.fault_plan import ClockPpm, ClockRamp, ClockStep, Fault, MemberClock
from emulator.devices.streams import Salt, clock_rng
from protocol.timebase import Instant
from protocol.units import C_MPS

__all__ = ["ClockModel"]

_STEP_S = 0.1  # oscillator table step


@dataclass
class ClockModel:
    """One UAV's clock. ``faults`` are the scenario's faults acting on it."""

    config: ClockConfig
    seed: int = 0
    faults: tuple[Fault, ...] = ()
    span_s: tuple[float, float] = (0.0, 0.0)
    _runtime: list[tuple[float, float, float]] = field(default_factory=list)  # (t, ppm, step_s)
    _rng: np.random.Generator = field(init=False, repr=False)
    #: the oscillator's phase (s) every _STEP_S over the span, as Python floats (read one
    #: at a time)
    _phase: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = clock_rng(self.seed, Salt.CLOCK_READING)
        h0, hm2 = self.config.allan
        t0, t1 = self.span_s
        n = max(2, math.ceil((t1 - t0) / _STEP_S) + 2)
        self._phase = [0.0] * n
        if h0 > 0.0 or hm2 > 0.0:
            q1, q2, dt = h0 / 2.0, 2.0 * math.pi * math.pi * hm2, _STEP_S
            # the 2x2 Cholesky factor of the step's covariance, written out (no LAPACK)
            c00 = q1 * dt + q2 * dt * dt * dt / 3.0 + 1e-60
            c10 = q2 * dt * dt / 2.0
            l00 = math.sqrt(c00)
            l10 = c10 / l00
            l11 = math.sqrt(max(q2 * dt + 1e-60 - l10 * l10, 0.0))
            z = clock_rng(self.seed, Salt.CLOCK_OSCILLATOR).standard_normal((n - 1, 2))
            w = np.stack([z[:, 0] * l00, z[:, 0] * l10 + z[:, 1] * l11], axis=-1).tolist()
            # the random walk in Python floats: numpy's scalar steps, the same IEEE bits
            freq, phase = [0.0] * n, self._phase
            for k in range(1, n):
                freq[k] = freq[k - 1] + w[k - 1][1]
                phase[k] = phase[k - 1] + freq[k - 1] * dt + w[k - 1][0]

    def _oscillator(self, t_s: float) -> float:
        u = (t_s - self.span_s[0]) / _STEP_S
        phase = self._phase
        k = min(max(math.floor(u), 0), len(phase) - 2)
        a = u - k
        return (1.0 - a) * phase[k] + a * phase[k + 1]

    def _faults(self, t_s: float) -> float:
        x = 0.0
        for f in self.faults:
            if t_s < f.start_s:
                continue
            held = min(t_s, f.end_s) - f.start_s
            if isinstance(f, ClockStep):
                x += f.step_s
            elif isinstance(f, ClockPpm | MemberClock):
                x += f.ppm * 1e-6 * held
                if isinstance(f, MemberClock) and f.step_s is not None:
                    x += f.step_s
            elif isinstance(f, ClockRamp):
                x += 0.5 * f.ppm_per_s * 1e-6 * held**2
        for i, (t_c, ppm, step) in enumerate(self._runtime):
            if t_s < t_c:
                continue
            t_next = self._runtime[i + 1][0] if i + 1 < len(self._runtime) else math.inf
            x += ppm * 1e-6 * (min(t_s, t_next) - t_c) + step
        return x

    def offset_s(self, true_s: float) -> float:
        """local - true at true time ``true_s`` (no reading noise), s."""
        c = self.config
        return c.offset_s + c.drift * true_s + self._oscillator(true_s) + self._faults(true_s)

    def read(self, true: Instant) -> Instant:
        """The clock's reading at the true instant ``true``."""
        noise = (
            self.config.noise_s * float(self._rng.standard_normal()) if self.config.noise_s else 0.0
        )
        return true.plus(self.offset_s(true.seconds) + noise)

    def true_of(self, local: Instant) -> Instant:
        """The true instant at which the clock reads ``local`` (noise-free)."""
        t = local.seconds - self.offset_s(local.seconds)
        t = local.seconds - self.offset_s(t)
        return local.plus(-self.offset_s(t))

    def bias_m(self, true_s: float) -> float:
        return C_MPS * self.offset_s(true_s)

    @property
    def ideal(self) -> bool:
        c = self.config
        return (
            c.offset_s == 0.0
            and c.drift == 0.0
            and c.noise_s == 0.0
            and c.allan == (0.0, 0.0)
            and not self.faults
            and not self._runtime
        )

    # -- runtime (SIM_CLK_PPM, SIM_CLK_STEP) --------------------------------------

    @property
    def runtime_ppm(self) -> float:
        return self._runtime[-1][1] if self._runtime else 0.0

    @property
    def runtime_step_s(self) -> float:
        return sum(step for _, _, step in self._runtime)

    def set_ppm(self, t_s: float, ppm: float) -> None:
        """From sim time ``t_s`` on, the clock runs ``ppm`` fast (runtime fault)."""
        self._runtime.append((t_s, ppm, 0.0))

    def step(self, t_s: float, step_s: float) -> None:
        """At sim time ``t_s`` the clock jumps by ``step_s`` (runtime fault)."""
        self._runtime.append((t_s, self.runtime_ppm, step_s))
