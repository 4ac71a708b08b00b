"""A finished run shown or exported: ``tsitl view RUN_DIR`` and ``tsitl export RUN_DIR``.

Both read the run's own files, its store (metrics.sqlite: the fixes against
truth) and its tlog (flight.tlog: the members' beacons), and its scenario for
the formation's truth and the fault windows. What they show is what the live
view showed while the run flew (ground/view.py).
"""

from __future__ import annotations

import logging
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from emulator.runtime.options import SimulateOptions
from emulator.runtime.replay import _check_scenario
from emulator.truth.trajectory import FormationFlight
from ground.monitor import FixRow
from ground.store import FixStore
from ground.tlog import read_run_tlog
from ground.view import Scene, SceneBatch
from protocol.dialect import load_dialect

__all__ = ["FinishedRun", "find_run", "finished_run"]

log = logging.getLogger(__name__)


def find_run(path: Path) -> Path:
    """The run directory at ``path``: itself, or the demo's flight inside it (``flight/``).

    A ValueError names what is there when neither holds a store.
    """
    if (path / "metrics.sqlite").exists():
        return path
    for inner in ("flight",):
        if (path / inner / "metrics.sqlite").exists():
            log.info("%s: the run is in %s", path, path / inner)
            return path / inner
    if not path.exists():
        raise ValueError(f"{path}: no such run directory")
    raise ValueError(f"{path}: no metrics.sqlite here or in {path / 'flight'}: not a run directory")


@dataclass(frozen=True)
class FinishedRun:
    """A run's rows, its received frames and the scene they make."""

    run_dir: Path
    rows: list[FixRow]
    frames: list[tuple[float, bytes]]
    scene: Scene
    recording_id: str
    #: the run's wall-clock start (Unix s), 0 if unknown
    started_unix_s: float

    def batch(self) -> SceneBatch | None:
        """The whole run as one batch (a scene's take: once)."""
        self.scene.add_rows(self.rows)
        self.scene.add_frames(self.frames)
        return self.scene.take()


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
    scene = Scene(
        FormationFlight(scenario),
        load_dialect(),
        members=len(scenario.sysids) - 1,
        faults=scenario.faults,
        start_s=record.start_s,
    )
    rid = f"{scenario.name}-seed{record.seed}-{record.started_utc or 'unstarted'}"
    return FinishedRun(run_dir, rows, frames, scene, rid, record.started_unix_s)
