"""emulator/models/inertial.py: the one inertial model, against the forms each reader used
before it (the EKF's bias states, the cooperative filters' step, the device's draws)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.models.inertial import MODELLED, VELOCITY_FLOOR_MPS, InertialConfig
from emulator.truth.config import ConfigError
from emulator.truth.elementary import exp, exp_f


def test_its_parameters_are_checked_by_name() -> None:
    with pytest.raises(ConfigError, match="bias_tau_s"):
        InertialConfig(bias_tau_s=0.0)
    with pytest.raises(ConfigError, match="velocity_sigma_mps"):
        InertialConfig(velocity_sigma_mps=-1.0)


def test_the_default_is_exact_and_an_estimator_floors_it() -> None:
    assert InertialConfig().exact and not MODELLED.exact
    assert InertialConfig().floored().velocity_sigma_mps == VELOCITY_FLOOR_MPS
    assert MODELLED.floored() == MODELLED


def test_the_gauss_markov_step_is_the_ekfs_and_the_filters_to_the_bit() -> None:
    m = MODELLED
    dt = np.array([0.1, 0.0237, 1.0])
    # the EKF's old inline form, vectorised over its filters' steps
    decay = exp(-dt / m.bias_tau_s)
    sb = m.bias_sigma_mps
    np.testing.assert_array_equal(m.decay(dt), decay)
    np.testing.assert_array_equal(m.bias_drive_var(dt), sb * sb * (1.0 - decay**2))
    # the cooperative filters' old scalar form (MotionModel)
    a = exp_f(-0.1 / m.bias_tau_s)
    assert m.decay(0.1) == a
    assert m.bias_drive_var(0.1) == m.bias_sigma_mps**2 * (1.0 - a * a)
    assert m.displacement_var(0.1) == (m.velocity_sigma_mps * 0.1) ** 2


def test_the_transition_is_the_pair_p_u_per_axis() -> None:
    f, q = MODELLED.transition(0.1)
    a = MODELLED.decay(0.1)
    for k in range(3):
        assert f[k, k] == 1.0 and f[k, 3 + k] == -0.1 and f[3 + k, 3 + k] == a
        assert q[k, k] == MODELLED.displacement_var(0.1)
        assert q[3 + k, 3 + k] == MODELLED.bias_drive_var(0.1)
    assert np.count_nonzero(f) == 9 and np.count_nonzero(q) == 6


def test_the_drawn_bias_has_its_sigma_and_correlation() -> None:
    model = InertialConfig(bias_sigma_mps=0.02, bias_tau_s=30.0)
    x = model.draw_bias(np.random.default_rng(0), (4000, 400), 0.1)
    assert x.std() == pytest.approx(0.02, rel=0.03)
    r = np.mean(x[:, 0] * x[:, 300]) / np.mean(x[:, 0] ** 2)  # 30 s: one correlation time
    assert r == pytest.approx(math.exp(-1.0), abs=0.05)


def test_an_exact_model_draws_zeros_but_uses_its_stream_all_the_same() -> None:
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert not InertialConfig().draw_bias(a, (3, 10), 0.1).any()
    MODELLED.draw_bias(b, (3, 10), 0.1)
    assert a.standard_normal() == b.standard_normal()
