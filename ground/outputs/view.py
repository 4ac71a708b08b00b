"""What the live view shows, sans-I/O: the run's rows and frames as columns of sim time.

The ground has three things to show: its rows (the leader's fix of each frame
against truth, ground/core/monitor.py), the frames it received from the UAVs (each
member's reported position, in its beacon) and the formation's truth (the
scenario's flight). :class:`Scene` takes the first two as they come and keeps
the third; :meth:`Scene.take` turns what came since the last call into one
:class:`SceneBatch` of arrays, which a sink (ground/outputs/rerun_view.py) sends in a
few calls whatever the speedup.

Two frames of reference, both local east/north/up with the axes of the run's
origin (the leader's true position at the run's start):

- the track: metres from the origin (the whole flight, tens of kilometres);
- the formation: metres from the leader's true position at that instant, where
  the formation's few hundred metres can be seen; the leader's fix there is
  its error vector.

Gaps stay gaps: a frame without a fix has no error sample (NaN), never a line
drawn across it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import ecef2local_enu
from ground.core.monitor import FixRow, lost_slots
from protocol.codec import Decoder
from protocol.dialect import Dialect
from protocol.events import Beacon
from protocol.units import PS_PER_S

__all__ = [
    "FaultMark",
    "LiveView",
    "Scene",
    "SceneBatch",
    "Sink",
    "Truth",
    "Window",
    "fault_marks",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FaultMark:
    """A fault's window opening or closing, at sim time ``t_s``."""

    t_s: float
    text: str
    opens: bool


class Window(Protocol):
    """What a fault has that the view shows (emulator.devices.fault_plan.Fault)."""

    @property
    def kind(self) -> str: ...

    @property
    def start_s(self) -> float: ...

    @property
    def end_s(self) -> float: ...

    @property
    def sysids(self) -> tuple[int, ...]: ...

    @property
    def acts_on(self) -> str: ...


def fault_marks(faults: Sequence[Window], never_s: float) -> list[FaultMark]:
    """Each fault's window as two marks (one for a window that never closes: an ``end_s``
    at ``never_s`` or later), in time order."""
    marks = []
    for i, f in enumerate(faults):
        # what it acts on, in the fault registry's words (docs/FAULTS.md), then whom
        who = f.acts_on
        if f.sysids:
            who += ", UAV " + ", ".join(str(s) for s in f.sysids)
        name = f"fault {i} ({f.kind}, {who})"
        until = "to the end" if f.end_s >= never_s else f"until {f.end_s:g} s"
        marks.append(FaultMark(f.start_s, f"{name} opens, {until}", True))
        if f.end_s < never_s:
            marks.append(FaultMark(f.end_s, f"{name} closes", False))
    return sorted(marks, key=lambda m: (m.t_s, m.opens))


@dataclass(frozen=True)
class SceneBatch:
    """The frames that came since the last batch, in frame order.

    Shapes: T frames, n UAVs (leader first, ``sysids``); every length is m.
    """

    sysids: tuple[int, ...]
    frame: NDArray[np.int64]
    t_s: F64
    #: every UAV's true position, from the origin (T, n, 3) and from the leader (T, n, 3)
    truth_track: F64
    truth_formation: F64
    #: the leader's fix from its true position, east/north/up (T, 3): NaN without a fix
    fix_formation: F64
    #: the fix from the origin (T, 3), NaN without a fix
    fix_track: F64
    sigma_h_m: F64
    sigma_v_m: F64
    #: the horizontal error and its 1- and 3-sigma band; NaN without a fix
    err_h_m: F64
    err_v_m: F64
    available: NDArray[np.bool_]
    #: member slots of the frame whose beacon the leader did not get
    lost_slots: NDArray[np.int64]
    #: fixes over frames so far, after each frame
    availability: F64
    #: each member's reported position from the leader's truth (sysid -> (times, (k, 3)))
    reported: dict[int, tuple[F64, F64]]
    #: the fault windows that opened or closed in this batch's span
    marks: list[FaultMark]


#: the formation's truth: sim times (T,) to every UAV's ECEF position (T, n, 3), leader first
Truth = Callable[[F64], F64]


