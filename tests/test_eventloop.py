"""emulator/runtime/shells/eventloop.py: uvloop where installed, or asyncio's."""

from __future__ import annotations

import asyncio
import importlib.util

import pytest

from emulator.runtime.shells import eventloop


async def _loop_name() -> str:
    return type(asyncio.get_running_loop()).__module__


def test_auto_and_uvloop_run_on_uvloop_and_asyncio_on_the_standard_loop() -> None:
    pytest.importorskip("uvloop")  # a dependency on Linux: `make` installs it
    assert eventloop.run(_loop_name(), "auto").startswith("uvloop")
    assert eventloop.run(_loop_name(), "uvloop").startswith("uvloop")
    assert eventloop.run(_loop_name(), "asyncio").startswith("asyncio")


def test_without_uvloop_auto_falls_back_and_uvloop_is_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "uvloop" else real(name, *a)
    )
    assert eventloop.run(_loop_name(), "auto").startswith("asyncio")
    with pytest.raises(ValueError, match="--loop uvloop: uvloop is not installed"):
        eventloop.loop_factory("uvloop")


def test_auto_is_uvloop_in_lockstep_and_asyncio_when_paced() -> None:
    """uvloop's timers are whole milliseconds: paced at 25 its fix latency p99 was 49.7 ms
    against asyncio's 8.5 ms (docs/BENCHMARKS.md); in lockstep no timer paces anything."""
    from emulator.processes.launcher import _loop
    from emulator.runtime.run.options import UavOptions

    assert _loop(UavOptions(sysid=1, lockstep=True)) == "auto"
    assert _loop(UavOptions(sysid=1, lockstep=False)) == "asyncio"
    assert _loop(UavOptions(sysid=1, lockstep=False, loop="uvloop")) == "uvloop"
    assert _loop(UavOptions(sysid=1, lockstep=True, loop="asyncio")) == "asyncio"
