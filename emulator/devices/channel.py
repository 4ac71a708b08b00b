"""The emulated radio channel: link budget, jamming, loss and range noise.

The physical path (a ``jammer`` fault): free-space path loss from the true
positions gives the signal and the jammer power at the leader; with thermal
noise kTB * NF that is the SINR of each member's link. The SINR sets

- the timing noise, from the Cramér-Rao bound of time of arrival for a
  signal of RMS bandwidth beta = B / sqrt(12) integrated over T:
  sigma_tau = 1 / (2 pi beta sqrt(2 SINR B T)) (Van Trees, Detection,
  Estimation and Modulation Theory I, sec. 2.4; Kay, Fundamentals of
  Statistical Signal Processing I, example 3.13), with a receiver floor
  added in quadrature;
- the packet loss, from the BPSK bit-error rate at Eb/N0 = SINR B / R_b:
  PER = 1 - (1 - Q(sqrt(2 Eb/N0)))^bits.

Simple forms users ask for: ``loss`` (independent), ``burst_loss``
(Gilbert-Elliott), ``range_noise``, ``meaconer`` (a fixed extra delay).
Every random draw is seeded by (seed, frame, sysid), so a run depends on
its seed only.

Units: dBm, dB, Hz, metres, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.config import RadioConfig
from emulator.devices.fault_plan import (
    BurstLoss,
    Fault,
    Jammer,
    Loss,
    Meaconer,
    RangeNoise,
)
from emulator.devices.streams import Salt, channel_rng
from emulator.truth.elementary import exp, log10, log10_f, pow10_f
from emulator.truth.portable import norm
from protocol.units import C_MPS, PS_PER_S

__all__ = [
    "ChannelEffect",
    "RadioChannel",
    "fspl_db",
    "link_range_sigma_m",
    "packet_error_rate",
    "thermal_noise_dbm",
    "timing_sigma_s",
]

F64 = NDArray[np.float64]

#: ln(10) / 10: dB to a natural exponent
_LN10_OVER_10 = 0.23025850929940458
#: The fault kinds that act on the channel (the others act on clocks or members).
CHANNEL_FAULTS = (Jammer, Loss, BurstLoss, RangeNoise, Meaconer)


def fspl_db(distance_m: F64 | float, frequency_hz: float) -> F64:
    """Free-space path loss, dB (Friis): 20 log10(4 pi d f / c)."""
    d = np.maximum(np.asarray(distance_m, dtype=float), 1.0)
    return np.asarray(20.0 * log10(4.0 * math.pi * d * frequency_hz / C_MPS))


def thermal_noise_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """kTB at 290 K plus the noise figure, dBm."""
    return -174.0 + 10.0 * log10_f(bandwidth_hz) + noise_figure_db


def timing_sigma_s(sinr: F64 | float, radio: RadioConfig) -> F64:
    """1-sigma time-of-arrival error, s: the CRB and the receiver floor in quadrature."""
    b = radio.bandwidth_mhz * 1e6
    beta = b / math.sqrt(12.0)
    gain = b * radio.integration_us * 1e-6
    s = np.maximum(np.asarray(sinr, dtype=float), 1e-30)
    crb = 1.0 / (2.0 * math.pi * beta * np.sqrt(2.0 * s * gain))
    return np.asarray(np.sqrt(crb**2 + (radio.timing_floor_ps / PS_PER_S) ** 2))


def link_range_sigma_m(distance_m: F64 | float, radio: RadioConfig) -> F64:
    """1-sigma range error (m) of a clean link over ``distance_m``: c times the
    timing error at the link budget's SINR (no jammer), the receiver floor included."""
    rx_dbm = radio.tx_power_dbm - fspl_db(distance_m, radio.frequency_mhz * 1e6)
    noise_dbm = thermal_noise_dbm(radio.bandwidth_mhz * 1e6, radio.noise_figure_db)
    sinr = exp((rx_dbm - noise_dbm) * _LN10_OVER_10)
    return np.asarray(C_MPS * timing_sigma_s(sinr, radio))


def packet_error_rate(sinr: F64 | float, radio: RadioConfig) -> F64:
    """BPSK packet error rate at the given SINR (linear)."""
    ebn0 = np.asarray(sinr, dtype=float) * radio.bandwidth_mhz * 1e3 / radio.bit_rate_kbps
    # erfc, expm1 and log1p are the C library's: they only set a loss probability, which a
    # uniform draw is compared with, so their last bit changes a decision about once in 1e16
    from scipy.special import erfc  # here: a quarter second of import, for jammed runs only

    ber = 0.5 * erfc(np.sqrt(np.maximum(ebn0, 0.0)))
    return np.asarray(-np.expm1(radio.packet_bits * np.log1p(-np.minimum(ber, 0.5))))


