"""`tsitl replay`: a recorded flight through the leader's flight software again, offline.

A run's ``flight.tlog`` holds every frame the ground received from the UAVs,
the members' RANGING_BEACON and SIM_TRUTH included. Replay builds the leader
(the run's scenario and seed, the method of the recording or another) and
the ground on the in-memory network, and a source that sends the leader
those recorded member frames at the instants they were sent (their own
timestamps), then writes a new run directory: metrics, summary, plots, its
own tlog. No sockets, as fast as the CPU allows.

Any tlog of the run will do (``tlog=``): one a GCS recorded on its output
port, MAVProxy's ``--logfile`` for instance, holds the members' beacons and
truth when the ground forwarded them (``tsitl up --forward-ranging``); its
wall-clock stamps do not matter, each frame is sent at its own timestamp.

With the recording's method the replay's digest is the recording's: the
leader's radio, clock and sensors come from the same seed, and the members'
reports are the recorded ones. Another method is how to compare estimators
on one recorded flight. What a recording does not hold is not replayed:
runtime faults set over MAVLink during the run (their effect on the members'
own frames is in the recording; on the leader's radio it is not).
"""

from __future__ import annotations

import hashlib
import logging
import sqlite3
import time
from pathlib import Path
from typing import Any

from emulator.fix.registry import names
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import SimulateOptions
from emulator.runtime.run.rundir import claim, find_run
from ground.core.tlog import read_tlog_checked
from ground.outputs.report import write_summary
from ground.service import GroundService
from protocol.codec import Decoder
from protocol.dialect import load_dialect
from protocol.events import Beacon, Truth
from protocol.ports import Address
from protocol.units import PS_PER_S

__all__ = ["RecordedMembers", "recorded_options", "replay"]

log = logging.getLogger(__name__)


class RecordedMembers:
    """A sans-I/O node that sends one member's recorded frames to the leader, each at its
    time (it sits at that member's address: the leader takes a sysid from its own only)."""

    def __init__(self, frames: list[tuple[float, bytes]], leader: Address) -> None:
        self._frames = sorted(frames, key=lambda tf: tf[0])
        self._next = 0
        self._leader = leader
        self._out: list[tuple[Address, bytes]] = []
        self.done = not self._frames

    def next_timer(self) -> float | None:
        return self._frames[self._next][0] if self._next < len(self._frames) else None

    def handle_timer(self, now_s: float) -> None:
        while self._next < len(self._frames) and self._frames[self._next][0] <= now_s:
            self._out.append((self._leader, self._frames[self._next][1]))
            self._next += 1
        self.done = self._next >= len(self._frames)

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        """The leader's answers and beacons are not for a recording."""

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        out, self._out = self._out, []
        return out


def recorded_options(source: Path, **overrides: Any) -> SimulateOptions:
    """The options that made the run in ``source`` (its store's run table), overridden.

    A recording from elsewhere runs nothing it names by itself: its method is
    imported only if it is a built-in (or an installed entry point), else only when
    ``--method`` names it; its scenario must be the file it was flown with (its
    SHA-256), else ``--scenario`` names the file to replay with.
    """
    store = find_run(source) / "metrics.sqlite"
    with sqlite3.connect(store) as db:
        row = db.execute(
            "SELECT scenario_path, scenario_sha256, seed, method, start_s, duration_s FROM run"
        ).fetchone()
        try:
            (align,) = db.execute("SELECT align FROM run").fetchone() or (None,)
        except sqlite3.OperationalError:  # a store from before align was recorded
            align = None
    if row is None:
        raise ValueError(f"{store}: its run table is empty")
    scenario, sha256, seed, method, start_s, duration_s = row
    values: dict[str, Any] = {
        "scenario": Path(scenario),
        "seed": int(seed),
        "method": str(method),
        "start_s": float(start_s),
        "duration_s": None if duration_s is None else float(duration_s),
        "align": None if align is None else bool(align),
    }
    given = {k: v for k, v in overrides.items() if v is not None}
    if "method" not in given and str(method) not in names():
        raise ValueError(
            f"{source}: the recording's method {method!r} is a plug-in; replay imports one "
            f"only when --method names it (--method {method} to run it)"
        )
    if "scenario" not in given:
        _check_scenario(Path(scenario), str(sha256))
    values.update(given)
    if not Path(values["scenario"]).exists():
        raise ValueError(f"--scenario: the recording's scenario {values['scenario']} is gone")
    return SimulateOptions(**values)


