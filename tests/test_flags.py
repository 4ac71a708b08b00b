"""emulator/runtime/run/flags.py: a command's flags from its options dataclass, declared once."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from emulator.runtime.run.flags import add_flags, from_args, opt, reuse


@dataclass(frozen=True)
class Base:
    port: int = opt(14600, "the base port")
    key_file: Path | None = opt(None, "a key file", flag="--key")


def _numbers(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


@dataclass(frozen=True)
class Command:
    source: Path | None = opt(None, "where from", positional=True)
    ks: tuple[float, ...] = opt((), "comma-separated", required=True, parse=_numbers)
    mode: Literal["a", "b"] = opt("a", "one or the other")
    fast: bool = opt(False, "go fast")
    progress: bool = opt(True, "show progress")
    port: int = reuse(Base, "port")
    key_file: Path | None = reuse(Base, "key_file", help="sign with it")

    def __post_init__(self) -> None:
        if self.port < 1:
            raise ValueError(f"--port {self.port}: expected >= 1")


def parse(argv: list[str]) -> Command:
    p = argparse.ArgumentParser()
    add_flags(p, Command)
    return from_args(Command, p.parse_args(argv))


def test_a_command_line_builds_its_dataclass() -> None:
    c = parse(["run1", "--ks", "0.5,1", "--mode", "b", "--fast", "--no-progress", "--key", "k"])
    assert c == Command(Path("run1"), (0.5, 1.0), "b", True, False, 14600, Path("k"))


def test_what_is_not_given_keeps_the_dataclass_default() -> None:
    c = parse(["run1", "--ks", "2"])
    assert (c.mode, c.fast, c.progress, c.port, c.key_file) == ("a", False, True, 14600, None)


def test_a_reused_flag_is_the_same_declaration() -> None:
    p = argparse.ArgumentParser()
    add_flags(p, Command)
    text = p.format_help()
    assert "--port PORT" in text and "the base port (default: 14600)" in text
    assert "--key KEY_FILE" in text and "sign with it" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["run1"], "--ks"), (["--ks", "1"], "source"), (["run1", "--ks", "1", "--mode", "c"], "c")],
)
def test_a_missing_or_bad_value_is_argparses_error(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        parse(argv)
    assert message in capsys.readouterr().err


def test_the_dataclass_checks_what_argparse_lets_through() -> None:
    with pytest.raises(ValueError, match="--port 0"):
        parse(["run1", "--ks", "1", "--port", "0"])
