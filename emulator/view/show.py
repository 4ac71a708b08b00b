"""A finished run shown or exported: ``tsitl view RUN_DIR`` and ``tsitl export RUN_DIR``.

Both read the run's own files, its store (metrics.sqlite: the fixes against
truth) and its tlog (flight.tlog: the members' beacons), and its scenario for
the formation's truth and the fault windows. What they show is what the live
view showed while the run flew (ground/outputs/view.py).
"""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from emulator.devices.fault_plan import NEVER_S, Fault
from emulator.modes.replay import _check_scenario
from emulator.runtime.run.options import SimulateOptions
from emulator.runtime.run.rundir import find_run
from emulator.truth.trajectory import FormationFlight
from ground.core.monitor import FixRow
from ground.core.store import FixStore
from ground.core.tlog import read_run_tlog
from ground.outputs.export import Tracks, tracks_of
from ground.outputs.view import Scene, SceneBatch, Truth, fault_marks
from protocol.dialect import Dialect, load_dialect

__all__ = [
    "BATCH_FRAMES",
    "FinishedRun",
    "find_run",
    "finished_run",
    "flight_scene",
    "flight_truth",
]

#: frames a batch of a finished run holds (the whole paper flight: 12 batches)
BATCH_FRAMES = 1000

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]


def flight_truth(flight: FormationFlight) -> Truth:
    """Every UAV's true ECEF position at sim times (clipped to the flight)."""

    def truth(t_s: F64) -> F64:
        return flight.states(np.clip(t_s, 0.0, flight.duration_s)).position

    return truth


def flight_scene(
    flight: FormationFlight,
    dialect: Dialect,
    members: int,
    faults: Sequence[Fault],
    start_s: float,
) -> Scene:
    """The live view's scene of a flight: its origin the leader's truth at ``start_s``."""
    t0 = min(max(start_s, 0.0), flight.duration_s)
    lat, lon, h = (float(v) for v in flight.states([t0]).geodetic[0, 0])
    return Scene(
        flight_truth(flight),
        tuple(flight.sysids),
        (lat, lon, h),
        dialect,
        members,
        fault_marks(faults, NEVER_S),
    )


@dataclass(frozen=True)
class FinishedRun:
    """A run's rows, its received frames and the scene they make."""

    run_dir: Path
    rows: list[FixRow]
    frames: list[tuple[float, bytes]]
    scene: Scene
    flight: FormationFlight
    recording_id: str
    #: the run's wall-clock start (Unix s), 0 if unknown
    started_unix_s: float

    def tracks(self) -> Tracks:
        """The run's tracks for the exports (geodetic truth at every row's time)."""
        t = np.array([r.t_s for r in self.rows])
        truth = self.flight.states(np.clip(t, 0.0, self.flight.duration_s)).geodetic
        return tracks_of(
            self.recording_id,
            self.rows,
            truth,
            self.scene.sysids,
            self.scene.members,
            self.started_unix_s,
        )

    def batch(self) -> SceneBatch | None:
        """The whole run as one batch (a scene's take: once)."""
        self.scene.add_rows(self.rows)
        self.scene.add_frames(self.frames)
        return self.scene.take()

    def batches(self, frames: int = BATCH_FRAMES) -> Iterator[SceneBatch]:
        """The run in batches of ``frames`` frames, in order, as the ground sent them live:
        a viewer shows the first while the rest arrive (once, as :meth:`batch`)."""
        if frames < 1:
            raise ValueError(f"frames must be positive, got {frames}")
        starts = range(0, len(self.rows), frames)
        cut = [self.rows[i].t_s for i in starts[1:]] + [float("inf")]
        at = 0
        for i, end_s in zip(starts, cut, strict=True):
            self.scene.add_rows(self.rows[i : i + frames])
            mine = []
            while at < len(self.frames) and self.frames[at][0] < end_s:
                mine.append(self.frames[at])
                at += 1
            self.scene.add_frames(mine)
            batch = self.scene.take()
            if batch is not None:
                yield batch


def finished_run(path: Path) -> FinishedRun:
    """Read the run at ``path`` (see :func:`find_run`); ValueError names what is missing."""
    run_dir = find_run(path)
    store = FixStore(run_dir / "metrics.sqlite")
    try:
        record = store.run()
        rows = store.all()
    except sqlite3.Error as exc:
        raise ValueError(f"{run_dir / 'metrics.sqlite'}: {exc}") from exc
    finally:
        store.close()
    if record is None:
        raise ValueError(f"{run_dir / 'metrics.sqlite'}: its run table is empty")
    scenario_path = Path(record.scenario_path)
    _check_scenario(scenario_path, record.scenario_sha256)
    scenario = SimulateOptions(scenario=scenario_path).load_scenario()
    tlog = run_dir / "flight.tlog"
    frames: list[tuple[float, bytes]] = []
    if tlog.exists():
        frames, cut = read_run_tlog(run_dir)
        if cut:
            log.warning("%s: its last %d bytes are a cut-off record", tlog, cut)
    else:
        log.warning("%s: no flight.tlog: the members' reported positions are not shown", run_dir)
    flight = FormationFlight(scenario)
    members = len(scenario.sysids) - 1
    scene = flight_scene(flight, load_dialect(), members, scenario.faults, record.start_s)
    rid = f"{scenario.name}-seed{record.seed}-{record.started_utc or 'unstarted'}"
    return FinishedRun(run_dir, rows, frames, scene, flight, rid, record.started_unix_s)
