"""The run's SQLite store: one row per frame's fix (RUN_DIR/metrics.sqlite).

Append-only; commits in batches whose size the caller passes in (a number
of rows or a span of sim time, whichever comes first), so the store reads
no clock. WAL mode: a reader can open the file while the run goes on.
"""

from __future__ import annotations

import dataclasses
import operator
import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground.core.monitor import FixRow, MemberRow
from protocol.status import FixStatus

__all__ = ["FixStore", "RunRecord", "unfinished_run"]

_COLUMNS = [f.name for f in dataclasses.fields(FixRow)]
_MEMBER_COLUMNS = [f.name for f in dataclasses.fields(MemberRow)]
#: a row's values in column order (its fields are scalars: no deep copy as astuple makes)
_VALUES = operator.attrgetter(*_COLUMNS)
_TYPES = {"bool": "INTEGER", "int": "INTEGER", "float": "REAL"}


@dataclass(frozen=True)
class RunRecord:
    """What made a run: the store's one-row ``run`` table says it."""

    scenario_path: str
    scenario_sha256: str
    seed: int
    method: str
    speedup: float
    start_s: float
    duration_s: float | None
    version: str
    command: str
    started_utc: str = ""
    started_unix_s: float = 0.0
    wall_s: float | None = None
    complete: bool | None = None
    #: what the run ran on, JSON: Python, numpy, scipy, pymavlink, pymap3d, the BLAS
    versions: str = ""
    #: the leader brought each frame's ranges to one epoch (replay flies it the same)
    align: bool | None = None

    def same_run(self, other: RunRecord) -> bool:
        """Whether ``other`` describes the same run (a restarted ground resumes it)."""
        keys = ("scenario_sha256", "seed", "method", "speedup", "start_s", "duration_s")
        return all(getattr(self, k) == getattr(other, k) for k in keys)


_RUN_COLUMNS = [f.name for f in dataclasses.fields(RunRecord)]


def unfinished_run(path: Path) -> RunRecord | None:
    """The run record in the store at ``path`` if that run has not ended, else None."""
    if not path.exists():
        return None
    store = FixStore(path)
    try:
        record = store.run()
    finally:
        store.close()
    return record if record is not None and record.complete is None else None


