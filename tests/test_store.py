"""The SQLite store: batches by rows or sim time, NaN round trip, readers during a run."""

from __future__ import annotations

import dataclasses
import math
import sqlite3
from pathlib import Path

import pytest

from ground.core.monitor import FixRow
from ground.core.store import FixStore


def row(frame: int, available: bool = True) -> FixRow:
    nan = float("nan")
    values = {f.name: 0.0 for f in dataclasses.fields(FixRow)}
    values.update(frame=frame, t_s=frame * 0.1, available=available, status=0)
    values.update(members_used=4, members_heard=4, err_m=0.001 * frame)
    if not available:
        values.update(x_m=nan, err_m=nan, err_e_m=nan)
    return FixRow(**values)  # type: ignore[arg-type]


def committed(path: Path) -> int:
    with sqlite3.connect(path) as db:  # another connection: sees committed rows only
        return int(db.execute("SELECT COUNT(*) FROM fixes").fetchone()[0])


def test_commits_by_row_count(tmp_path: Path) -> None:
    store = FixStore(tmp_path / "m.sqlite", batch_rows=3, batch_s=1e9)
    store.add([row(0), row(1)], now_s=0.0)
    assert committed(store.path) == 0 and store.uncommitted == 2
    store.add([row(2)], now_s=0.1)
    assert committed(store.path) == 3 and store.uncommitted == 0
    store.close()


def test_commits_by_sim_time_passed_in(tmp_path: Path) -> None:
    store = FixStore(tmp_path / "m.sqlite", batch_rows=1000, batch_s=5.0)
    store.add([row(0)], now_s=100.0)
    store.add([row(1)], now_s=104.9)
    assert committed(store.path) == 0
    store.add([], now_s=105.0)  # no new row, but the batch's time is up
    assert committed(store.path) == 2
    store.close()


def test_round_trip_with_nan(tmp_path: Path) -> None:
    store = FixStore(tmp_path / "m.sqlite")
    rows = [row(0), row(1, available=False), row(2)]
    store.add(rows, now_s=0.0)
    back = store.all()
    store.close()
    assert [r.frame for r in back] == [0, 1, 2]
    assert back[1].available is False and math.isnan(back[1].x_m) and math.isnan(back[1].err_m)
    assert back[2] == rows[2]


def test_bad_batches_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="batches must be positive"):
        FixStore(tmp_path / "m.sqlite", batch_rows=0)


def test_a_row_is_written_once(tmp_path: Path) -> None:
    store = FixStore(tmp_path / "m.sqlite")
    store.add([row(0), row(1)], now_s=0.0)
    store.commit()
    again = dataclasses.replace(row(1, available=False), status=16)  # a restarted leader's
    store.add([again, row(2)], now_s=1.0)
    back = store.all()
    assert [r.available for r in back] == [True, True, True] and store.duplicates == 1
    assert store.integrity_ok()
    store.close()


def test_missed_frames_and_the_run_record(tmp_path: Path) -> None:
    from ground.core.store import RunRecord, unfinished_run

    path = tmp_path / "m.sqlite"
    store = FixStore(path)
    rec = RunRecord("s.toml", "ab", 1, "closed_form", 25.0, 0.0, None, "0.1.0", "tsitl up")
    store.write_run(rec)
    store.add_missed(10, 14)
    store.add_missed(20, 20)
    assert store.missed() == {10, 11, 12, 13, 14, 20}
    store.close()
    found = unfinished_run(path)
    assert found is not None and found.same_run(rec)
    assert not found.same_run(dataclasses.replace(rec, seed=2))
    store = FixStore(path)
    store.write_run(dataclasses.replace(rec, complete=True, wall_s=3.0))
    store.close()
    assert unfinished_run(path) is None  # a finished run is not reopened


def test_fix_flags_view_names_every_status_bit(tmp_path: Path) -> None:
    """metrics.sqlite's ``fix_flags`` view: one 0/1 column per FixStatus flag."""
    from protocol.status import FixStatus

    store = FixStore(tmp_path / "m.sqlite", batch_rows=1)
    flagged = dataclasses.replace(row(1), status=int(FixStatus.AMBIGUOUS | FixStatus.EXCLUDED))
    store.add([row(0), flagged], now_s=0.1)
    store.close()
    with sqlite3.connect(tmp_path / "m.sqlite") as db:
        names = [str(f.name).lower() for f in FixStatus if f.value]
        got = db.execute(f"SELECT frame, {', '.join(names)} FROM fix_flags ORDER BY frame")
        rows = {r[0]: dict(zip(names, r[1:], strict=True)) for r in got}
    assert set(rows[0].values()) == {0}
    assert {k for k, v in rows[1].items() if v} == {"ambiguous", "excluded"}


def test_members_rows_round_trip_and_are_kept_once(tmp_path: Path) -> None:
    from ground.core.monitor import MemberRow

    store = FixStore(tmp_path / "m.sqlite")
    rows = [MemberRow(f, s, f * 0.1, f > 1, 0.1 * f, -0.2, float("nan"), 0.5 + f)
            for s in (3, 2) for f in range(3)]  # fmt: skip
    store.add_members(rows)
    store.add_members(rows[:2])  # a frame that comes again is kept out
    back = store.members()
    assert [(r.sysid, r.frame) for r in back] == [(2, 0), (2, 1), (2, 2), (3, 0), (3, 1), (3, 2)]
    got = {(r.sysid, r.frame): r for r in back}
    for r in rows:
        b = got[(r.sysid, r.frame)]
        assert b.gnss_denied == r.gnss_denied and b.err_e_m == r.err_e_m
        assert math.isnan(b.err_u_m) and b.sigma_m == r.sigma_m
    store.close()
