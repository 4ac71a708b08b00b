"""The ground's service for a shell: rows to the store, the live table, the summary.

The shell (UDP, :func:`emulator.processes.launcher.run_ground`, or the
in-memory run, :func:`emulator.modes.simulate.simulate`) calls
:meth:`GroundService.pump` after every call of the node and
:meth:`GroundService.finish` at the end. This is where the ground's I/O
lives: SQLite writes and the wall clock; the node itself does none.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from ground.core.node import GroundNode
from ground.core.store import FixStore, RunRecord
from ground.core.tlog import TlogWriter, epoch_us
from ground.outputs.report import (
    plot_members,
    plot_run,
    summarise,
    summarise_members,
    write_summary,
)
from ground.outputs.view import LiveView

__all__ = ["GroundService", "StoreFailedError"]

log = logging.getLogger(__name__)


class StoreFailedError(OSError):
    """The run's files could not be written (a full disk): the message names the file."""


#: The live table refreshes at most this often (wall s).
REFRESH_S = 0.25
#: The live table's width where there is no terminal to ask (its columns fit in it)
TABLE_WIDTH = 100


class GroundService:
    """Stores the node's rows, shows progress, writes summary.json and the plots."""

    def __init__(
        self,
        node: GroundNode,
        run_dir: Path,
        record: RunRecord,
        *,
        progress: bool = False,
        batch_rows: int = 500,
        resume_at_s: float | None = None,
        plots: bool = True,
        on_failure: Callable[[], None] | None = None,
        view: LiveView | None = None,
    ) -> None:
        """``resume_at_s``: reopen the unfinished run in ``run_dir`` at that sim time.

        A restarted ground keeps every committed row, records the frames it
        could not see (from the last stored frame to the frames ended at
        ``resume_at_s``) as missed, and ends the run as if it had not stopped.

        ``on_failure``: called once when the store or the tlog cannot be written (a
        full disk): the shell stops the ground; :meth:`finish` writes what it can
        and raises :class:`StoreFailedError` naming the file.

        ``view``: the live view (``tsitl up --view``): gets every row and frame the
        ground stores, sent on at most every :data:`REFRESH_S` of wall time.
        """
        self.view = view
        self._last_view = 0.0
        self.on_failure = on_failure
        #: why the run's files could not be written (None while they can)
        self.failed: str | None = None
        self.plots = plots
        self.node = node
        self.run_dir = run_dir
        self.store = FixStore(run_dir / "metrics.sqlite", batch_rows=batch_rows)
        now = time.time()
        self.record = dataclasses.replace(
            record,
            started_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now)),
            started_unix_s=now,
        )
        if resume_at_s is not None:
            self._resume(resume_at_s)  # the run's start: the earlier ground's
        #: every frame the ground received from the UAVs, stamped the run's start plus
        #: its sim time (ground/core/tlog.py)
        self.tlog = TlogWriter(run_dir / "flight.tlog", epoch_us(self.record.started_unix_s))
        self.store.write_run(self.record)
        self.progress = progress
        self._last_refresh = 0.0
        self._live: Live | None = None
        self._now_s = 0.0
        #: the process's CPU when the run began: the summary counts the flight's apart
        self._cpu_at_start = time.process_time()

    def _resume(self, now_s: float) -> None:
        earlier = self.store.run()
        if earlier is None or not earlier.same_run(self.record):
            raise ValueError(f"{self.run_dir}: no unfinished run of these parameters to resume")
        self.record = dataclasses.replace(
            self.record, started_utc=earlier.started_utc, started_unix_s=earlier.started_unix_s
        )
        stored = self.store.frames()
        config = self.node.config
        last = max(stored, default=config.first_frame - 1)
        # a fix may leave the leader as soon as its frame ends, before its deadline:
        # every frame ended by now may have been sent while the ground was down
        # (one that arrives after all gets its row and is not missed)
        ended = config.first_frame + config.frames_ended(now_s) - 1
        self.store.add_missed(last + 1, ended)
        self.node.resume(stored)
        log.info(
            "resumed %s: %d rows kept, frames %d..%d missed",
            self.run_dir,
            len(stored),
            last + 1,
            ended,
        )

    def __enter__(self) -> GroundService:
        if self.progress:
            # without a terminal rich assumes 80 columns and cuts the table: give it room
            probe = Console(stderr=True)
            console = probe if probe.is_terminal else Console(stderr=True, width=TABLE_WIDTH)
            self._live = Live(self._table(), console=console, refresh_per_second=4, transient=False)
            self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.update(self._table())
            self._live.stop()
            if not self._live.console.is_terminal:  # the last line of the table ends here
                self._live.console.line()
            self._live = None

    def pump(self, now_s: float) -> None:
        """Store the rows made so far (sim time ``now_s``) and refresh the table."""
        self._now_s = now_s
        if self.failed is None:
            self._write(now_s)
        wall = time.time()
        if self._live is not None and wall - self._last_refresh > REFRESH_S:
            self._live.update(self._table())
            self._last_refresh = wall
        if self.view is not None and wall - self._last_view > REFRESH_S:
            self.view.flush()
            self._last_view = wall

    def _write(self, now_s: float) -> None:
        """The rows and the tlog records made so far to their files; a write error is
        the run's end (once: logged, ``failed``, ``on_failure``), never a traceback."""
        try:
            path = self.store.path
            rows = self.node.take_rows()
            self.store.add_members(self.node.take_member_rows())
            self.store.add(rows, now_s)
            path = self.tlog.path
            frames = self.node.take_tlog()
            self.tlog.write(frames)
        except (sqlite3.Error, OSError) as exc:
            self.failed = f"the ground cannot write {path}: {exc}"
            log.error("%s: the ground stops (what is stored stays)", self.failed)
            if self.on_failure is not None:
                self.on_failure()
            return
        if self.view is not None:
            self.view.add(rows, frames)

    def finish(
        self, now_s: float | None = None, *, extra: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """Close the store; write summary.json and the plots; return the summary.

        ``now_s``: the sim time the run ended at (default: the last pump); a run
        cut short counts only the frames whose fix was due by then, and says
        ``"complete": false``. ``extra``: more of the run's counts for the summary
        (the lockstep's, by the launcher).
        """
        now_s = self._now_s if now_s is None else now_s
        if self.failed is not None:
            return self._finish_failed(now_s)
        rows_left, frames_left = self.node.take_rows(), self.node.take_tlog()
        self.store.add_members(self.node.take_member_rows())
        self.store.add(rows_left, now_s)
        self.tlog.write(frames_left)
        self.tlog.close()
        if self.view is not None:
            self.view.add(rows_left, frames_left)
            self.view.close()
        config = self.node.config
        rows = self.store.all()
        members = self.store.members()
        flown = config.expected_frames if self.node.done else config.frames_due(now_s)
        missed = self.store.missed() - {r.frame for r in rows}
        summary = summarise(
            rows,
            expected_frames=config.expected_frames,
            members=config.members,
            seed=config.seed,
            method=config.method,
            windows=[*config.windows, *self.node.runtime_faults.as_dicts(now_s)],
            frame_s=config.frame_s,
            frames_flown=flown,
            first_frame=config.first_frame,
            missed=missed,
        )
        summary["complete"] = bool(summary["complete"] and self.node.done)
        summary["members"] = summarise_members(members)
        summary["members_error"] = config.members_error
        summary["malformed_datagrams"] = self.node.decoder.stats.malformed
        latency = np.array([r.latency_s for r in rows if math.isfinite(r.latency_s)])
        if latency.size:  # every stored row's, over the whole run (restarts included)
            lat_ms = latency / config.speedup * 1e3
            summary["fix_latency_median_ms"] = float(np.median(lat_ms))
            summary["fix_latency_p99_ms"] = float(np.percentile(lat_ms, 99))
        summary["wall_s"] = time.time() - self.record.started_unix_s
        summary["duplicate_rows"] = self.store.duplicates
        summary["store_integrity_ok"] = self.store.integrity_ok()
        summary["ground_cpu_s"] = time.process_time()
        summary["ground_cpu_flying_s"] = time.process_time() - self._cpu_at_start
        summary["rejected"] = dict(self.node.rejected + self.node.decoder.stats.rejected)
        summary["run_dir"] = str(self.run_dir)
        summary["tlog_frames"] = self.tlog.records
        summary["versions"] = json.loads(self.record.versions) if self.record.versions else {}
        summary.update(extra or {})
        done = dataclasses.replace(
            self.record, wall_s=summary["wall_s"], complete=summary["complete"]
        )
        self.store.write_run(done)
        self.store.close()
        write_summary(summary, self.run_dir / "summary.json")
        if self.plots:
            plot_run(rows, self.run_dir, members_error=config.members_error)
            plot_members(members, self.run_dir)
        return summary

    def _finish_failed(self, now_s: float) -> dict[str, Any]:
        """After a write error: a summary of what was stored, if it can be written."""
        with contextlib.suppress(sqlite3.Error, OSError):
            self.tlog.close()
        summary: dict[str, Any] = {"complete": False, "store_error": self.failed}
        try:
            rows = self.store.all()
            config = self.node.config
            summary = {
                **summarise(
                    rows,
                    expected_frames=config.expected_frames,
                    members=config.members,
                    seed=config.seed,
                    method=config.method,
                    frame_s=config.frame_s,
                    frames_flown=config.frames_due(now_s),
                    first_frame=config.first_frame,
                ),
                **summary,
            }
            self.store.close()
            write_summary(summary, self.run_dir / "summary.json")
        except (sqlite3.Error, OSError) as exc:
            log.error("no summary either: %s", exc)
        raise StoreFailedError(str(self.failed))

    def _table(self) -> Table:
        a = self.node.monitor.agg
        t = Table(title="telemetric-sitl ground monitor", show_header=True)
        for col in ("frames", "of", "availability", "lost slots", "mean m", "RMS m", "last m"):
            t.add_column(col, justify="right")
        t.add_column("wall s", justify="right")
        t.add_row(
            str(a.frames),
            str(self.node.config.expected_frames),
            f"{a.availability:.4f}",
            str(a.lost_slots),
            f"{a.mean:.4g}",
            f"{a.rms:.4g}",
            f"{a.last_err:.4g}",
            f"{time.time() - self.record.started_unix_s:.1f}",
        )
        return t
