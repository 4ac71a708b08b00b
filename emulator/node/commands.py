"""Runtime faults over MAVLink: MAV_CMD_INJECT_FAILURE and SIM_* parameters.

Sans-I/O: :class:`CommandHandler` takes a UAV's incoming COMMAND_LONG and
PARAM_* messages and returns the replies (COMMAND_ACK, PARAM_VALUE); it
changes the node's :class:`~emulator.devices.faults.RuntimeFaults`, clock
and navigation error.

MAV_CMD_INJECT_FAILURE (420), param1 = FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
(105) jams that UAV's link; param2, the failure type:

- OK (0) clears it; OFF (1) silences the link;
- GARBAGE (3) corrupts every datagram (counted as malformed and dropped);
- DELAYED (6) delays the signal by 10 ns (a 3 m range bias on that link);
- INTERMITTENT (7) loses half the beacons.

Other units or types are answered MAV_RESULT_DENIED; other commands
MAV_RESULT_UNSUPPORTED, but MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION
(answered with it) and MAV_CMD_SET_MESSAGE_INTERVAL /
MAV_CMD_GET_MESSAGE_INTERVAL (the UAV's :class:`~emulator.node.vehicle.MessageRates`:
ACCEPTED and MESSAGE_INTERVAL with the interval granted, or DENIED for a
message it does not stream or whose rate is fixed). A MAVLink FTP request
gets a NAK at once (no files here), so a GCS asking for the parameter file
falls back to PARAM_REQUEST_LIST without waiting for a timeout.

Parameters (MAV_PARAM_TYPE_REAL32), see docs/EMULATOR.md ("Faults"):

| name | meaning | range |
|---|---|---|
| SIM_CLK_PPM | this UAV's clock runs that many ppm fast from now | -100..100 |
| SIM_CLK_STEP | write X: the clock jumps X microseconds now (reads the sum) | -1e6..1e6 |
| SIM_JAM_LOSS | loss probability of this UAV's link | 0..1 |
| SIM_JAM_NOISE | added range noise on this UAV's link, 1 sigma, m | 0..1000 |
| SIM_NAV_K | navigation error constant k of a member, m | 0..1000 |
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from emulator.devices.clock import ClockModel
from emulator.devices.faults import SUPPORTED_FAILURE_TYPES, RuntimeFaults
from emulator.devices.navigation import MemberNavigation
from emulator.node.vehicle import MessageRates
from protocol.codec import param_name
from protocol.dialect import Dialect
from protocol.mav import (
    FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
    FTP_ERR_FILE_NOT_FOUND,
    FTP_OPCODE_ACK,
    FTP_OPCODE_NAK,
    FTP_OPCODES_END_SESSION,
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_INJECT_FAILURE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_PARAM_TYPE_REAL32,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    MAVLINK_MSG_ID_AUTOPILOT_VERSION,
)

__all__ = ["PARAMS", "STEERING", "CommandHandler"]

#: what a GCS without the run's key may not do in a signed run
STEERING = frozenset({"COMMAND_LONG", "PARAM_SET"})

log = logging.getLogger(__name__)

#: name -> (low, high)
PARAMS: dict[str, tuple[float, float]] = {
    "SIM_CLK_PPM": (-100.0, 100.0),
    "SIM_CLK_STEP": (-1e6, 1e6),
    "SIM_JAM_LOSS": (0.0, 1.0),
    "SIM_JAM_NOISE": (0.0, 1000.0),
    "SIM_NAV_K": (0.0, 1000.0),
}


class CommandHandler:
    """Answers one UAV's fault commands and parameter traffic."""

    def __init__(
        self,
        dialect: Dialect,
        sysid: int,
        faults: RuntimeFaults,
        clock: ClockModel,
        navigation: MemberNavigation | None,
        rates: MessageRates,
    ) -> None:
        self.sysid = sysid
        self.faults = faults
        self.clock = clock
        self.navigation = navigation  # a member's; None on the leader
        self.rates = rates
        self._m = dialect

    def names(self) -> list[str]:
        return [n for n in PARAMS if n != "SIM_NAV_K" or self.navigation is not None]

    def value(self, name: str) -> float:
        if name == "SIM_CLK_PPM":
            return self.clock.runtime_ppm
        if name == "SIM_CLK_STEP":
            return self.clock.runtime_step_s * 1e6
        if name == "SIM_JAM_LOSS":
            return self.faults.loss
        if name == "SIM_JAM_NOISE":
            return self.faults.noise_m
        assert self.navigation is not None
        return self.navigation.k

    def _param_value(self, name: str) -> Any:
        names = self.names()
        return self._m.MAVLink_param_value_message(
            name.encode(),
            float(self.value(name)),
            MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
        )

    def _ack(self, command: int, result: int) -> Any:
        return self._m.MAVLink_command_ack_message(command, result)

    def handle(self, msg: Any, now_s: float, *, signed: bool = True) -> list[Any]:
        """Replies to one message addressed to this UAV (others: []).

        ``signed=False``: it came unsigned into a signed run (a GCS without the key):
        reads are answered; a command is answered MAV_RESULT_DENIED and a PARAM_SET
        with the value unchanged (STEERING).
        """
        if getattr(msg, "target_system", None) not in (0, self.sysid):
            return []
        if not signed and msg.get_type() in STEERING:
            if msg.get_type() == "COMMAND_LONG":
                return [self._ack(msg.command, MAV_RESULT_DENIED)]
            name = param_name(msg.param_id)
            return [self._param_value(name)] if name in self.names() else []
        handlers: dict[str, Callable[[Any, float], list[Any]]] = {
            "COMMAND_LONG": lambda m, _: self._command_long(m),
            "FILE_TRANSFER_PROTOCOL": lambda m, _: self._ftp(m),
            "PARAM_REQUEST_LIST": lambda _m, _t: [self._param_value(n) for n in self.names()],
            "PARAM_REQUEST_READ": lambda m, _: self._read(m),
            "PARAM_SET": lambda m, t: self._set(param_name(m.param_id), float(m.param_value), t),
        }
        handler = handlers.get(msg.get_type())
        return [] if handler is None else handler(msg, now_s)

    def _read(self, msg: Any) -> list[Any]:
        """PARAM_REQUEST_READ by name, else by index; nothing for neither."""
        names = self.names()
        name = param_name(msg.param_id)
        if name in names:
            return [self._param_value(name)]
        if 0 <= msg.param_index < len(names):
            return [self._param_value(names[msg.param_index])]
        return []

    def _command_long(self, msg: Any) -> list[Any]:
        if msg.command == MAV_CMD_REQUEST_MESSAGE:
            if round(msg.param1) == MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                return [self._ack(msg.command, MAV_RESULT_ACCEPTED), self._autopilot_version()]
            return [self._ack(msg.command, MAV_RESULT_UNSUPPORTED)]
        if msg.command in (MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._interval(msg)
        return [self._ack(msg.command, self._command(msg))]

    def _interval(self, msg: Any) -> list[Any]:
        """SET_MESSAGE_INTERVAL (param1 the id, param2 µs) or GET: the ACK, then the
        interval now in force as MESSAGE_INTERVAL."""
        msg_id = round(msg.param1) if math.isfinite(msg.param1) else -1
        if msg.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = self.rates.set(msg_id, float(msg.param2))
            log.info("uav %d: message %d interval %g us %s", self.sysid, msg_id, msg.param2,
                     "set" if ok else "denied")  # fmt: skip
        else:
            ok = self.rates.interval_us(msg_id) != 0
        if not ok:
            return [self._ack(msg.command, MAV_RESULT_DENIED)]
        interval = self._m.MAVLink_message_interval_message(msg_id, self.rates.interval_us(msg_id))
        return [self._ack(msg.command, MAV_RESULT_ACCEPTED), interval]

    def _autopilot_version(self) -> Any:
        """AUTOPILOT_VERSION: MAVLink 2 and parameters as floats; version 0.1.0; no vendor."""
        caps = 4 | 8192  # MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | MAVLINK2
        zeros = [0] * 8
        return self._m.MAVLink_autopilot_version_message(
            caps, 0x00010000, 0, 0, 0, zeros, zeros, zeros, 0, 0, self.sysid
        )

    def _ftp(self, msg: Any) -> list[Any]:
        """MAVLink FTP: there is no file system here. Ending a session (TerminateSession,
        ResetSessions) is ACKed, as there is none to end; anything else gets a NAK,
        file not found, at once."""
        request = bytes(msg.payload)
        seq = int.from_bytes(request[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2] = request[2]  # session
        reply[5] = request[3]  # the opcode answered
        if request[3] in FTP_OPCODES_END_SESSION:
            reply[3] = FTP_OPCODE_ACK
        else:
            reply[3] = FTP_OPCODE_NAK
            reply[4] = 1  # size: one error byte
            reply[12] = FTP_ERR_FILE_NOT_FOUND
        return [
            self._m.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            )
        ]

    def _command(self, msg: Any) -> int:
        if msg.command != MAV_CMD_INJECT_FAILURE:
            log.info("uav %d: command %d not supported", self.sysid, msg.command)
            return MAV_RESULT_UNSUPPORTED
        unit, ftype = round(msg.param1), round(msg.param2)
        if unit != FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL or ftype not in SUPPORTED_FAILURE_TYPES:
            log.info("uav %d: failure unit %d type %d denied", self.sysid, unit, ftype)
            return MAV_RESULT_DENIED
        self.faults.failure = ftype
        log.info("uav %d: link failure type %d", self.sysid, ftype)
        return MAV_RESULT_ACCEPTED

    def _set(self, name: str, value: float, now_s: float) -> list[Any]:
        if name not in self.names():
            log.info("uav %d: unknown parameter %r", self.sysid, name)
            return []
        low, high = PARAMS[name]
        if not (math.isfinite(value) and low <= value <= high):
            log.info("uav %d: %s = %g out of [%g, %g], kept", self.sysid, name, value, low, high)
            return [self._param_value(name)]  # the unchanged value tells the sender
        if name == "SIM_CLK_PPM":
            self.clock.set_ppm(now_s, value)
        elif name == "SIM_CLK_STEP":
            self.clock.step(now_s, value * 1e-6)
        elif name == "SIM_JAM_LOSS":
            self.faults.loss = value
        elif name == "SIM_JAM_NOISE":
            self.faults.noise_m = value
        else:
            assert self.navigation is not None
            self.navigation.k = value
        return [self._param_value(name)]
