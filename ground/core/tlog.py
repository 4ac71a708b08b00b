"""The run's telemetry log, RUN_DIR/flight.tlog, in the standard format.

Each record is an 8-byte big-endian count of microseconds, then one raw
MAVLink frame: what MAVProxy writes and what pymavlink's tools read
(``mavlogdump.py``, ``mavutil.mavlink_connection("flight.tlog")``). The time
is what those tools expect, a wall-clock instant: the run's start (its store's
``started_unix_s``, in whole microseconds: :func:`epoch_us`) plus the frame's
sim time. The sim time comes back exactly, to the microsecond it was written
with: :func:`read_run_tlog` (or ``read_tlog(path, epoch_us)``) subtracts it.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType

__all__ = ["TlogWriter", "epoch_us", "read_run_tlog", "read_tlog", "read_tlog_checked"]

_STAMP = struct.Struct(">Q")
#: A MAVLink 2 frame: magic, payload length at byte 1, incompat flags at byte 2.
_V2_MAGIC, _V2_HEADER, _V2_CRC, _V2_SIGNATURE, _SIGNED = 0xFD, 10, 2, 13, 0x01
_V1_MAGIC, _V1_HEADER = 0xFE, 6


def epoch_us(started_unix_s: float) -> int:
    """The whole microsecond a run's tlog counts its sim time from."""
    return round(started_unix_s * 1e6)


class TlogWriter:
    """Appends (sim time, frame) records to a .tlog file (append: a resumed run goes on),
    each stamped ``epoch_us`` plus its sim time in microseconds."""

    def __init__(self, path: Path, epoch_us: int = 0) -> None:
        self.path = path
        self.epoch_us = epoch_us
        self._fh = path.open("ab")
        self.records = 0

    def write(self, records: Iterable[tuple[float, bytes]]) -> None:
        at = self.epoch_us
        for t_s, frame in records:
            self._fh.write(_STAMP.pack(at + max(0, round(t_s * 1e6))) + frame)
            self.records += 1

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _frame_length(data: bytes, at: int) -> int:
    magic = data[at]
    if magic == _V2_MAGIC:
        n = _V2_HEADER + data[at + 1] + _V2_CRC
        return n + (_V2_SIGNATURE if data[at + 2] & _SIGNED else 0)
    if magic == _V1_MAGIC:
        return _V1_HEADER + data[at + 1] + _V2_CRC
    raise ValueError(f"byte {at}: not a MAVLink frame (magic 0x{magic:02x})")


def read_tlog(path: Path, epoch_us: int = 0) -> Iterator[tuple[float, bytes]]:
    """The (time s, raw frame) records of a .tlog file, in order: the stamp less
    ``epoch_us`` (a run's: its sim time; 0: the stamp as it is).

    A cut-off last record (a run killed while writing) ends the log; any other
    damage is a ValueError naming the byte offset.
    """
    records, _ = read_tlog_checked(path, epoch_us)
    yield from records


def read_run_tlog(run_dir: Path) -> tuple[list[tuple[float, bytes]], int]:
    """A run's flight.tlog in its sim time (the epoch from its store), and the bytes cut off."""
    from ground.core.store import FixStore

    store = FixStore(run_dir / "metrics.sqlite")
    try:
        record = store.run()
    finally:
        store.close()
    start = 0.0 if record is None else record.started_unix_s
    return read_tlog_checked(run_dir / "flight.tlog", epoch_us(start))


def read_tlog_checked(path: Path, epoch_us: int = 0) -> tuple[list[tuple[float, bytes]], int]:
    """The records of a .tlog file (times less ``epoch_us``) and how many bytes at its end
    were cut off (0 for a whole file: a run killed while writing leaves a partial record)."""
    data = path.read_bytes()
    at = 0
    out = []
    while at + _STAMP.size + 2 <= len(data):
        (us,) = _STAMP.unpack_from(data, at)
        start = at + _STAMP.size
        end = start + _frame_length(data, start)
        if end > len(data):
            break
        out.append(((us - epoch_us) / 1e6, data[start:end]))
        at = end
    return out, len(data) - at
