"""The MAVLink enum values the project uses (common.xml), in one place.

They are the standard's numbers, needed where no generated dialect module is at
hand (the fault state, the ground's runtime-fault log, `tsitl fault`).
"""

from __future__ import annotations

__all__ = [
    "CUSTOM_MODE_FORMATION",
    "FAILURE_TYPES",
    "FAILURE_TYPE_DELAYED",
    "FAILURE_TYPE_GARBAGE",
    "FAILURE_TYPE_INTERMITTENT",
    "FAILURE_TYPE_OFF",
    "FAILURE_TYPE_OK",
    "FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL",
    "FTP_ERR_FILE_NOT_FOUND",
    "FTP_OPCODES_END_SESSION",
    "FTP_OPCODE_ACK",
    "FTP_OPCODE_NAK",
    "HEARTBEAT_BASE_MODE",
    "MAVLINK_MSG_ID_AUTOPILOT_VERSION",
    "MAV_CMD_GET_MESSAGE_INTERVAL",
    "MAV_CMD_INJECT_FAILURE",
    "MAV_CMD_REQUEST_MESSAGE",
    "MAV_CMD_SET_MESSAGE_INTERVAL",
    "MAV_COMP_ID_ONBOARD_COMPUTER",
    "MAV_COMP_ID_TELEMETRY_RADIO",
    "MAV_PARAM_TYPE_REAL32",
    "MAV_RESULTS",
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_DENIED",
    "MAV_RESULT_UNSUPPORTED",
]

MAV_CMD_INJECT_FAILURE = 420
#: The component the ranging radio's beacons and the simulation's truth go out
#: under, with their own sequence (the ground never forwards them to a GCS).
MAV_COMP_ID_TELEMETRY_RADIO = 68
#: The leader's telemetric navigation (TELEMETRIC_FIX) goes out under this one, with
#: its own sequence: a GCS without the dialect skips those frames, and the autopilot
#: component's sequence it counts stays whole.
MAV_COMP_ID_ONBOARD_COMPUTER = 191
FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL = 105
FAILURE_TYPE_OK = 0
FAILURE_TYPE_OFF = 1
FAILURE_TYPE_GARBAGE = 3
FAILURE_TYPE_DELAYED = 6
FAILURE_TYPE_INTERMITTENT = 7
#: the failure types the emulator supports, by the name `tsitl fault link` takes
FAILURE_TYPES = {
    "ok": FAILURE_TYPE_OK,
    "off": FAILURE_TYPE_OFF,
    "intermittent": FAILURE_TYPE_INTERMITTENT,
    "garbage": FAILURE_TYPE_GARBAGE,
    "delayed": FAILURE_TYPE_DELAYED,
}
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAVLINK_MSG_ID_AUTOPILOT_VERSION = 148
#: HEARTBEAT of every UAV: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | AUTO_ENABLED | SAFETY_ARMED
HEARTBEAT_BASE_MODE = 1 | 4 | 128
#: HEARTBEAT.custom_mode: flying its place in the formation on a planned track (the one
#: mode here). 10 is the number of ArduPlane's AUTO, which pymavlink and MAVProxy read
#: from any fixed-wing HEARTBEAT, so they show "AUTO" (1 would be ArduPlane's CIRCLE)
CUSTOM_MODE_FORMATION = 10
#: MAVLink FTP: the NAK opcode and "file not found" (no parameter file here: a GCS
#: that asks for one falls back to PARAM_REQUEST_LIST at once, not after a timeout)
FTP_OPCODE_ACK, FTP_OPCODE_NAK = 128, 129
#: TerminateSession, ResetSessions: answered ACK (there is no session to end)
FTP_OPCODES_END_SESSION = (1, 2)
FTP_ERR_FILE_NOT_FOUND = 10
MAV_RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED"}
MAV_PARAM_TYPE_REAL32 = 9
