"""Every UAV's GNSS receiver, and the ``gnss_jammer`` fault that takes it away.

A receiver's fix is the true position plus its error: ``k * N(0, 1)`` per
ECEF axis, ``fixed`` (one draw for the flight) or ``white`` (one a frame),
the paper's model of a member's navigation error (eq. (34)-(41)) and the
same random stream (emulator.devices.navigation), so a member that keeps
its GNSS reports what it always did. Its covariance is ``k^2 I``.

A ``gnss_jammer`` denies the fix to every UAV within its reach, during its
window. The reach is a radius, or a link budget: the jammer's EIRP
``power_dbm`` in the L1 band less the free-space loss to the UAV (Friis, the
radio channel's :func:`~emulator.devices.channel.fspl_db`) against the
weakest GPS L1 C/A signal a receiver is specified for, -128.5 dBm
(IS-GPS-200, table 3-Va); above ``js_limit_db`` of jamming-to-signal ratio
the receiver loses code tracking (Kaplan & Hegarty, Understanding GPS/GNSS,
3rd ed., sec. 9.2: about 40 dB for C/A code tracking with a narrow loop).

Without GNSS a member reports its own navigation solution (:class:`Navigator`):
dead reckoning from its last GNSS fix with its inertial unit, the same model
as the leader's (``[sensors.inertial]``: a velocity bias, first-order
Gauss-Markov, and white noise; emulator.devices.inertial), and the
covariance of that solution, which grows with the time since the fix. It
never reports truth: its error is the last fix's plus the inertial drift.

Units: metres, seconds, dBm, dB; positions (..., 3) ECEF m.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.channel import fspl_db
from emulator.devices.config import InertialConfig
from emulator.devices.fault_plan import Fault, GnssJammer
from emulator.devices.inertial import gauss_markov
from emulator.devices.navigation import ErrorModel, MemberNavigation
from emulator.devices.streams import member_inertial_rng
from emulator.truth.elementary import exp_f
from emulator.truth.portable import norm

__all__ = [
    "GNSS_L1_HZ",
    "GNSS_SIGNAL_DBM",
    "GnssReceiver",
    "Navigator",
    "Report",
    "denied",
    "gnss_jammers",
    "jamming_to_signal_db",
]

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]

#: GPS L1, Hz
GNSS_L1_HZ = 1575.42e6
#: the minimum received power of the GPS L1 C/A signal, dBm (IS-GPS-200)
GNSS_SIGNAL_DBM = -128.5


def jamming_to_signal_db(power_dbm: float, distance_m: F64 | float) -> F64:
    """J/S (dB) at ``distance_m`` from a jammer of EIRP ``power_dbm`` in the L1 band."""
    return np.asarray(power_dbm - fspl_db(distance_m, GNSS_L1_HZ) - GNSS_SIGNAL_DBM)


def gnss_jammers(faults: Sequence[Fault]) -> tuple[GnssJammer, ...]:
    """The scenario's GNSS jammers, in order."""
    return tuple(f for f in faults if isinstance(f, GnssJammer))


def denied(jammers: Sequence[GnssJammer], sysids: Sequence[int], t_s: F64, position: F64) -> B8:
    """Which UAVs have no GNSS: (T, n) for times ``t_s`` (T,) s and true positions
    ``position`` (T, n, 3) of the UAVs ``sysids`` (a carried jammer flies with its
    carrier, one of them)."""
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(position, dtype=float)
    out = np.zeros(p.shape[:2], dtype=bool)
    ids = list(sysids)
    for f in jammers:
        on = (t >= f.start_s) & (t < f.end_s)
        if not on.any():
            continue
        if f.position_ecef_km is not None:
            where = np.broadcast_to(np.asarray(f.position_ecef_km) * 1e3, (len(t), 3))
        else:
            where = p[:, ids.index(int(f.carrier_sysid or 0))]
        d = norm(p - where[:, None, :])
        if f.radius_m is not None:
            reach = d <= f.radius_m
        else:
            reach = jamming_to_signal_db(float(f.power_dbm or 0.0), d) > f.js_limit_db
        touched = np.array([f.touches(s) for s in ids], dtype=bool)
        out |= on[:, None] & reach & touched[None, :]
    return out


class GnssReceiver:
    """One UAV's GNSS: its fix of a frame (truth + error) with its 1-sigma per axis."""

    def __init__(self, k: float, model: ErrorModel, seed: int, sysid: int) -> None:
        self._errors = MemberNavigation(k, model, seed, sysid)

    @property
    def sigma_m(self) -> float:
        """1-sigma per ECEF axis, m (k)."""
        return float(self._errors.k)

    @property
    def errors(self) -> MemberNavigation:
        return self._errors

    def fix(self, frame: int, true_ecef_m: F64) -> F64:
        """The position (3,) ECEF m it reports in ``frame`` (when not denied)."""
        return np.asarray(true_ecef_m + self._errors.error(frame))