def _check_scenario(path: Path, sha256: str) -> None:
    """The recording's scenario file, unchanged since it was flown (else a ValueError)."""
    if not path.exists():
        raise ValueError(f"--scenario: the recording's scenario {path} is gone")
    now = hashlib.sha256(path.read_bytes()).hexdigest()
    if now != sha256:
        raise ValueError(
            f"{path} has changed since the recording (SHA-256 {now[:16]}, recorded "
            f"{sha256[:16]}): --scenario {path} replays with it as it is now"
        )


def _member_frames(
    records: list[tuple[float, bytes]], members: frozenset[int]
) -> dict[int, list[tuple[float, bytes]]]:
    """The members' beacons and truth by sysid, each at the instant it was sent."""
    decoder = Decoder(load_dialect())
    out: dict[int, list[tuple[float, bytes]]] = {}
    for _, raw in records:
        for ev in decoder.decode(raw):
            if ev.sysid not in members:
                continue
            if isinstance(ev, Beacon):
                out.setdefault(ev.sysid, []).append((ev.t_tx_ps / PS_PER_S, raw))
            elif isinstance(ev, Truth):
                out.setdefault(ev.sysid, []).append((ev.t_ps / PS_PER_S, raw))
    return out


def _check_times(
    tlog: Path, frames: dict[int, list[tuple[float, bytes]]], layout: RunLayout
) -> None:
    """Every record within the run's span (a record at t = 2^62 ps would never end)."""
    lo, hi = layout.leader.frames(layout.flight).start, layout.leader.frames(layout.flight).stop
    first_s = lo * layout.ground.frame_s - 1.0
    last_s = hi * layout.ground.frame_s + layout.ground.deadline_s + 1.0
    for sysid, own in frames.items():
        for t, _ in own:
            if not first_s <= t <= last_s:
                raise ValueError(
                    f"{tlog}: member {sysid}'s record at sim {t:.6g} s is outside the run "
                    f"({first_s:.6g}..{last_s:.6g} s)"
                )


def replay(
    source: Path, opts: SimulateOptions, tlog: Path | None = None, *, progress: bool = False
) -> dict[str, Any]:
    """Replay ``tlog`` (default ``source``'s flight.tlog) through the leader of ``opts``;
    the new run's summary. ``progress``: the ground's live table while it runs."""
    source = find_run(source)  # a demo's directory: its flight/
    if tlog is None:
        tlog = source / "flight.tlog"
        if not tlog.exists():
            raise ValueError(f"{source}: no flight.tlog to replay")
    elif not tlog.is_file():
        raise ValueError(f"--tlog {tlog}: no such file")
    t0 = time.perf_counter()
    layout = RunLayout.of(opts)
    scenario, peers = layout.scenario, layout.peers
    dialect = load_dialect()
    members = frozenset(m.sysid for m in scenario.members)
    records, cut = read_tlog_checked(tlog)
    frames = _member_frames(records, members)
    _check_times(tlog, frames, layout)
    if not frames:
        raise ValueError(
            f"{tlog}: no member RANGING_BEACON or SIM_TRUTH to replay (a GCS's recording "
            "holds them only when the ground forwards them: tsitl up --forward-ranging)"
        )
    leader = scenario.leader.sysid
    net, _, ground = layout.in_memory(dialect, uavs=[leader], signed=False)
    for sysid, own in sorted(frames.items()):
        net.add(peers.uav(sysid), RecordedMembers(own, peers.uav(leader)))
    run_dir = claim(opts.run_dir, overwrite=opts.overwrite)
    with GroundService(ground, run_dir, layout.record, progress=progress) as service:
        while net.step():
            service.pump(net.now_s)
        summary = service.finish()
    wall = time.perf_counter() - t0
    flown = float(summary.get("frames", 0)) * scenario.tdma.frame_ms / 1000.0
    summary["replay_sim_s_per_wall_s"] = flown / wall if wall > 0 else float("inf")
    summary["replayed_from"] = str(tlog)
    if cut:
        said = f"{tlog}: its last {cut} bytes are a cut-off record (the run was killed?)"
        log.warning("%s", said)
        summary["warnings"] = [*summary.get("warnings", []), said]
    write_summary(summary, run_dir / "summary.json")
    log.info("replayed %s: %.0f sim s in %.1f wall s", source, flown, wall)
    return summary
