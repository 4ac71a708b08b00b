"""emulator/fix/registry.py: every method by name, checked in one place."""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path

import pytest

from emulator import load_scenario
from emulator.devices.config import RangingConfig
from emulator.fix.config import FixConfig
from emulator.fix.registry import BUILTIN, MethodError, check, resolve
from emulator.node import NodeConfig
from protocol.ranging import RangingMode


def _write(tmp_path: Path, name: str, body: str) -> None:
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))


def test_a_method_is_checked_once_with_its_mode(tmp_path: Path) -> None:
    """closed_form (or a one-way plug-in) with two-way ranging: refused, one wording,
    whether from the file or the flag (it flew to 0 fixes before, exit 0)."""
    two_way = dataclasses.replace(
        load_scenario(),
        ranging=RangingConfig(RangingMode.TWO_WAY),
        fix=FixConfig(method="wls_baro"),
    )
    NodeConfig(two_way, 1, method=two_way.fix.method)  # the file's own method runs
    with pytest.raises(MethodError, match=r"'closed_form' cannot run here.*'two_way'"):
        NodeConfig(two_way, 1, method="closed_form")
    bad_file = dataclasses.replace(two_way, fix=FixConfig(method="closed_form"))
    with pytest.raises(MethodError, match=r"'closed_form' cannot run here.*'two_way'"):
        NodeConfig(bad_file, 1, method=bad_file.fix.method)
    with pytest.raises(MethodError, match=r"'wls' cannot run here.*'both'"):
        check("wls", RangingMode.BOTH)
    with pytest.raises(MethodError, match=r"expected one of paper, closed_form.*got 'lsq'"):
        resolve("lsq")


def test_the_builtins_declare_what_they_need() -> None:
    assert BUILTIN == ("paper", "closed_form", "wls", "wls_baro", "ekf")
    for name in ("paper", "closed_form", "wls"):
        assert resolve(name).needs.modes == {RangingMode.ONE_WAY}
    assert resolve("wls_baro").needs.baro and resolve("ekf").needs.inertial
    assert resolve("ekf").needs.modes == set(RangingMode)


def test_a_bad_plugin_is_named(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    with pytest.raises(MethodError, match="cannot import no_such_module"):
        resolve("no_such_module:Fix")
    _write(tmp_path, "half_done", "class Fix:\n    pass\n\nclass Opt:\n    def fix(self, f): ...\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(MethodError, match="Fix has no fix"):
        resolve("half_done:Fix")
    with pytest.raises(MethodError, match="has no Other"):
        resolve("half_done:Other")
    spec = resolve("half_done:Opt")
    with pytest.raises(MethodError, match=r"\[fix.options\] do not build Opt"):
        spec.factory(None, {"nonsense": 1})  # type: ignore[arg-type]
    with pytest.raises(MethodError, match="takes no options"):
        resolve("closed_form").factory(None, {"x": 1})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("spec", "what"),
    [("os:system", "builtin_function_or_method"), ("sys:exit", "builtin_function_or_method"),
     ("builtins:print", "builtin_function_or_method"), ("os:environ", "_Environ")],
)  # fmt: skip
def test_a_method_is_a_class_or_it_is_never_called(spec: str, what: str) -> None:
    """Issue 19: `os:system` gave a traceback and `sys:exit` ended the run with 0;
    only a class with fix() is taken, checked before anything is called."""
    with pytest.raises(MethodError, match=f"{spec.split(':')[1]} is a {what}, not an estimator"):
        resolve(spec)


def test_an_installed_entry_point_is_a_method(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A package that declares an entry point in the group is found by its name (a real
    distribution's metadata on sys.path, read by importlib.metadata)."""
    from emulator.fix.registry import ENTRY_POINT_GROUP, names

    _write(
        tmp_path,
        "ep_estimator",
        """
        from emulator.fix.api import EstimatorFix, Needs, RANGES_BOUND

        class Mine:
            '''Returns the first anchor.'''
            def fix(self, frame):
                return EstimatorFix(frame.ranges[0].anchor_ecef_m, 0.0, RANGES_BOUND)
    """,
    )
    info = tmp_path / "ep_estimator-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-estimator\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nmine = ep_estimator:Mine\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "mine" in names()
    spec = resolve("mine")
    assert spec.name == "mine" and not spec.builtin and spec.summary == "Returns the first anchor."
