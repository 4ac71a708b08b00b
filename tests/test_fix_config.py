"""emulator/fix/config.py: the scenario's [fix] table."""

from __future__ import annotations

from pathlib import Path

import pytest

from emulator.fix.config import FixConfig
from emulator.plan.scenario import load_scenario
from emulator.truth.config import ConfigError


def test_defaults_and_errors() -> None:
    fix = FixConfig()
    assert fix.method == "closed_form" and fix.align and fix.integrity
    assert fix.false_alarm == 1e-3 and dict(fix.options) == {}
    with pytest.raises(ConfigError, match="false_alarm"):
        FixConfig(false_alarm=1.0)


def test_the_file_errors_name_the_key(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('extends = "paper.toml"\n[fix]\nbias_rate = "guess"\n')
    with pytest.raises(ConfigError, match=r"fix\.bias_rate: expected one of 'estimate', 'off'"):
        load_scenario(path)
    path.write_text('extends = "paper.toml"\n[fix]\noptions = 3\n')
    with pytest.raises(ConfigError, match=r"fix\.options: expected a table"):
        load_scenario(path)
