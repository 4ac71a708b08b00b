"""emulator/coop/dead_reckoning.py: a member's GNSS pass-through and dead reckoning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.coop.dead_reckoning import DeadReckoning
from emulator.coop.network import MemberEstimator, MemberStep
from emulator.models.inertial import InertialConfig

FIX = np.array([4e6, 1e6, 4.7e6])


def old_variance(k: float, ins: InertialConfig, dt: float, steps: int) -> float:
    """The per-axis recursion the member's navigator used before (devices/gnss.py): the
    old figure the shared prediction must give."""
    a = math.exp(-dt / ins.bias_tau_s)
    q_p, q_u = (ins.velocity_sigma_mps * dt) ** 2, ins.bias_sigma_mps**2 * (1.0 - a * a)
    pm = np.array([[k * k, 0.0], [0.0, ins.bias_sigma_mps**2]])
    for _ in range(steps):
        pp = pm[0, 0] + 2.0 * dt * pm[0, 1] + dt * dt * pm[1, 1] + q_p
        pu = a * (pm[0, 1] + dt * pm[1, 1])
        uu = a * a * pm[1, 1] + q_u
        pm = np.array([[pp, pu], [pu, uu]])
    return float(pm[0, 0])


def test_it_is_a_member_estimator_that_sends_no_cooperative_fix() -> None:
    dr = DeadReckoning(InertialConfig(), FIX, 0.5)
    assert isinstance(dr, MemberEstimator) and not dr.cooperative
    assert dr.needs_motion(True) and not dr.needs_motion(False)


def test_with_gnss_it_reports_the_fix_and_the_receivers_sigma() -> None:
    dr = DeadReckoning(InertialConfig(velocity_sigma_mps=0.1), FIX, 0.5)
    pos, cov = dr.step(MemberStep(0.1, np.full(3, np.nan), FIX + 1.0, 0.5, math.nan, 1.0))
    np.testing.assert_array_equal(pos, FIX + 1.0)
    np.testing.assert_array_equal(cov, 0.25 * np.eye(3))


def test_an_exact_inertial_unit_keeps_the_last_fix_and_its_covariance() -> None:
    dr = DeadReckoning(InertialConfig(), FIX, 0.5)
    dr.step(MemberStep(0.1, np.zeros(3), FIX, 0.5, math.nan, 1.0))
    for _ in range(7):
        pos, cov = dr.step(MemberStep(0.1, np.zeros(3), None, 0.5, math.nan, 1.0))
        np.testing.assert_allclose(pos, FIX, atol=1e-9)
        np.testing.assert_allclose(cov, 0.25 * np.eye(3), rtol=1e-12)


def test_denied_it_adds_the_displacements_to_the_last_fix() -> None:
    dr = DeadReckoning(InertialConfig(velocity_sigma_mps=0.1), FIX, 0.5)
    dr.step(MemberStep(0.1, np.zeros(3), FIX, 0.5, math.nan, 1.0))
    step = np.array([8.61, -0.5, 0.25])
    for _ in range(10):
        pos, _ = dr.step(MemberStep(0.1, step, None, 0.5, math.nan, 1.0))
    np.testing.assert_allclose(pos, FIX + 10 * step, atol=1e-8)


def test_dead_reckoning_variance_is_the_inertial_models() -> None:
    # white velocity noise alone: after n frames the variance is k^2 + n (sigma_v dt)^2
    dr = DeadReckoning(InertialConfig(velocity_sigma_mps=0.1), FIX, 0.5)
    dr.step(MemberStep(0.1, np.zeros(3), FIX, 0.5, math.nan, 1.0))
    for _ in range(100):
        _, cov = dr.step(MemberStep(0.1, np.zeros(3), None, 0.5, math.nan, 1.0))
    assert math.sqrt(cov[0, 0]) == pytest.approx(math.sqrt(0.25 + 100 * 0.01**2), rel=1e-12)


@pytest.mark.parametrize("steps", [1, 10, 600])
def test_with_a_bias_it_gives_the_old_recursions_figures(steps: int) -> None:
    ins = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)
    dr = DeadReckoning(ins, FIX, 0.5)
    dr.step(MemberStep(0.1, np.zeros(3), FIX, 0.5, math.nan, 1.0))
    for _ in range(steps):
        _, cov = dr.step(MemberStep(0.1, np.zeros(3), None, 0.5, math.nan, 1.0))
    want = old_variance(0.5, ins, 0.1, steps)
    np.testing.assert_allclose(np.diag(cov), want, rtol=1e-12)
    assert cov[0, 1] == cov[0, 2] == cov[1, 2] == 0.0