@dataclass
class Scene:
    """Collects rows and frames; :meth:`take` gives what came since the last take."""

    truth: Truth
    sysids: tuple[int, ...]
    #: latitude and longitude (deg) and height (m) of the track's origin
    origin: tuple[float, float, float]
    dialect: Dialect
    members: int
    marks: Sequence[FaultMark] = ()
    _rows: list[FixRow] = field(default_factory=list)
    _beacons: list[Beacon] = field(default_factory=list)
    _frames: int = 0
    _fixes: int = 0
    _marks_sent: int = 0
    _decoder: Decoder | None = None

    def __post_init__(self) -> None:
        self._decoder = Decoder(self.dialect)

    def add_rows(self, rows: Iterable[FixRow]) -> None:
        self._rows.extend(rows)

    def add_frames(self, records: Iterable[tuple[float, bytes]]) -> None:
        """Frames the ground received (the tlog's records): the members' beacons are kept."""
        assert self._decoder is not None
        for _, raw in records:
            for ev in self._decoder.decode(raw):
                if isinstance(ev, Beacon):
                    self._beacons.append(ev)

    def enu(self, ecef: F64) -> F64:
        """ECEF points (..., 3) as east/north/up (..., 3) m from the origin."""
        return ecef2local_enu(ecef, *self.origin)

    def take(self) -> SceneBatch | None:
        """What came since the last take, or None when no row came."""
        if not self._rows:
            return None
        rows = sorted(self._rows, key=lambda r: r.frame)
        beacons, self._rows, self._beacons = self._beacons, [], []
        t = np.array([r.t_s for r in rows])
        truth = self.truth(t)
        # the leader's truth as the ground got it (the row's): the fix's error is the
        # monitor's, to the bit of the leader's own track
        truth[:, 0] = [(r.true_x_m, r.true_y_m, r.true_z_m) for r in rows]
        track = self.enu(truth)
        leader = track[:, :1, :]
        fix = self.enu(np.array([[r.x_m, r.y_m, r.z_m] for r in rows]))
        available = np.array([r.available for r in rows], dtype=bool)
        fix[~available] = np.nan
        err_e = np.array([r.err_e_m for r in rows])
        err_n = np.array([r.err_n_m for r in rows])
        err_u = np.array([r.err_u_m for r in rows])
        fixes = self._fixes + np.cumsum(available)
        frames = self._frames + np.arange(1, len(rows) + 1)
        self._fixes, self._frames = int(fixes[-1]), int(frames[-1])
        nan_unless = np.where(available, 1.0, np.nan)
        t_end = float(t[-1])
        marks = [m for m in self.marks[self._marks_sent :] if m.t_s <= t_end]
        self._marks_sent += len(marks)
        return SceneBatch(
            sysids=self.sysids,
            frame=np.array([r.frame for r in rows], dtype=np.int64),
            t_s=t,
            truth_track=track,
            truth_formation=track - leader,
            fix_formation=fix - leader[:, 0, :],
            fix_track=fix,
            sigma_h_m=np.array([r.sigma_h_m for r in rows]) * nan_unless,
            sigma_v_m=np.array([r.sigma_v_m for r in rows]) * nan_unless,
            err_h_m=np.sqrt(err_e * err_e + err_n * err_n) * nan_unless,
            err_v_m=np.abs(err_u) * nan_unless,
            available=available,
            lost_slots=np.array(
                [lost_slots(self.members, r.members_heard) for r in rows], dtype=np.int64
            ),
            availability=fixes / frames,
            reported=self._reported(beacons),
            marks=marks,
        )

    def _reported(self, beacons: list[Beacon]) -> dict[int, tuple[F64, F64]]:
        out: dict[int, tuple[F64, F64]] = {}
        if not beacons:
            return out
        t = np.array([b.t_tx_ps / PS_PER_S for b in beacons])
        leader = self.enu(self.truth(t)[:, 0])
        where = self.enu(np.array([b.position for b in beacons], dtype=float)) - leader
        ids = np.array([b.sysid for b in beacons])
        for s in sorted(set(ids.tolist())):
            pick = ids == s
            out[int(s)] = (t[pick], where[pick])
        return out


class Sink(Protocol):
    """Where batches go (ground/outputs/rerun_view.py's RerunView)."""

    def send(self, batch: SceneBatch) -> None: ...

    def close(self) -> None: ...


@dataclass
class LiveView:
    """A scene and its sink: the ground adds what it stores, and flushes when it likes."""

    scene: Scene
    sink: Sink
    frames_sent: int = 0

    def add(self, rows: Iterable[FixRow], frames: Iterable[tuple[float, bytes]]) -> None:
        self.scene.add_rows(rows)
        self.scene.add_frames(frames)

    def flush(self) -> None:
        batch = self.scene.take()
        if batch is not None:
            self.sink.send(batch)
            self.frames_sent += len(batch.t_s)

    def close(self) -> None:
        self.flush()
        self.sink.close()
