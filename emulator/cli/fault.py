"""`tsitl fault`: runtime faults from the command line, over MAVLink.

Sends COMMAND_LONG MAV_CMD_INJECT_FAILURE or PARAM_SET / PARAM_REQUEST_LIST to
one UAV, directly to its port or through the ground (which routes by
target_system), and prints the COMMAND_ACK or PARAM_VALUE answers. A client
of the protocol like any GCS: it uses the project's codec, not mavutil.
"""

from __future__ import annotations

import argparse
import socket
import time
from typing import Any

from emulator.node.commands import PARAMS
from protocol.codec import Decoder, Encoder, param_name, same_float32
from protocol.dialect import Dialect, load_dialect
from protocol.events import Other
from protocol.mav import (
    FAILURE_TYPES,
    FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
    MAV_CMD_INJECT_FAILURE,
    MAV_PARAM_TYPE_REAL32,
    MAV_RESULTS,
)
from protocol.ports import ground_port, instance_base_port, uav_port
from protocol.signing import Signing, load_key, timestamp_10us

__all__ = ["run_fault"]

GCS_SYSID = 255
#: why a signed run refused an unsigned command (tsitl up signs by default)
SIGNED_ONLY = "a signed run takes signed commands: --signing-key RUN_DIR/signing.key"


def _messages(m: Dialect, args: argparse.Namespace) -> tuple[list[Any], str]:
    if args.action == "link":
        cmd = m.MAVLink_command_long_message(
            args.sysid, 1, MAV_CMD_INJECT_FAILURE, 0,
            FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, FAILURE_TYPES[args.type], 0, 0, 0, 0, 0,
        )  # fmt: skip
        return [cmd], "COMMAND_ACK"
    if args.action == "set":
        if args.name not in PARAMS:
            raise ValueError(f"unknown parameter {args.name!r}; known: {', '.join(PARAMS)}")
        msg = m.MAVLink_param_set_message(
            args.sysid, 1, args.name.encode(), args.value, MAV_PARAM_TYPE_REAL32
        )
        return [msg], "PARAM_VALUE"
    return [m.MAVLink_param_request_list_message(args.sysid, 1)], "PARAM_VALUE"


def _set_result(args: argparse.Namespace, name: str, echoed: float) -> int:
    """0 when the UAV took the value; 1, with the reason it kept another, when not."""
    low, high = PARAMS[args.name]
    in_range = low <= args.value <= high
    # SIM_CLK_STEP reads back the sum of the steps: judge it by its range
    took = in_range if name == "SIM_CLK_STEP" else same_float32(echoed, args.value)
    if took:
        return 0
    if not in_range:
        why = f"(allowed {low:g}..{high:g})"
    elif args.signing_key_file is None:
        # a signed run answers an unsigned PARAM_SET with the value it keeps
        why = f"({SIGNED_ONLY})"
    else:
        why = "(the key is not the run's, or the UAV refused it: see its log)"
    print(
        f"tsitl fault: uav {args.sysid} refused {name} = {args.value:g} {why}; it stays {echoed:g}"
    )
    return 1


#: HEARTBEAT of a ground station: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID = 6, 8


def run_fault(args: argparse.Namespace) -> int:
    base = instance_base_port(args.base_port, args.instance)
    direct = uav_port(base, args.sysid)
    port = ground_port(base) if args.via == "ground" else direct
    dialect = load_dialect()
    msgs, answer = _messages(dialect, args)
    signing = None
    if args.signing_key_file is not None:
        signing = Signing(
            load_key(args.signing_key_file), timestamp_10us=timestamp_10us(time.time())
        )
    encoder = Encoder(dialect, GCS_SYSID, signing=signing)
    dec = Decoder(dialect, signing=signing)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("0.0.0.0", 0))
        # a HEARTBEAT first: the ground streams the answers to a GCS that sent one
        hello = dialect.MAVLink_heartbeat_message(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        sock.sendto(encoder.encode([Other(GCS_SYSID, hello)]), (args.host, port))
        sock.sendto(encoder.encode([Other(GCS_SYSID, msg) for msg in msgs]), (args.host, port))
        deadline = time.time() + args.timeout
        got = 0
        while time.time() < deadline:
            sock.settimeout(max(0.01, deadline - time.time()))
            try:
                data = sock.recv(65535)
            except TimeoutError:
                break
            for ev in dec.decode(data):
                if not isinstance(ev, Other) or ev.sysid != args.sysid:
                    continue
                msg = ev.msg
                if msg.get_type() != answer:
                    continue
                got += 1
                if answer == "COMMAND_ACK":
                    result = MAV_RESULTS.get(msg.result, msg.result)
                    hint = ""
                    if msg.result != 0 and signing is None:
                        hint = f" ({SIGNED_ONLY})"
                    print(f"uav {args.sysid}: command {msg.command} {result}{hint}")
                    return 0 if msg.result == 0 else 1
                name = param_name(msg.param_id)
                print(f"uav {args.sysid}: {name} = {msg.param_value:g}")
                if args.action == "set":
                    return _set_result(args, name, float(msg.param_value))
                if got >= msg.param_count:
                    return 0
    if got:
        return 0
    print(f"tsitl fault: no {answer} from uav {args.sysid} within {args.timeout} s")
    return 1
