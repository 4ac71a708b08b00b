"""The run's SQLite store: one row per frame's fix (RUN_DIR/metrics.sqlite)."""

from __future__ import annotations

import dataclasses
import sqlite3
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ground.monitor import FixRow

__all__ = ["FixStore"]

_COLUMNS = [f.name for f in dataclasses.fields(FixRow)]
_TYPES = {"bool": "INTEGER", "int": "INTEGER", "float": "REAL"}


class FixStore:
    """Append-only store of :class:`FixRow`; commits in batches."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path)
        # a run's own scratch database: no fsync per row; WAL lets readers in
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=OFF")
        self._uncommitted = 0
        self._last_commit = time.monotonic()
        hints = {f.name: str(f.type) for f in dataclasses.fields(FixRow)}
        cols = ", ".join(f"{c} {_TYPES.get(hints[c], 'REAL')}" for c in _COLUMNS)
        self.db.execute(f"CREATE TABLE IF NOT EXISTS fixes ({cols}, PRIMARY KEY (frame))")
        self.db.commit()

    def add(self, rows: Iterable[FixRow]) -> int:
        """Insert rows; commits every 500 rows or second (and on close)."""
        values = [dataclasses.astuple(r) for r in rows]
        if values:
            marks = ", ".join("?" for _ in _COLUMNS)
            self.db.executemany(f"INSERT OR REPLACE INTO fixes VALUES ({marks})", values)
            self._uncommitted += len(values)
            if self._uncommitted >= 500 or time.monotonic() - self._last_commit > 1.0:
                self.commit()
        return len(values)

    def commit(self) -> None:
        self.db.commit()
        self._uncommitted = 0
        self._last_commit = time.monotonic()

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
