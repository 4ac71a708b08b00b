"""A user's estimator, loaded by name from outside the package, flies in the leader."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight, load_scenario
from emulator.fix.plugin import load_estimator
from emulator.truth.config import ConfigError
from emulator.truth.scenario import DEFAULT_SCENARIO, ClockConfig, FixConfig
from protocol.dialect import Dialect
from tests.helpers import fly

EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "examples"
SPEC = "plugin_estimator:ScipyFix"


def test_the_example_flies_the_leader_centred_formation(
    monkeypatch: pytest.MonkeyPatch, dialect: Dialect
) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLES))
    scenario = load_scenario(DEFAULT_SCENARIO.with_name("leader-centred.toml"))
    scenario = dataclasses.replace(scenario, leader_clock=ClockConfig())
    flight = FormationFlight(scenario)
    run = fly(scenario, flight, dialect, start=100.0, duration=5.0, method=SPEC)
    assert len(run.rows) == 50 and all(r.available for r in run.rows)
    horizontal = np.hypot([r.err_e_m for r in run.rows], [r.err_n_m for r in run.rows])
    assert horizontal.max() < 0.01  # exact ranges: exact horizontally; the height is the baro's
    assert np.sqrt(np.mean([r.err_u_m**2 for r in run.rows])) == pytest.approx(1.0, rel=0.4)


def test_a_bad_plugin_is_named(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot import no_such_module"):
        load_estimator("no_such_module:Fix")
    (tmp_path / "half_done.py").write_text("class Fix:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match="Fix has no fix"):
        load_estimator("half_done:Fix")
    with pytest.raises(ValueError, match="has no Other"):
        load_estimator("half_done:Other")
    with pytest.raises(ConfigError, match=r"package\.module:Name, got 'lsq'"):
        FixConfig(method="lsq")
