"""Clocks: offset and drift, faults, runtime changes, and the inverse reading."""

from __future__ import annotations

import pytest

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.fault_plan import ClockPpm, ClockStep
from protocol.timebase import Instant
from protocol.units import C_MPS


def test_offset_and_drift_in_metres_of_bias() -> None:
    clock = ClockModel(ClockConfig(offset_s=2.5e-6, drift=1e-11))
    assert clock.bias_m(0.0) == pytest.approx(C_MPS * 2.5e-6)
    assert clock.bias_m(100.0) - clock.bias_m(0.0) == pytest.approx(C_MPS * 1e-9, rel=1e-9)
    assert not clock.ideal and ClockModel(ClockConfig()).ideal


def test_true_of_inverts_read() -> None:
    clock = ClockModel(ClockConfig(offset_s=1e-3, drift=5e-6), span_s=(0.0, 20.0))
    t = Instant.from_seconds(12.345)
    assert clock.true_of(clock.read(t)).minus(t) == pytest.approx(0.0, abs=1e-15)


def test_fault_windows_step_and_ppm() -> None:
    faults = (
        ClockStep(start_s=10.0, step_s=1e-6),
        ClockPpm(start_s=20.0, end_s=30.0, ppm=1.0),
    )
    clock = ClockModel(ClockConfig(), faults=faults)
    assert clock.offset_s(9.99) == 0.0
    assert clock.offset_s(10.0) == pytest.approx(1e-6)
    assert clock.offset_s(25.0) == pytest.approx(1e-6 + 5e-6)
    assert clock.offset_s(40.0) == pytest.approx(1e-6 + 10e-6)  # the ppm window ended


def test_runtime_ppm_and_step_read_back() -> None:
    clock = ClockModel(ClockConfig())
    clock.set_ppm(10.0, 2.0)
    clock.step(20.0, 3e-6)
    assert clock.runtime_ppm == 2.0 and clock.runtime_step_s == pytest.approx(3e-6)
    assert clock.offset_s(30.0) == pytest.approx(2e-6 * 20.0 + 3e-6)


def test_same_seed_same_oscillator() -> None:
    cfg = ClockConfig(oscillator="tcxo")
    a = ClockModel(cfg, seed=1, span_s=(0.0, 10.0))
    b = ClockModel(cfg, seed=1, span_s=(0.0, 10.0))
    c = ClockModel(cfg, seed=2, span_s=(0.0, 10.0))
    assert a.offset_s(7.3) == b.offset_s(7.3) != c.offset_s(7.3)
