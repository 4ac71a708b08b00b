"""`tsitl up`'s children: start them, release them together, watch, restart, stop.

Each child is an OS process with its command and its log. A child that
dies ends the run (its exit code and last log lines are printed), unless
``restart_on_failure``: then it is started again with the run's epoch, so
it joins the flight at the current frame (the ground reopens its store),
at most :data:`MAX_RESTARTS` times each.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from emulator.runtime.shells.sync import release

__all__ = ["MAX_RESTARTS", "Child", "Supervisor"]

#: Wall seconds the children get to stop after SIGINT before they are killed: the ground
#: writes its summary and draws its three figures in them (beside two busy loops and a
#: second test, a stopped run's figures took over 10 s, and a ground killed then lost them)
STOP_TIMEOUT_S = 30.0
POLL_S = 0.1
MAX_RESTARTS = 3


def tail(path: Path, lines: int = 10) -> str:
    """The last lines of a log, for an error message."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


@dataclass
class Child:
    """One child process of the run."""

    name: str
    argv: list[str]
    log_path: Path
    #: the ground's summary comes back on a pipe; the UAVs write to their logs
    piped: bool = False
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    output: list[bytes] = field(default_factory=list)

    def start(self, env: dict[str, str], extra: list[str] | None = None) -> None:
        argv = [*self.argv, *(extra or [])]
        if self.piped:
            self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=None, env=env)
            return
        with self.log_path.open("ab") as fh:
            self.proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env)

    def poll(self) -> int | None:
        assert self.proc is not None
        return self.proc.poll()

    def read_output(self) -> str:
        """What a piped child printed, once it has ended."""
        if self.proc is None or self.proc.stdout is None or self.proc.poll() is None:
            return ""
        stream: IO[bytes] = self.proc.stdout
        return stream.read().decode(errors="replace")


class Supervisor:
    """The children of one run."""

    def __init__(self, children: list[Child], env: dict[str, str], sync: Path) -> None:
        self.children = {c.name: c for c in children}
        self.env = env
        self.sync = sync
        self.epoch: float | None = None

    def start(self) -> None:
        for child in self.children.values():
            child.start(self.env)

    def release(self) -> bool:
        """Wait until every child is ready, then give them all one epoch."""

        def failed() -> str | None:
            for c in self.children.values():
                if c.poll() is not None:
                    return (
                        f"{c.name} exited with code {c.poll()} while starting:\n{tail(c.log_path)}"
                    )
            return None

        started = time.time()
        try:
            self.epoch = release(self.sync, len(self.children), failed=failed)
        except (RuntimeError, TimeoutError) as exc:
            print(f"tsitl up: {exc}", file=sys.stderr)
            self.stop()
            return False
        print(
            f"tsitl up: all {len(self.children)} processes ready after "
            f"{time.time() - started:.1f} s",
            flush=True,
        )
        return True

    def wait(self, *, restart_on_failure: bool) -> int:
        """Until every child has ended; 1 if one failed (and was not restarted)."""
        while True:
            for c in self.children.values():
                code = c.poll()
                if code in (None, 0):
                    continue
                if restart_on_failure and c.restarts < MAX_RESTARTS and self.epoch is not None:
                    c.restarts += 1
                    print(
                        f"tsitl up: {c.name} exited with code {code}; restarting it "
                        f"({c.restarts} of {MAX_RESTARTS}), it joins at the current frame",
                        file=sys.stderr,
                        flush=True,
                    )
                    c.start(self.env, ["--epoch", repr(self.epoch)])
                    continue
                print(
                    f"tsitl up: {c.name} exited with code {code}; last log lines:", file=sys.stderr
                )
                print(tail(c.log_path), file=sys.stderr)
                self.stop()
                return 1
            if all(c.poll() is not None for c in self.children.values()):
                return 0
            time.sleep(POLL_S)

    def stop(self) -> None:
        """SIGINT to every child still running; SIGKILL to any still there after a while."""
        procs = [c.proc for c in self.children.values() if c.proc is not None]
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.time() + STOP_TIMEOUT_S
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, deadline - time.time()))
            if p.poll() is None:
                p.kill()

    def print_output(self) -> None:
        for c in self.children.values():
            out = c.read_output() if c.piped else ""
            if out:
                print(out, end="", flush=True)
