"""Process lifetime: children of `tsitl up` never outlive it, and signals stop runs cleanly.

`tsitl up` puts its pid in ``TSITL_PARENT_PID`` for its children; each child
asks Linux to send it SIGTERM when that parent dies, however it dies (even
by SIGKILL), with ``prctl(PR_SET_PDEATHSIG)`` through ctypes, and checks
that the parent is still there after asking (it may have died in between).
SIGTERM and SIGHUP reach `tsitl up` the way Ctrl-C does.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["PARENT_ENV", "Interrupted", "die_with_parent", "signals_interrupt"]

log = logging.getLogger(__name__)

PARENT_ENV = "TSITL_PARENT_PID"
_PR_SET_PDEATHSIG = 1
#: The signals that stop a run as Ctrl-C does.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Interrupted(Exception):  # noqa: N818 - it is what happened, like KeyboardInterrupt
    """A stop signal arrived; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def die_with_parent() -> None:
    """If started by `tsitl up`, get SIGTERM when it dies; exit now if it is gone already."""
    parent = os.environ.get(PARENT_ENV)
    if parent is None or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        log.warning("prctl(PR_SET_PDEATHSIG) failed: errno %d", ctypes.get_errno())
        return
    if os.getppid() != int(parent):  # the parent died before we asked
        os.kill(os.getpid(), signal.SIGTERM)


def _death_signal() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


def terminate(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM to a child still running, SIGKILL if it has not ended ``timeout_s`` later;
    its exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
    return int(proc.returncode)


def death_signal() -> Callable[[], None] | None:
    """For subprocess.Popen's preexec_fn: a child that is not ours (a binary) gets
    SIGTERM when this process dies (Linux; None elsewhere)."""
    return _death_signal if sys.platform.startswith("linux") else None


@contextmanager
def signals_interrupt() -> Iterator[None]:
    """Inside, SIGTERM and SIGHUP raise :class:`Interrupted`, and SIGINT KeyboardInterrupt
    (main thread only). SIGINT explicitly: a background job of a script starts with SIGINT
    ignored, Python keeps it so, and `tsitl up` would then fly on through a SIGINT."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_interrupted(signum: int, _frame: FrameType | None) -> None:
        raise Interrupted(signum)

    old = {s: signal.signal(s, raise_interrupted) for s in STOP_SIGNALS}
    old[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextmanager
def stopping(name: str) -> Iterator[None]:
    """Inside, a second Ctrl-C (or SIGTERM, SIGHUP) interrupts nothing: ``name`` is
    stopping already, and says so once (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    told = False

    def again(_signum: int, _frame: FrameType | None) -> None:
        nonlocal told
        if not told:
            told = True
            print(f"{name}: stopping already, a moment", file=sys.stderr, flush=True)

    signals = (signal.SIGINT, *STOP_SIGNALS)
    old = {s: signal.signal(s, again) for s in signals}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
