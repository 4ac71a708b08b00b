"""What every UAV node shares: its TDMA slot, its codec, command handling, its outbox.

After aioquic: the shell calls ``receive_datagram(data, addr, now_s)`` and
``handle_timer(now_s)``, asks ``next_timer()`` and sends what
``datagrams_to_send()`` returns, ``(address, datagram)`` pairs. Time is passed
in (sim seconds); a node never touches a socket or a clock. A command's
answer goes back to the address it came from.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections import Counter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from emulator.devices.fault_plan import Jammer
from emulator.devices.faults import RuntimeFaults
from emulator.devices.navigation import MemberNavigation
from emulator.node.commands import STEERING, CommandHandler
from emulator.node.config import NodeConfig, schedule_of
from emulator.node.vehicle import MSG_HEARTBEAT, STATUS_MESSAGES, MessageRates
from emulator.truth.trajectory import FormationFlight
from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect
from protocol.events import Event, Other
from protocol.ports import Address, Peers
from protocol.signing import Signing
from protocol.units import PS_PER_S

__all__ = ["TdmaNode"]

log = logging.getLogger(__name__)


class TdmaNode(ABC):
    """A UAV in its TDMA slot: transmits once a frame, answers commands."""

    clock: ClockModel

    def __init__(
        self,
        config: NodeConfig,
        flight: FormationFlight,
        dialect: Dialect,
        peers: Peers,
        signing: Signing | None = None,
    ) -> None:
        self.config = config
        self.flight = flight
        self.peers = peers
        sc = config.scenario
        self.tdma = schedule_of(sc)
        self.index = sc.sysids.index(config.sysid)
        self._frame_ps = self.tdma.frame_ps
        self._slot_offset_ps = self.tdma.send_time_ps(0, config.sysid)
        self.frames = config.frames(flight)
        self.encoder = Encoder(dialect, config.sysid, signing=signing)
        self.decoder = Decoder(dialect, signing=signing, run_sysids=frozenset(peers.uavs))
        self.faults = RuntimeFaults()
        #: events not used, by reason (foreign sysid, an address not the sysid's, ...)
        self.rejected: Counter[str] = Counter()
        self.done = False
        #: frames that had passed when the process started
        self.skipped = 0
        self._dialect = dialect
        self._commands: CommandHandler | None = None
        self._out: list[tuple[Address, bytes]] = []
        #: events for one address not encoded yet: a run of sends to one address in one
        #: call (the leader's fix and its slot, at the same instant) is one datagram
        self._held: list[tuple[Address, list[Event]]] = []
        self._next_frame = self.frames.start  # next frame to transmit in
        self._joined = False
        #: the streams a GCS sees (and may set, but HEARTBEAT's): status once a second
        per_second = round(1.0 / self.tdma.frame_s)
        self.rates = MessageRates(
            self.tdma.frame_s, {**dict.fromkeys(STATUS_MESSAGES, per_second), **self._streams()}
        )
        #: sim span the device models tabulate: the run with a second either side
        self.span_s = (
            self.frames.start * self.tdma.frame_s - 1.0,
            self.frames.stop * self.tdma.frame_s + 1.0,
        )

    @property
    def navigation(self) -> MemberNavigation | None:
        """A member's navigation error model (None on the leader)."""
        return None

    @property
    def commands(self) -> CommandHandler:
        if self._commands is None:
            self._commands = CommandHandler(
                self._dialect,
                self.config.sysid,
                self.faults,
                self.clock,
                self.navigation,
                self.rates,
            )
        return self._commands

    # -- the sans-I/O interface -------------------------------------------------

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        self._release()
        out, self._out = self._out, []
        return out

    def next_timer(self) -> float | None:
        """Sim time (s) of the next timer, or None when nothing is left."""
        if self._next_frame < self.frames.stop:
            due = self._send_time_ps(self._next_frame)
            return max(due, self._hold_until_ps(self._next_frame, due)) / PS_PER_S
        return None

    def _hold_until_ps(self, frame: int, due_ps: int) -> int:
        """Until when the slot of ``frame`` (due at ``due_ps``) may wait for its input.

        The default is not at all. A member ranging two-way waits for the leader's
        beacon of the frame, whose receive time its own beacon reports: its send
        time is synthetic, so a datagram sent late in wall time is the same
        measurement, and over UDP the leader's beacon can come after the slot.
        """
        return due_ps

    def handle_timer(self, now_s: float) -> None:
        now_ps = round(now_s * PS_PER_S)
        if not self._joined:
            self._join(now_ps)
        while self._next_frame < self.frames.stop:
            due = self._send_time_ps(self._next_frame)
            if due > now_ps or self._hold_until_ps(self._next_frame, due) > now_ps:
                break
            self._transmit(self._next_frame)
            self._next_frame += 1
        self._on_timer(now_s)
        self.done = not self._busy()

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        events = self._from_their_addresses(self.decoder.decode(data), addr)
        replies = []
        for ev in events:
            if isinstance(ev, Other):
                if ev.unsigned:  # a GCS without the run's key: it may read, not steer
                    self.rejected["unsigned command"] += ev.msg.get_type() in STEERING
                replies += self.commands.handle(ev.msg, now_s, signed=not ev.unsigned)
        if replies:
            # to whoever sent the command: the ground (from a GCS) or a client
            self._send(addr, [Other(self.config.sysid, r) for r in replies])
        self._on_events(events, now_s)
        self.done = not self._busy()

    def _from_their_addresses(self, events: list[Event], addr: Address) -> list[Event]:
        """The events whose sysid is not one of the run's UAVs, or is and came from that
        UAV's planned address; the others are counted (``sysid from another address``)."""
        uavs = self.peers.uavs
        kept = [ev for ev in events if ev.sysid not in uavs or uavs[ev.sysid] == addr]
        if len(kept) != len(events):
            self.rejected["sysid from another address"] += len(events) - len(kept)
        return kept

    # -- for the roles ------------------------------------------------------------

    def _send(self, addr: Address, events: list[Event]) -> None:
        """Queue ``events`` for ``addr``: with the events queued just before for the same
        address, one datagram (encoded when the shell takes it, in order)."""
        if self._held and self._held[-1][0] == addr:
            self._held[-1][1].extend(events)
        else:
            self._held.append((addr, list(events)))

    def _release(self) -> None:
        """Encode what :meth:`_send` holds, in order, before anything else is encoded."""
        held, self._held = self._held, []
        for addr, events in held:
            self._out.append((addr, self.encoder.encode(events)))

    def _encode(self, events: list[Event]) -> bytes:
        """One datagram of ``events`` now (what is held goes first: sequence order)."""
        self._release()
        return self.encoder.encode(events)

    def _send_time_ps(self, frame: int) -> int:
        """``tdma.send_time_ps(frame, sysid)``, from the slot's offset in a frame."""
        return frame * self._frame_ps + self._slot_offset_ps

    def _join(self, now_ps: int) -> None:
        """Skip the slots too old to matter when (re)started into a running flight.

        Only slots whose beacons would reach the leader after its fix deadline
        are skipped: a start that is merely slow still sends them.
        """
        self._joined = True
        too_old = now_ps - round(self.config.fix_deadline_s * PS_PER_S)
        while (
            self._next_frame < self.frames.stop and self._send_time_ps(self._next_frame) < too_old
        ):
            self._next_frame += 1
            self.skipped += 1

    def _heartbeat_due(self, frame: int) -> bool:
        """HEARTBEAT in the first frame of every second (its rate is fixed)."""
        return self.rates.due(MSG_HEARTBEAT, frame)

    def _streams(self) -> dict[int, int]:
        """The role's own streams a GCS may set: message id -> default interval in frames."""
        return {}

    def jammer_positions(self, t_s: float) -> dict[int, NDArray[np.float64]]:
        """True positions of the radio jammers active at sim time ``t_s``, by fault index."""
        out: dict[int, NDArray[np.float64]] = {}
        sc = self.config.scenario
        for i, f in enumerate(sc.faults):
            if not isinstance(f, Jammer) or not f.active(t_s):
                continue
            if f.position_ecef_km is not None:
                out[i] = np.asarray(f.position_ecef_km) * 1e3
            else:
                k = sc.sysids.index(int(f.carrier_sysid or 0))
                out[i] = self.flight.states([min(t_s, self.flight.duration_s)]).position[0, k]
        return out

    def _status_due(self, frame: int) -> bool:
        """Whether any of ATTITUDE, VFR_HUD and SYS_STATUS goes in ``frame``."""
        return self.rates.any_due(STATUS_MESSAGES, frame)

    def _due_status(self, frame: int, messages: list[Any]) -> list[Event]:
        """The status ``messages`` whose stream is due in ``frame``, as events."""
        return [
            Other(self.config.sysid, x) for x in messages if self.rates.due(x.get_msgId(), frame)
        ]

    def _busy(self) -> bool:
        return self._next_frame < self.frames.stop

    @abstractmethod
    def _transmit(self, frame: int) -> None:
        """Queue this UAV's datagrams of ``frame`` (its slot has come)."""

    def _on_timer(self, now_s: float) -> None:  # noqa: B027 - a hook, empty by default
        """After the slots due at ``now_s`` were sent."""

    def _on_events(self, events: list[Event], now_s: float) -> None:  # noqa: B027 - a hook
        """Events of one received datagram (commands already answered)."""
