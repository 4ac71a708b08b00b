"""The height-aided fix (wls_baro): exact where the data are, at its bound where it is small."""

from __future__ import annotations

import dataclasses

import numpy as np
import pymap3d
import pytest

from emulator import FormationFlight, Scenario, load_scenario
from emulator.devices.baro import Barometer
from emulator.devices.config import BaroConfig, ClockConfig
from emulator.fix.snapshot.bounds import Configuration, enu_sigma
from emulator.fix.snapshot.height import height_aided
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.truth.geodesy import enu_rotation
from protocol.dialect import Dialect
from tests.helpers import fly

CENTRED = DEFAULT_SCENARIO.with_name("leader-centred.toml")


def table1(path: object = None) -> tuple[np.ndarray, np.ndarray]:
    sc = load_scenario(path)  # type: ignore[arg-type]
    return sc.leader.start_ecef_m, np.array([m.start_ecef_m for m in sc.members])


@pytest.mark.parametrize("path", [None, CENTRED], ids=["paper", "leader-centred"])
def test_exact_data_give_the_exact_fix(path: object) -> None:
    leader, members = table1(path)
    height = pymap3d.ecef2geodetic(*leader)[2]
    rho = np.linalg.norm(members - leader, axis=1) + 749.48
    start = np.append(leader + np.array([40.0, -25.0, 60.0]), 700.0)
    fix = height_aided(members, rho, height, sigma_range_m=0.01, sigma_height_m=1.0, start=start)
    assert bool(fix.converged)
    assert np.linalg.norm(fix.position - leader) <= 1e-6
    assert abs(float(fix.bias) - 749.48) <= 1e-6


def test_monte_carlo_reaches_the_bound_with_the_leader_inside() -> None:
    leader, members = table1(CENTRED)
    rng = np.random.default_rng(8)
    n, k = 4000, 0.5
    height = pymap3d.ecef2geodetic(*leader)[2] + rng.standard_normal(n)
    rho = np.linalg.norm(members - leader, axis=1) + 700.0 + k * rng.standard_normal((n, 4))
    start = np.broadcast_to(np.append(leader + 20.0, 650.0), (n, 4))
    fix = height_aided(
        np.broadcast_to(members, (n, 4, 3)), rho, height,
        sigma_range_m=k, sigma_height_m=1.0, start=start,
    )  # fmt: skip
    assert fix.converged.all()
    rot = enu_rotation(leader)
    rms = np.sqrt(np.mean(((fix.position - leader) @ rot.T) ** 2, axis=0))
    bound = enu_sigma(members, leader, Configuration("one_way", 1.0), k)
    assert rms == pytest.approx(bound, rel=0.1)  # every axis within 10% of its bound
    # and its covariance is that bound
    cov_enu = rot @ fix.covariance[0, :3, :3] @ rot.T
    assert np.sqrt(np.diag(cov_enu)) == pytest.approx(bound, rel=1e-3)


def test_baro_model() -> None:
    quiet = Barometer(BaroConfig(sigma_m=1e-9), 1, (0.0, 10.0), 0.1)
    assert quiet.read(3, 0.3, 1850.0) == pytest.approx(1850.0, abs=1e-6)
    biased = Barometer(BaroConfig(sigma_m=1e-9, bias_m=2.5), 1, (0.0, 10.0), 0.1)
    assert biased.read(3, 0.3, 1850.0) == pytest.approx(1852.5, abs=1e-6)
    noisy = Barometer(BaroConfig(sigma_m=0.5), 1, (0.0, 1000.0), 0.1)
    draws = np.array([noisy.read(f, f * 0.1, 0.0) for f in range(5000)])
    assert draws.std() == pytest.approx(0.5, rel=0.05) and abs(draws.mean()) < 0.03
    walk = Barometer(BaroConfig(sigma_m=1e-9, walk_m_per_sqrt_s=0.1), 2, (0.0, 100.0), 0.1)
    assert walk.read(0, 0.0, 0.0) == pytest.approx(0.0, abs=1e-6)  # the walk starts at 0
    assert walk.read(999, 99.9, 0.0) != walk.read(0, 0.0, 0.0)


@pytest.mark.slow
@pytest.mark.parametrize(("k", "model"), [(0.0, "fixed"), (0.5, "white")])
def test_the_leader_inside_with_a_baro_flies_at_its_bound(
    dialect: Dialect, k: float, model: str
) -> None:
    scenario: Scenario = dataclasses.replace(load_scenario(CENTRED), leader_clock=ClockConfig())
    centred = FormationFlight(scenario)
    run = fly(
        scenario, centred, dialect, start=100.0, duration=30.0, k=k, model=model,
        method="wls_baro",
    )  # fmt: skip
    assert len(run.rows) == 300 and all(r.available for r in run.rows)
    err = np.array([(r.err_e_m, r.err_n_m, r.err_u_m) for r in run.rows])
    rms = np.sqrt(np.mean(err**2, axis=0))
    truth = centred.states(np.array([r.t_s for r in run.rows]))
    if k == 0.0:
        assert np.hypot(rms[0], rms[1]) < 0.01  # exact ranges: the horizontal is exact
    else:
        bound = enu_sigma(
            truth.position[:, 1:], truth.position[:, 0], Configuration("one_way", 1.0), k
        )
        expected = np.sqrt(np.mean(bound**2, axis=0))
        assert rms[:2] == pytest.approx(expected[:2], rel=0.1)
        # the fix states its own covariance, and the errors keep to it
        sigma_h = np.array([r.sigma_h_m for r in run.rows])
        assert np.median(sigma_h) == pytest.approx(np.hypot(*expected[:2]), rel=0.02)
        assert np.mean(np.hypot(err[:, 0], err[:, 1]) <= 3 * sigma_h) >= 0.97
    assert rms[2] == pytest.approx(1.0, rel=0.15)  # the height is the baro's, 1 m
