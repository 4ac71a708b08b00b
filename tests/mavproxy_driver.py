"""MAVProxy, driven the way a user types at it: one process, commands on its stdin.

MAVProxy has no API for this; its console is read line by line from stdout
(``--non-interactive`` would stop it reading stdin). Used by the slow tests
and by bench/bench_gcs.py; every wait is bounded.
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["MavProxy", "mavproxy_command"]

#: seconds MAVProxy gets to write what it has received before it is told to exit
LOG_CATCH_UP_S = 2.0


def mavproxy_command() -> list[str]:
    """``mavproxy.py`` of this interpreter's environment."""
    script = Path(sys.executable).with_name("mavproxy.py")
    if not script.exists():
        raise FileNotFoundError(f"{script}: MAVProxy is not installed here (the test extra)")
    return [sys.executable, str(script)]


class MavProxy:
    """A MAVProxy listening on ``port`` (udpin), optionally recording ``logfile``."""

    def __init__(self, port: int, workdir: Path, logfile: Path | None = None) -> None:
        cmd = [*mavproxy_command(), "--master", f"udpin:127.0.0.1:{port}", "--nowait"]
        cmd += ["--dialect", "telemetric", "--source-system", "255"]
        if logfile is None:
            cmd += ["--no-state"]
        else:  # flushlogs: otherwise the log's last buffered kilobytes are lost at exit
            cmd += ["--logfile", str(logfile), "--cmd", "set flushlogs 1"]
        # HOME: MAVProxy runs ~/.mavproxy/mavinit.scr; a user's own must not change a test
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "MAVLINK20": "1", "HOME": str(workdir)}
        self.proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[tuple[float, str]] = []
        self._queue: queue.Queue[tuple[float, str]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put((time.monotonic(), line.rstrip()))

    def send(self, command: str) -> float:
        """Type ``command``; the time it was sent."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return time.monotonic()

    def expect(
        self, pattern: str, timeout: float, after: float = 0.0
    ) -> tuple[float, re.Match[str]]:
        """The first unread line matching ``pattern`` printed at ``after`` or later (a
        monotonic time, such as :meth:`send`'s), and when it came."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while (left := deadline - time.monotonic()) > 0:
            try:
                t, line = self._queue.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            self.lines.append((t, line))
            if t >= after and (m := rx.search(line)) is not None:
                return t, m
        tail = "\n".join(line for _, line in self.lines[-20:])
        raise AssertionError(f"MAVProxy printed no {pattern!r} in {timeout} s; last:\n{tail}")

    def wait_for_vehicles(self, sysids: set[int], timeout: float) -> None:
        """Until MAVProxy has printed "Detected vehicle N:1" for each of ``sysids``."""
        found: set[int] = set()
        while not sysids <= found:
            _, m = self.expect(r"Detected vehicle (\d+):1 on link", timeout)
            found.add(int(m.group(1)))

    def link(self) -> tuple[int, int, float]:
        """MAVProxy's ``link`` of link 1: packets, lost, loss in percent."""
        sent = self.send("link")
        pattern = r"link 1 OK \((\d+) packets.*?, (\d+) lost, ([\d.]+)% loss"
        _, m = self.expect(pattern, 10.0, after=sent)
        return int(m.group(1)), int(m.group(2)), float(m.group(3))

    def seen(self, pattern: str) -> list[str]:
        """Lines read so far that match ``pattern``."""
        rx = re.compile(pattern)
        return [line for _, line in self.lines if rx.search(line)]

    def close(self) -> None:
        """Exit MAVProxy, killing it if it will not. Its log is written by a thread of
        its own, behind what it has received: it gets a moment to catch up first."""
        if self.proc.poll() is None:
            time.sleep(LOG_CATCH_UP_S)
            try:
                self.send("exit")
                assert self.proc.stdin is not None
                self.proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10.0)
