"""The event loop a process runs on: uvloop (where installed, Linux) or asyncio's.

uvloop is a drop-in asyncio loop on libuv; the shells use only what both
offer (datagram endpoints, call_later, signal handlers). Its timers are whole
milliseconds, coarse for a paced run whose slot lasts under one, so the
launcher's ``auto`` takes uvloop in lockstep only (emulator/processes/launcher.py).
"""

from __future__ import annotations

import asyncio
import importlib.util
from collections.abc import Callable, Coroutine
from typing import Any, Literal, TypeVar, get_args

__all__ = ["EVENT_LOOPS", "EventLoop", "loop_factory", "run"]

T = TypeVar("T")

EventLoop = Literal["auto", "uvloop", "asyncio"]
EVENT_LOOPS: tuple[EventLoop, ...] = get_args(EventLoop)


def loop_factory(loop: EventLoop) -> Callable[[], asyncio.AbstractEventLoop] | None:
    """What makes the loop (None: asyncio's default). ``auto``: uvloop if installed."""
    if loop == "asyncio":
        return None
    if importlib.util.find_spec("uvloop") is None:
        if loop == "uvloop":
            raise ValueError("--loop uvloop: uvloop is not installed (pip install uvloop)")
        return None
    import uvloop

    factory: Callable[[], asyncio.AbstractEventLoop] = uvloop.new_event_loop
    return factory


def run(main: Coroutine[Any, Any, T], loop: EventLoop = "auto") -> T:
    """``asyncio.run(main)`` on the loop ``loop`` names."""
    with asyncio.Runner(loop_factory=loop_factory(loop)) as runner:
        return runner.run(main)