class FixStore:
    """Append-only store of :class:`FixRow`; commits every ``batch_rows`` rows or ``batch_s``."""

    def __init__(self, path: str | Path, *, batch_rows: int = 500, batch_s: float = 10.0) -> None:
        if batch_rows < 1 or not batch_s > 0.0:
            raise ValueError(f"batches must be positive, got {batch_rows} rows, {batch_s} s")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.batch_rows = batch_rows
        self.batch_s = batch_s
        self.db = sqlite3.connect(self.path)
        # a run's own scratch database: no fsync per row; WAL lets readers in
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=OFF")
        self._uncommitted = 0
        #: rows refused because their frame was stored already
        self.duplicates = 0
        self._last_commit_s: float | None = None
        hints = {f.name: str(f.type) for f in dataclasses.fields(FixRow)}
        cols = ", ".join(f"{c} {_TYPES.get(hints[c], 'REAL')}" for c in _COLUMNS)
        self.db.execute(f"CREATE TABLE IF NOT EXISTS fixes ({cols}, PRIMARY KEY (frame))")
        self.db.execute(f"CREATE TABLE IF NOT EXISTS run ({', '.join(_RUN_COLUMNS)})")
        # every member's reported position against its truth (GNSS or its own solution)
        hints = {f.name: str(f.type) for f in dataclasses.fields(MemberRow)}
        cols = ", ".join(f"{c} {_TYPES.get(hints[c], 'REAL')}" for c in _MEMBER_COLUMNS)
        self.db.execute(f"CREATE TABLE IF NOT EXISTS members ({cols}, PRIMARY KEY (sysid, frame))")
        # frames the ground could not see (it was down): neither lost nor flown clean
        self.db.execute("CREATE TABLE IF NOT EXISTS missed (first_frame, last_frame)")
        # the status bits by name (docs/EMULATOR.md, "metrics.sqlite"): one 0/1 column per flag
        flags = ", ".join(
            f"(status & {int(flag)}) != 0 AS {str(flag.name).lower()}"
            for flag in FixStatus
            if flag.value and flag.name
        )
        self.db.execute(f"CREATE VIEW IF NOT EXISTS fix_flags AS SELECT *, {flags} FROM fixes")
        self.db.commit()

    def add_missed(self, first_frame: int, last_frame: int) -> None:
        """Record that the ground was down for frames first..last (inclusive)."""
        if last_frame >= first_frame:
            self.db.execute("INSERT INTO missed VALUES (?, ?)", (first_frame, last_frame))
            self.db.commit()

    def missed(self) -> set[int]:
        """Every frame in a recorded gap."""
        out: set[int] = set()
        for first, last in self.db.execute("SELECT first_frame, last_frame FROM missed"):
            out.update(range(int(first), int(last) + 1))
        return out

    def frames(self) -> set[int]:
        """The frames stored (committed or not)."""
        return {int(f) for (f,) in self.db.execute("SELECT frame FROM fixes")}

    def integrity_ok(self) -> bool:
        return bool(self.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok")

    def write_run(self, record: RunRecord) -> None:
        """Record what made this run (one row, replaced when the run ends)."""
        self.db.execute("DELETE FROM run")
        marks = ", ".join("?" for _ in _RUN_COLUMNS)
        self.db.execute(f"INSERT INTO run VALUES ({marks})", dataclasses.astuple(record))
        self.db.commit()

    def run(self) -> RunRecord | None:
        """The run table's row, if written."""
        row = self.db.execute(f"SELECT {', '.join(_RUN_COLUMNS)} FROM run").fetchone()
        if row is None:
            return None
        values = dict(zip(_RUN_COLUMNS, row, strict=True))
        values["complete"] = None if values["complete"] is None else bool(values["complete"])
        return RunRecord(**values)

    def add(self, rows: Iterable[FixRow], now_s: float) -> int:
        """Insert rows at sim time ``now_s``; commits when a batch is full. Returns the count."""
        values = [_VALUES(r) for r in rows]
        if self._last_commit_s is None:
            self._last_commit_s = now_s
        if values:
            marks = ", ".join("?" for _ in _COLUMNS)
            # a row is written once: a frame that comes again (a restarted leader) is kept out
            before = self.db.total_changes
            self.db.executemany(f"INSERT OR IGNORE INTO fixes VALUES ({marks})", values)
            written = self.db.total_changes - before
            self.duplicates += len(values) - written
            self._uncommitted += written
        if self._uncommitted >= self.batch_rows or (
            self._uncommitted and now_s - self._last_commit_s >= self.batch_s
        ):
            self.commit(now_s)
        return len(values)

    def add_members(self, rows: Iterable[MemberRow]) -> None:
        """Insert members' navigation rows (committed with the fixes' next batch)."""
        marks = ", ".join("?" for _ in _MEMBER_COLUMNS)
        values = [dataclasses.astuple(r) for r in rows]
        if values:
            self.db.executemany(f"INSERT OR IGNORE INTO members VALUES ({marks})", values)

    def members(self) -> list[MemberRow]:
        """Every member's navigation row, by sysid then frame."""
        self.commit()
        cur = self.db.execute(
            f"SELECT {', '.join(_MEMBER_COLUMNS)} FROM members ORDER BY sysid, frame"
        )
        nan = float("nan")
        out = []
        for r in cur:
            rest = (nan if v is None else float(v) for v in r[4:])
            out.append(MemberRow(int(r[0]), int(r[1]), float(r[2]), bool(r[3]), *rest))
        return out

    def commit(self, now_s: float | None = None) -> None:
        self.db.commit()
        self._uncommitted = 0
        if now_s is not None:
            self._last_commit_s = now_s

    @property
    def uncommitted(self) -> int:
        return self._uncommitted

    def all(self) -> list[FixRow]:
        self.commit()
        cur = self.db.execute(f"SELECT {', '.join(_COLUMNS)} FROM fixes ORDER BY frame")
        # SQLite stores NaN as NULL: read it back as NaN
        nan = float("nan")
        out = []
        for r in cur:
            values: dict[str, Any] = {
                c: (bool(v) if c == "available" else (nan if v is None else v))
                for c, v in zip(_COLUMNS, r, strict=True)
            }
            out.append(FixRow(**values))
        return out

    def close(self) -> None:
        self.commit()
        self.db.close()
