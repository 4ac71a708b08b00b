"""The generic typed TOML loader: every supported type, and errors that name the key."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from emulator.truth.config import ConfigError, build, load_toml, read_extended


@dataclass(frozen=True)
class Inner:
    x: float
    tag: Literal["a", "b"] = "a"


@dataclass(frozen=True)
class Outer:
    name: str
    count: int = 1
    on: bool = False
    where: Path | None = None
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inner: Inner = field(default_factory=lambda: Inner(0.0))
    items: tuple[Inner, ...] = ()

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ConfigError("", "count", f"expected >= 0, got {self.count}")


def test_every_supported_type(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        'name = "n"\ncount = 3\non = true\nwhere = "runs/x"\npoint = [1, 2.5, 3]\n'
        '[inner]\nx = 2\ntag = "b"\n[[items]]\nx = 1.5\n[[items]]\nx = 4\n'
    )
    c = load_toml(Outer, path)
    assert c == Outer(
        "n", 3, True, Path("runs/x"), (1.0, 2.5, 3.0), Inner(2.0, "b"), (Inner(1.5), Inner(4.0))
    )
    assert isinstance(c.point[0], float)  # an int in the file is a float field's number


@pytest.mark.parametrize(
    ("table", "key", "message"),
    [
        ({"name": "n", "count": True}, "count", "expected an integer, got boolean True"),
        ({"name": "n", "count": 1.5}, "count", "expected an integer, got number 1.5"),
        ({"name": 3}, "name", "expected a string, got number 3"),
        ({"name": "n", "point": [1, 2]}, "point", "expected an array of 3 values, got 2"),
        ({"name": "n", "point": [1, "x", 3]}, "point[1]", "expected a number"),
        ({"name": "n", "inner": {"x": 1, "tag": "c"}}, "inner.tag", "expected one of 'a', 'b'"),
        ({"name": "n", "items": [{"x": 1}, {}]}, "items[1].x", "missing key (expected a number)"),
        ({"name": "n", "colour": 1}, "colour", "unknown key (known keys:"),
        ({"name": "n", "count": -1}, "count", "expected >= 0, got -1"),
        ({}, "name", "missing key (expected a string)"),
    ],
)
def test_errors_name_the_key(table: dict[str, object], key: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        build(Outer, table, source="t.toml")
    assert info.value.key == key and message in info.value.message, info.value
    assert str(info.value).startswith(f"t.toml: {key}: ")


def test_overrides_win_and_build_once() -> None:
    c = build(Outer, {"name": "n", "count": 2}, source="t", overrides={"count": 7, "on": True})
    assert (c.count, c.on) == (7, True)
    with pytest.raises(ConfigError, match="count: expected >= 0"):
        build(Outer, {"name": "n"}, source="t", overrides={"count": -2})


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_toml(Outer, tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(Outer, bad)


@pytest.mark.parametrize("target", ["dir", "fifo", "zero", "big"])
def test_extends_takes_a_regular_file_of_a_scenario_s_size(tmp_path: Path, target: str) -> None:
    """Issue 19: `extends` of "." gave a bare "Is a directory", of /dev/zero a
    MemoryError, of a FIFO a hang; now each is refused before it is opened, naming
    the key."""
    import os

    name = {"dir": ".", "fifo": "pipe", "zero": "/dev/zero", "big": "big.toml"}[target]
    if target == "fifo":
        os.mkfifo(tmp_path / "pipe")
    if target == "big":
        (tmp_path / "big.toml").write_text("# " + "x" * (1 << 20) + "\n")
    path = tmp_path / "s.toml"
    path.write_text(f'extends = "{name}"\n')
    why = "more than a scenario's" if target == "big" else "not a regular file"
    with pytest.raises(ConfigError, match=f"s.toml: extends: .*{why}"):
        read_extended(path)


def test_the_range_checks_name_the_first_bad_field() -> None:
    from dataclasses import dataclass

    from emulator.truth.config import non_negative, positive

    @dataclass
    class C:
        a: float = 1.0
        b: float | None = None
        c: float = -0.0

    positive(C(), "a", "b")  # None: the field's own default meaning
    non_negative(C(), "a", "b", "c")
    with pytest.raises(ConfigError, match=r"c: expected > 0, got -0\.0"):
        positive(C(), "a", "c")
    with pytest.raises(ConfigError, match=r"a: expected >= 0, got nan"):
        non_negative(C(a=float("nan")), "a")
