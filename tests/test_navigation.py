"""The navigation study and the flight software's EKF: against the bound, flown in memory."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.cli import main
from emulator.devices.config import ClockConfig, RangingConfig, SensorsConfig
from emulator.fix.config import FixConfig
from emulator.models.inertial import InertialConfig
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.study import navigation as nav
from emulator.study import navigation_checks as checks
from emulator.study import navigation_report as report
from emulator.study import navigation_score as score_mod
from emulator.truth.trajectory import FlightTruth
from protocol.dialect import Dialect
from protocol.ranging import RangingMode
from tests.helpers import fly


def piece(flight: FormationFlight, t0: float, seconds: float, rate: float) -> FlightTruth:
    t = flight.times(rate)
    return flight.states(t[(t >= t0) & (t < t0 + seconds)])


def by_name(name: str) -> nav.NavConfig:
    return next(c for c in nav.CONFIGURATIONS if c.name == name)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "formation"),
    [("two-way + baro", "paper"), ("leader-centred one-way + baro", "leader-centred")],
)
def test_snapshot_estimators_reach_their_bound(
    flight: FormationFlight, name: str, formation: str
) -> None:
    """Monte Carlo, k 0.5 white, 40 seeds x 120 epochs: horizontal RMS within 10% of the CRLB."""
    fl = flight
    if formation == "leader-centred":
        fl = FormationFlight(load_scenario(DEFAULT_SCENARIO.parent / "leader-centred.toml"))
    truth = piece(fl, 0.0, 1125.0, 120 / 1125)
    setup = nav.Setup(seeds=40)
    d = nav.draw(truth, setup, 0.5, "white")
    config = by_name(name)
    row = score_mod.score(d, config, setup, nav.estimate(d, config, setup), "white")
    assert row.rms_over_bound == pytest.approx(1.0, abs=0.1)
    assert row.sigma_h_m == pytest.approx(row.bound_h_m, rel=0.05)  # its covariance is the bound


def test_exact_data_snapshots_are_exact(flight: FormationFlight) -> None:
    """k 0 and an exact baro: every snapshot with a baro lands on the truth (<= 1e-6 m)."""
    truth = piece(flight, 0.0, 1125.0, 0.05)
    setup = nav.Setup(seeds=1)
    d = nav.draw(truth, setup, 0.0, "white")
    d = dataclasses.replace(d, baro_m=truth.geodetic[None, :, 0, 2].copy())
    for name in ("one-way + baro", "two-way + baro"):
        est = nav.estimate(d, by_name(name), setup)
        err = np.abs(est.position - truth.position[None, :, 0])
        assert float(err.max()) <= 1e-6, name


@pytest.mark.slow
def test_one_way_on_the_paper_formation_stays_far_from_usable(flight: FormationFlight) -> None:
    """The reason for the study: one-way + baro on the paper's formation has a bound of
    ~35 m (Table 1's geometry), and its error is of that scale."""
    truth = piece(flight, 0.0, 1125.0, 0.1)
    setup = nav.Setup(seeds=20)
    d = nav.draw(truth, setup, 0.5, "white")
    row = score_mod.score(
        d,
        by_name("one-way + baro"),
        setup,
        nav.estimate(d, by_name("one-way + baro"), setup),
        "white",
    )
    assert row.bound_h_m > 10.0
    assert row.rms_h_m > 10.0
    assert math.isnan(row.rms_over_bound)  # never under the 10 m limit: no ratio claimed


@pytest.mark.slow
def test_recovery_after_an_outage(flight: FormationFlight) -> None:
    truth = piece(flight, 500.0, 100.0, 10.0)
    rec = checks.recovery(
        truth, by_name("EKF two-way + baro + inertial"), nav.Setup(seeds=8), 0.5, "outage", 560.0
    )
    assert rec.peak_excess_m > 0.0  # the outage does move the fix
    assert rec.recovered_after_s < 10.0
    with pytest.raises(ValueError, match="event"):
        checks.recovery(
            truth, by_name("EKF two-way + baro + inertial"), nav.Setup(seeds=1), 0.5, "storm", 560.0
        )


def test_targets_report_what_misses() -> None:
    row = score_mod.NavRow(
        "two-way + baro", 0.5, "white", 20, 100, 0.9, 1.0, 2.0, 0.45, 0.5, 0.8, 0.5, 1.2, 1.0,
        0.5, 3.0, 0.95,
    )  # fmt: skip
    [t_bound, t_best] = report.targets([row], [], [])
    assert not t_bound.met and "1.200" in t_bound.measured
    assert t_best.met is False  # 3D mean 0.9 > 0.87


def test_gauss_markov_has_its_sigma_and_correlation() -> None:
    model = InertialConfig(bias_sigma_mps=0.02, bias_tau_s=30.0)
    x = model.draw_bias(np.random.default_rng(0), (4000, 400), 0.1)
    assert x.std() == pytest.approx(0.02, rel=0.03)
    lag = 300  # 30 s: one correlation time
    r = np.mean(x[:, 0] * x[:, lag]) / np.mean(x[:, 0] ** 2)
    assert r == pytest.approx(math.exp(-1.0), abs=0.05)


@pytest.mark.slow
def test_cli_navigation_study(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "nav.json"
    code = main(
        ["sweep", "--navigation", "--k", "0.5", "--draws", "2", "--rate", "0.2",
         "--model", "white", "--json", str(out), "--plots", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    doc = json.loads(out.read_text())
    assert {r["configuration"] for r in doc["rows"]} == {c.name for c in nav.CONFIGURATIONS}
    assert doc["command"].startswith("tsitl sweep --navigation")
    assert doc["targets"] and (tmp_path / "configurations.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "MISSED" in printed or "met" in printed
    assert main(["sweep", "--navigation", "--k", "0.5", "--method", "wls", "--json", str(out)]) == 2
    assert "--method" in capsys.readouterr().err


# -- the flight software's filter, flown in memory ------------------------------------

INERTIAL = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)


def configured(paper: Scenario, mode: str, method: str) -> Scenario:
    return dataclasses.replace(
        paper, leader_clock=ClockConfig(), ranging=RangingConfig(RangingMode(mode)),
        fix=FixConfig(method=method), sensors=SensorsConfig(inertial=INERTIAL),
    )  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["one_way", "two_way"])
def test_flown_ekf_reports_its_covariance_and_tracks(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, mode: str
) -> None:
    """Leader-centred one-way or paper two-way, k 0.5 white, 20 s: the filter beats the
    snapshot bound (0.5 m horizontal) and its reported sigma_h holds its error."""
    sc = configured(paper, mode, "ekf")
    fl = flight
    if mode == "one_way":
        lc = load_scenario(DEFAULT_SCENARIO.parent / "leader-centred.toml")
        sc = dataclasses.replace(sc, members=lc.members)
        fl = FormationFlight(sc)
    run = fly(sc, fl, dialect, start=100.0, duration=20.0, k=0.5, model="white", method="ekf")
    ok = [r for r in run.rows if r.available]
    assert len(ok) >= 199
    late = ok[len(ok) // 2 :]
    h = np.hypot([r.err_e_m for r in late], [r.err_n_m for r in late])
    assert np.sqrt(np.mean(h**2)) < 0.3
    sigma = np.array([r.sigma_h_m for r in late])
    assert np.all(np.isfinite(sigma)) and np.all(sigma < 0.3)
    assert np.mean(h <= 3.0 * sigma) > 0.95  # sigma_h is the horizontal one, sqrt(e^2 + n^2)


@pytest.mark.slow
def test_the_study_measures_the_flown_wls_baro(flight: FormationFlight, tmp_path: Path) -> None:
    """One-way + baro at k 0.5 white over the flight's first 10 s: the study's horizontal
    RMS is the flown leader's within Monte Carlo spread (they were two copies that
    disagreed: the study said 35 m while the flown one lost 98% of its fixes)."""
    from emulator.modes.simulate import simulate
    from emulator.runtime.run.options import SimulateOptions
    from ground.core.store import FixStore

    path = tmp_path / "wb.toml"
    path.write_text(
        f'extends = "{DEFAULT_SCENARIO}"\nname = "wb"\n[navigation]\nk = 0.5\n'
        'model = "white"\n[fix]\nmethod = "wls_baro"\n'
    )
    flown: list[float] = []
    for seed in range(1, 6):
        run = tmp_path / f"r{seed}"
        simulate(SimulateOptions(scenario=path, seed=seed, duration_s=10.0, run_dir=run),
                 plots=False)  # fmt: skip
        store = FixStore(run / "metrics.sqlite")
        flown += [math.hypot(r.err_e_m, r.err_n_m) for r in store.all() if r.available]
        store.close()
    truth = piece(flight, 0.0, 10.0, 10.0)
    setup = nav.Setup(seeds=20)
    d = nav.draw(truth, setup, 0.5, "white")
    config = by_name("one-way + baro")
    assert config.method == "wls_baro"
    row = score_mod.score(d, config, setup, nav.estimate(d, config, setup), "white")
    flown_rms = float(np.sqrt(np.mean(np.square(flown))))
    assert len(flown) >= 0.9 * 500
    assert flown_rms == pytest.approx(row.rms_h_m, rel=0.2)
