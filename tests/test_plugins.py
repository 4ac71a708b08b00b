"""Plug-in estimators (API v2): loaded from outside the package, checked, contained."""

from __future__ import annotations

import dataclasses
import logging
import textwrap
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

from emulator import FormationFlight, load_scenario
from emulator.devices.config import ClockConfig
from emulator.fix.api import EstimatorError, checked_covariance
from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.options import SimulateOptions
from protocol.dialect import Dialect
from protocol.status import FixStatus
from tests.helpers import fly

EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "examples"


def _scenario(name: str, **fix: object) -> object:
    sc = load_scenario(DEFAULT_SCENARIO.with_name(name))
    sc = dataclasses.replace(sc, leader_clock=ClockConfig())
    if fix:
        sc = dataclasses.replace(sc, fix=dataclasses.replace(sc.fix, **fix))
    return sc


def test_the_one_way_example_solves_exact_ranges(
    monkeypatch: pytest.MonkeyPatch, dialect: Dialect
) -> None:
    """docs/examples/wls_oneway.py, on exact ranges of the leader-centred formation (EDOP
    0.76, VDOP in the thousands): the ranges solved to a nanometre, the leader found
    horizontally (to the 9 cm between the two roots of this flat geometry), built with
    the scenario's [fix.options], its own covariance reported."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    opts = MappingProxyType({"iterations": 20, "tolerance_m": 1e-6})
    sc = _scenario("leader-centred.toml", options=opts)
    flight = FormationFlight(sc)  # type: ignore[arg-type]
    run = fly(sc, flight, dialect, start=100.0, duration=3.0, method="wls_oneway:WlsOneWay")  # type: ignore[arg-type]
    assert len(run.rows) == 30 and all(r.available for r in run.rows)
    assert run.leader.fsw.estimator.iterations == 20  # type: ignore[attr-defined]
    assert max(r.residual_m for r in run.rows) < 1e-6
    assert max(np.hypot(r.err_e_m, r.err_n_m) for r in run.rows) < 0.2
    assert all(np.isfinite(r.sigma_h_m) and r.sigma_h_m > 0.0 for r in run.rows)


def test_the_two_way_ekf_example_tracks_the_leader(
    monkeypatch: pytest.MonkeyPatch, dialect: Dialect
) -> None:
    """docs/examples/ekf_twoway.py on two-way ranges (k = 0.5), the baro and the inertial
    velocity: metres horizontally, the baro's metre vertically, every frame."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    sc = _scenario("two-way-baro.toml")
    flight = FormationFlight(sc)  # type: ignore[arg-type]
    run = fly(sc, flight, dialect, start=10.0, duration=10.0, method="ekf_twoway:TwoWayEkf",  # type: ignore[arg-type]
              k=0.5, model="white")  # fmt: skip
    avail = [r for r in run.rows if r.available]
    assert len(avail) >= 95
    late = [r for r in avail if r.frame >= 150]  # after its first second
    h = np.hypot([r.err_e_m for r in late], [r.err_n_m for r in late])
    assert float(np.sqrt(np.mean(h**2))) < 3.0
    assert float(np.sqrt(np.mean([r.err_u_m**2 for r in late]))) < 2.0


def _write(tmp_path: Path, name: str, body: str) -> None:
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))


FAILING = """
    import numpy as np
    from emulator.fix.api import EstimatorFix, RANGES_BOUND

    class Sometimes:
        def __init__(self):
            self.calls = 0

        def fix(self, frame):
            self.calls += 1
            if self.calls % 4 == 0:
                raise RuntimeError("bad luck in frame " + str(frame.frame))
            a = np.array([r.anchor_ecef_m for r in frame.ranges]).mean(axis=0)
            return EstimatorFix(tuple(float(v) for v in a), 0.0, {cov})
"""


def test_an_exception_costs_its_frame_not_the_run(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _write(tmp_path, "sometimes", FAILING.format(cov="RANGES_BOUND"))
    monkeypatch.syspath_prepend(str(tmp_path))
    opts = SimulateOptions(duration_s=2.0, run_dir=tmp_path / "run", method="sometimes:Sometimes")
    with caplog.at_level(logging.DEBUG, logger="emulator.node.flight_software"):
        summary = simulate(opts, plots=False)
    assert summary["frames"] == 20 and summary["estimator_errors"] == 5
    assert summary["fixes"] == 15  # a bad position but a usable fix: the others
    tracebacks = [r for r in caplog.records if r.exc_info is not None]
    assert len(tracebacks) == 1 and "bad luck in frame 3" in str(tracebacks[0].exc_info[1])


@pytest.mark.parametrize(
    ("cov", "why"),
    [
        ("np.eye(3)", r"shape \(3, 3\), expected \(4, 4\)"),
        ("None", "covariance None"),
        ("np.diag([1.0, 1.0, -1.0, 1.0])", "not positive definite"),
        ("np.eye(4) + np.triu(np.ones((4, 4)), 1)", "not symmetric"),
    ],
)
def test_a_bad_covariance_is_refused_frame_by_frame(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, cov: str, why: str
) -> None:
    _write(tmp_path, "badcov", FAILING.format(cov=cov))
    monkeypatch.syspath_prepend(str(tmp_path))
    opts = SimulateOptions(duration_s=1.0, run_dir=tmp_path / "run", method="badcov:Sometimes")
    summary = simulate(opts, plots=False)
    assert summary["estimator_errors"] == 10 and summary["fixes"] == 0
    with pytest.raises(EstimatorError, match=why):
        checked_covariance(eval(cov, {"np": np}), "method 'badcov:Sometimes'")


def test_fix_options_come_from_the_scenario_file(tmp_path: Path) -> None:
    path = tmp_path / "opts.toml"
    path.write_text('extends = "paper.toml"\n[fix]\nmethod = "a:B"\n[fix.options]\nn = 3\n')
    assert dict(load_scenario(path).fix.options) == {"n": 3}
    assert FixStatus.ESTIMATOR_ERROR & ~FixStatus(0)


def test_a_cooperative_plug_in_is_built_through_the_same_registry(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """docs/examples/coop_snapshot.py, named like a leader's plug-in: built with its
    options, exact on exact data, and refused by name where a member would fly it."""
    from emulator.devices.config import NavigationConfig
    from emulator.fix.registry import MethodError, build_cooperative, resolve
    from emulator.truth.config import ConfigError
    from tests import coop_draws

    monkeypatch.syspath_prepend(str(EXAMPLES))
    name = "coop_snapshot:SnapshotNetwork"
    spec = resolve(name, "cooperative")
    assert spec.kind == "cooperative" and not spec.builtin and not spec.batched
    assert spec.summary.startswith("Snapshot network least squares")
    _, est = build_cooperative(name, options={"iterations": 6})
    assert est.iterations == 6  # type: ignore[attr-defined]
    d = coop_draws.exact()
    epochs = d.one(0)[45:57]  # across the jammer's start at 5 s: three UAVs lose GNSS
    fixes = [est.step(e) for e in epochs]
    err = np.abs(np.array([f.position_ecef_m for f in fixes]) - d.truth.position[45:57])
    assert float(err.max()) <= 1e-6
    with pytest.raises(MethodError, match="its options do not build SnapshotNetwork"):
        build_cooperative(name, options={"iterationz": 3})
    with pytest.raises(MethodError, match="cooperative method 'coop_snapshot:Nope'"):
        resolve("coop_snapshot:Nope", "cooperative")
    with pytest.raises(ConfigError, match="no member's own estimator"):
        dataclasses.replace(load_scenario(), navigation=NavigationConfig(k=0.5, cooperative=name))