@dataclass(frozen=True)
class Report:
    """What a member's navigation reports in one frame."""

    position: F64  # (3,) ECEF m
    denied: bool
    #: 1-sigma per axis, m (the covariance is sigma^2 I)
    sigma_m: float


class Navigator:
    """A member's reported position frame by frame: GNSS, or dead reckoning when denied.

    ``denied_mask`` (F,) says whether a GNSS jammer takes its fix in each
    frame of ``frames``; :meth:`report` is given the member's true position.
    Dead reckoning from the last fix before a denied stretch adds the
    inertial drift ``sum dt (u + sigma_v w)`` of each frame since; its
    variance per axis is the Kalman prediction of ``[p, u]`` from ``k^2`` (and
    the bias's own variance) over those frames.
    """

    def __init__(
        self,
        receiver: GnssReceiver,
        inertial: InertialConfig,
        *,
        frames: range,
        denied_mask: B8,
        frame_s: float,
        seed: int,
        sysid: int,
    ) -> None:
        self.receiver = receiver
        self.inertial = inertial
        self.frames = frames
        self.frame_s = frame_s
        self.seed = seed
        self.sysid = sysid
        self._denied = np.asarray(denied_mask, dtype=bool)
        n = len(frames)
        self._var: tuple[int, int, F64] | None = None  # (fix frame, steps, 2x2 [p, u])
        #: the last frame (index) with a GNSS fix at or before each frame (-1: none yet)
        have = np.where(self._denied, -1, np.arange(n))
        self._last_fix = np.maximum.accumulate(have) if n else have

    @functools.cached_property
    def _tables(self) -> tuple[F64, F64]:
        """The inertial velocity bias held over each frame (m/s) and the dead-reckoning
        error accumulated up to each frame from the run's start (m), (F, 3) each: drawn
        when first asked for (a member that never loses GNSS and does not cooperate
        never needs them, nor scipy's filter for the bias)."""
        n = len(self.frames)
        rng = member_inertial_rng(self.seed, self.sysid)
        c = self.inertial
        bias = gauss_markov(rng, (3, n), c.bias_sigma_mps, c.bias_tau_s, self.frame_s).T
        white = rng.standard_normal((n, 3))
        drift = np.cumsum(self.frame_s * (bias + c.velocity_sigma_mps * white), axis=0)
        return bias, drift

    @property
    def denied_mask(self) -> B8:
        return self._denied

    @property
    def bias_mps(self) -> F64:
        """The inertial velocity bias held over each frame, (F, 3) m/s."""
        return self._tables[0]

    def drift_m(self, frame: int) -> F64:
        """The inertial error (3,) accumulated up to ``frame`` since the run's start, m:
        the measured displacement between two frames is the true one plus its difference."""
        return np.asarray(self._tables[1][frame - self.frames.start])

    def _variance(self, fix_frame: int, steps: int) -> float:
        """Per-axis variance of the position ``steps`` frames after the fix at ``fix_frame``."""
        c, dt = self.inertial, self.frame_s
        a = exp_f(-dt / c.bias_tau_s)
        q_p, q_u = (c.velocity_sigma_mps * dt) ** 2, c.bias_sigma_mps**2 * (1.0 - a * a)
        if self._var is not None and self._var[0] == fix_frame and self._var[1] <= steps:
            _, done, pm = self._var
        else:
            k = self.receiver.sigma_m
            done, pm = 0, np.array([[k * k, 0.0], [0.0, c.bias_sigma_mps**2]])
        for _ in range(steps - done):
            pp = pm[0, 0] + 2.0 * dt * pm[0, 1] + dt * dt * pm[1, 1] + q_p
            pu = a * (pm[0, 1] + dt * pm[1, 1])
            uu = a * a * pm[1, 1] + q_u
            pm = np.array([[pp, pu], [pu, uu]])
        self._var = (fix_frame, steps, pm)
        return float(pm[0, 0])

    def report(self, frame: int, true: F64) -> Report:
        """The member's position report of ``frame``, truly at ``true`` (3,) ECEF m."""
        k = frame - self.frames.start
        if not self._denied[k]:
            return Report(self.receiver.fix(frame, true), False, self.receiver.sigma_m)
        last = int(self._last_fix[k])
        # may precede the run: the fix before it (the first frame at the flight's start)
        fix_frame = max(self.frames.start + last, 0)
        fix_err = self.receiver.errors.error(fix_frame)
        drift = self._tables[1]
        drift = drift[k] - (drift[last] if last >= 0 else 0.0)
        var = self._variance(fix_frame, k - last)
        return Report(np.asarray(true + fix_err + drift), True, float(np.sqrt(var)))
