"""The ground process: the monitor on a UDP socket, the SQLite store, progress, summary."""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from emulator.shell import Address, serve
from ground.monitor import GroundMonitor
from ground.report import plot_run, summarise, write_summary
from ground.store import FixStore
from protocol.timebase import Timebase

__all__ = ["GroundConfig", "GroundNode", "finish", "run_ground"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundConfig:
    run_dir: Path
    leader_sysid: int
    sysids: tuple[int, ...]
    members: int
    expected_frames: int
    end_s: float  # sim time of the last frame's end
    seed: int
    method: str
    grace_s: float = 1.0  # wall seconds to wait after end_s for late fixes
    progress: bool = True
    frame_s: float = 0.1
    frame_end_offset_s: float = 0.1  # end of the last slot within a frame
    #: the scenario's fault windows: dicts with index, kind, start_s, end_s
    windows: tuple[dict[str, Any], ...] = ()


class GroundNode:
    """The monitor with an end-of-run timer, for the shell."""

    def __init__(self, config: GroundConfig, timebase: Timebase) -> None:
        self.config = config
        self.monitor = GroundMonitor(config.leader_sysid, config.sysids, config.members)
        self.store = FixStore(config.run_dir / "metrics.sqlite")
        self.timebase = timebase
        self.done = False
        self.rows_stored = 0
        #: wall seconds from the end of a frame's last slot to its fix at the ground
        self.latency_s: list[float] = []

    def receive_datagram(self, data: bytes, now_s: float) -> None:
        self.monitor.receive_datagram(data, now_s)
        self._store(now_s)

    def _store(self, now_s: float) -> None:
        rows = self.monitor.rows()
        c = self.config
        for r in rows:
            end = r.frame * c.frame_s + c.frame_end_offset_s
            self.latency_s.append((now_s - end) / self.timebase.speedup)
        if rows:
            self.rows_stored += self.store.add(rows)
        if self.rows_stored >= self.config.expected_frames:
            self.done = True

    def datagrams_to_send(self) -> list[tuple[str, bytes]]:
        return self.monitor.datagrams_to_send()

    def next_timer(self) -> float | None:
        return self.config.end_s + self.config.grace_s * self.timebase.speedup

    def handle_timer(self, now_s: float) -> None:
        if now_s >= self.config.end_s + self.config.grace_s * self.timebase.speedup:
            self.done = True


def _table(node: GroundNode, started: float) -> Table:
    a = node.monitor.agg
    t = Table(title="telemetric-sitl ground monitor", show_header=True)
    for col in (
        "frames",
        "of",
        "availability",
        "lost slots",
        "mean m",
        "RMS m",
        "last m",
        "wall s",
    ):
        t.add_column(col, justify="right")
    t.add_row(
        str(a.frames),
        str(node.config.expected_frames),
        f"{a.availability:.4f}",
        str(a.lost_slots),
        f"{a.mean:.4g}",
        f"{a.rms:.4g}",
        f"{a.last_err:.4g}",
        f"{time.time() - started:.1f}",
    )
    return t


async def run_ground(
    config: GroundConfig,
    *,
    bind: Address,
    addresses: dict[str, Address],
    timebase: Timebase,
    shutdown: asyncio.Event | None = None,
    sock: socket.socket | None = None,
) -> dict[str, Any]:
    """Serve until every frame is in (or the grace ends); write summary and plots."""
    node = GroundNode(config, timebase)
    started = time.time()
    console = Console(stderr=True)
    live = Live(_table(node, started), console=console, refresh_per_second=4, transient=False)
    last = [0.0]

    def tick() -> None:
        now = time.time()
        if config.progress and now - last[0] > 0.25:
            live.update(_table(node, started))
            last[0] = now

    try:
        if config.progress:
            live.start()
        await serve(
            node,
            bind=bind,
            addresses=addresses,
            timebase=timebase,
            shutdown=shutdown,
            on_idle=tick,
            sock=sock,
        )
    finally:
        if config.progress:
            live.update(_table(node, started))
            live.stop()
        summary = finish(node, started)
    return summary


def finish(node: GroundNode, started: float) -> dict[str, Any]:
    """Close the store; write summary.json and the plots; return the summary."""
    config = node.config
    rows = node.store.all()
    node.store.close()
    summary = summarise(
        rows,
        expected_frames=config.expected_frames,
        members=config.members,
        seed=config.seed,
        method=config.method,
        windows=list(config.windows),
        frame_s=config.frame_s,
    )
    summary["malformed_datagrams"] = node.monitor.decoder.stats.malformed
    if node.latency_s:
        lat = np.array(node.latency_s) * 1e3
        summary["fix_latency_median_ms"] = float(np.median(lat))
        summary["fix_latency_p99_ms"] = float(np.percentile(lat, 99))
    summary["wall_s"] = time.time() - started
    summary["ground_cpu_s"] = time.process_time()
    write_summary(summary, config.run_dir / "summary.json")
    plot_run(rows, config.run_dir)
    return summary
