"""`tsitl fault`'s verdict on a PARAM_SET: the reason a UAV kept its value is the true one."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from emulator.cli.fault import _set_result


def _args(value: float, key: Path | None) -> argparse.Namespace:
    return argparse.Namespace(sysid=1, name="SIM_CLK_PPM", value=value, signing_key_file=key)


def test_an_unsigned_command_in_range_is_refused_for_signing(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # the default run is signed: an unsigned PARAM_SET is answered with the kept value
    assert _set_result(_args(1.0, None), "SIM_CLK_PPM", 0.0) == 1
    out = capsys.readouterr().out
    assert "a signed run takes signed commands: --signing-key RUN_DIR/signing.key" in out
    assert "allowed" not in out


def test_a_value_out_of_range_names_the_range(capsys: pytest.CaptureFixture[str]) -> None:
    assert _set_result(_args(500.0, None), "SIM_CLK_PPM", 0.0) == 1
    out = capsys.readouterr().out
    assert "refused SIM_CLK_PPM = 500 (allowed -100..100); it stays 0" in out
    assert "signed" not in out


def test_a_value_taken_is_success(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _set_result(_args(1.0, tmp_path / "k"), "SIM_CLK_PPM", 1.0) == 0
    assert capsys.readouterr().out == ""
