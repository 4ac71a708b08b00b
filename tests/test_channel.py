"""The radio channel: idle without faults, seeded draws, loss windows by member."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.devices.channel import RadioChannel, fspl_db, thermal_noise_dbm
from emulator.devices.config import RadioConfig
from emulator.devices.fault_plan import ClockStep, Loss, RangeNoise
from protocol.units import C_MPS

P = np.array([3979461.0, 1418527.0, 4764761.0])


def test_free_space_and_thermal_noise_physics() -> None:
    # Friis at 2.4 GHz and 1 km: 100.05 dB; kTB of 10 MHz at 290 K: -104 dBm
    assert float(fspl_db(1000.0, 2.4e9)) == pytest.approx(100.05, abs=0.01)
    assert thermal_noise_dbm(10e6, 0.0) == pytest.approx(-104.0, abs=0.01)


def test_idle_without_channel_faults() -> None:
    assert RadioChannel((), RadioConfig(), 0, 0.1).idle
    clock_only = (ClockStep(step_s=1e-6),)
    assert RadioChannel(clock_only, RadioConfig(), 0, 0.1).idle


def test_loss_only_in_its_window_and_on_its_members() -> None:
    loss = (Loss(start_s=1.0, end_s=2.0, probability=1.0, sysids=(3,)),)
    ch = RadioChannel(loss, RadioConfig(), 0, 0.1)
    assert ch.effect(15, 1.5, 3, P, P + 500.0, {}).lost
    assert not ch.effect(15, 1.5, 2, P, P + 500.0, {}).lost
    assert not ch.effect(25, 2.5, 3, P, P + 500.0, {}).lost


def test_range_noise_is_seeded_and_scaled() -> None:
    noise = (RangeNoise(sigma_m=3.0),)
    a = RadioChannel(noise, RadioConfig(), 7, 0.1)
    b = RadioChannel(noise, RadioConfig(), 7, 0.1)
    delays = [a.effect(f, f * 0.1, 2, P, P, {}).delay_s for f in range(2000)]
    assert delays[:5] == [b.effect(f, f * 0.1, 2, P, P, {}).delay_s for f in range(5)]
    assert np.std(delays) * C_MPS == pytest.approx(3.0, rel=0.05)