@dataclass(frozen=True)
class ChannelEffect:
    """What the channel does to one beacon: lost, or received with a timing error."""

    lost: bool
    delay_s: float
    sinr_db: float | None = None


class RadioChannel:
    """The channel from every member to the leader, frame by frame."""

    def __init__(
        self,
        faults: tuple[Fault, ...],
        radio: RadioConfig,
        seed: int,
        frame_s: float,
    ) -> None:
        self.faults = faults
        self.radio = radio
        self.seed = seed
        self.frame_s = frame_s
        self.noise_dbm = thermal_noise_dbm(radio.bandwidth_mhz * 1e6, radio.noise_figure_db)
        self._ge_state: dict[
            tuple[int, int], tuple[int, bool]
        ] = {}  # (fault, sysid) -> (frame, bad)

    @property
    def idle(self) -> bool:
        """No channel fault at all: every beacon arrives exactly."""
        return not any(isinstance(f, CHANNEL_FAULTS) for f in self.faults)

    def _rng(self, frame: int, sysid: int, salt: int) -> np.random.Generator:
        return channel_rng(self.seed, frame, sysid, salt)

    def _gilbert_elliott_bad(self, index: int, fault: BurstLoss, frame: int, sysid: int) -> bool:
        """The burst channel's state in ``frame``, stepped once a frame from its start."""
        first = math.ceil(fault.start_s / self.frame_s - 1e-9)
        key = (index, sysid)
        at, bad = self._ge_state.get(key, (first - 1, False))
        if frame < at:  # frames come in order; a replay restarts the chain
            at, bad = first - 1, False
        while at < frame:
            at += 1
            u = float(self._rng(at, sysid, Salt.CHANNEL_BURST + index).random())
            bad = u >= fault.p_bad_good if bad else u < fault.p_good_bad
        self._ge_state[key] = (at, bad)
        return bad

    def sinr_db(self, fault: Jammer, p_member: F64, p_leader: F64, p_jammer: F64) -> float:
        r = self.radio
        f_hz = r.frequency_mhz * 1e6
        signal = r.tx_power_dbm - float(fspl_db(float(norm(p_leader - p_member)), f_hz))
        in_band = min(1.0, r.bandwidth_mhz / fault.bandwidth_mhz)
        jam = fault.power_dbm + 10.0 * log10_f(in_band)
        jam -= float(fspl_db(float(norm(p_leader - p_jammer)), f_hz))
        noise_mw = pow10_f(self.noise_dbm / 10.0) + pow10_f(jam / 10.0)
        return signal - 10.0 * log10_f(noise_mw)

    def effect(
        self,
        frame: int,
        t_s: float,
        sysid: int,
        p_member: F64,
        p_leader: F64,
        jammer_position: dict[int, F64],
    ) -> ChannelEffect:
        """The channel's effect on ``sysid``'s beacon of ``frame`` at sim time ``t_s``.

        ``jammer_position`` maps the index of each active jammer fault to its
        true ECEF position now.
        """
        lost = False
        var = 0.0
        sinr_out: float | None = None
        for i, f in enumerate(self.faults):
            if not (f.active(t_s) and f.touches(sysid)):
                continue
            u = float(self._rng(frame, sysid, i).random())
            if isinstance(f, Loss):
                lost |= u < f.probability
            elif isinstance(f, BurstLoss):
                p = f.loss_bad if self._gilbert_elliott_bad(i, f, frame, sysid) else f.loss_good
                lost |= u < p
            elif isinstance(f, RangeNoise):
                var += (f.sigma_m / C_MPS) ** 2
            elif isinstance(f, Jammer) and i in jammer_position:
                sinr = self.sinr_db(f, p_member, p_leader, jammer_position[i])
                sinr_out = sinr if sinr_out is None else min(sinr_out, sinr)
                lin = pow10_f(sinr / 10.0)
                lost |= u < float(packet_error_rate(lin, self.radio))
                var += float(timing_sigma_s(lin, self.radio)) ** 2
        delay = 0.0
        if var > 0.0:
            delay = math.sqrt(var) * float(
                self._rng(frame, sysid, Salt.CHANNEL_TIMING).standard_normal()
            )
        for f in self.faults:  # a meaconer: the signal rebroadcast late, no draw
            if isinstance(f, Meaconer) and f.active(t_s) and f.touches(sysid):
                delay += f.delay_ns * 1e-9
        return ChannelEffect(lost, delay, sinr_out)
