"""Runtime faults seen by the ground: MAVLink commands it routed and the UAVs accepted.

A GCS (or `tsitl fault`) sends MAV_CMD_INJECT_FAILURE or PARAM_SET of a SIM_*
parameter through the ground; the UAV answers with COMMAND_ACK or
PARAM_VALUE. When the answer says it took the change, the change opens a
window (a link failure other than OK, a parameter set to a non-zero value)
or closes the open one of that UAV and name; SIM_CLK_STEP is an instant.
The summary reports them beside the scenario's fault windows. Commands sent
straight to a UAV's port bypass the ground and are not seen here; a clock
step is recorded when answered, taken or not (its echo is the sum of the
steps, which cannot tell).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.codec import param_name, same_float32
from protocol.mav import FAILURE_TYPES, MAV_CMD_INJECT_FAILURE, MAV_RESULT_ACCEPTED

__all__ = ["RuntimeFaultLog", "RuntimeWindow"]

FAILURE_NAMES = {value: name for name, value in FAILURE_TYPES.items()}
_INSTANT = "SIM_CLK_STEP"


@dataclass
class RuntimeWindow:
    sysid: int
    name: str  # "link" or the parameter
    value: str
    start_s: float
    end_s: float | None = None


class RuntimeFaultLog:
    """Pairs routed commands with their answers; keeps the windows they open."""

    def __init__(self) -> None:
        self.windows: list[RuntimeWindow] = []
        self._asked: dict[tuple[int, str], float] = {}  # (sysid, name) -> value asked

    def routed(self, msg: Any, sysids: tuple[int, ...]) -> None:
        """A command the ground forwards to ``sysids``."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and msg.command == MAV_CMD_INJECT_FAILURE:
            for s in sysids:
                self._asked[(s, "link")] = float(round(msg.param2))
        elif kind == "PARAM_SET":
            name = param_name(msg.param_id)
            if name.startswith("SIM_"):
                for s in sysids:
                    self._asked[(s, name)] = float(msg.param_value)

    def answered(self, sysid: int, msg: Any, now_s: float) -> None:
        """A UAV's COMMAND_ACK or PARAM_VALUE at sim time ``now_s``."""
        kind = msg.get_type()
        if kind == "COMMAND_ACK" and msg.command == MAV_CMD_INJECT_FAILURE:
            asked = self._asked.pop((sysid, "link"), None)
            if asked is not None and msg.result == MAV_RESULT_ACCEPTED:
                self._change(sysid, "link", FAILURE_NAMES.get(int(asked), str(asked)), now_s)
        elif kind == "PARAM_VALUE":
            name = param_name(msg.param_id)
            asked = self._asked.pop((sysid, name), None)
            if asked is None:
                return
            # the echo is the value kept: equal to what was asked when taken (a clock
            # step echoes the sum of the steps, so it is taken when in range)
            took = same_float32(float(msg.param_value), asked)
            if took or name == _INSTANT:
                self._change(sysid, name, f"{asked:g}", now_s)

    def _change(self, sysid: int, name: str, value: str, now_s: float) -> None:
        for w in self.windows:
            if w.sysid == sysid and w.name == name and w.end_s is None:
                w.end_s = now_s
        if name == _INSTANT:
            self.windows.append(RuntimeWindow(sysid, name, value, now_s, now_s))
        elif value not in ("ok", "0"):
            self.windows.append(RuntimeWindow(sysid, name, value, now_s))

    def as_dicts(self, end_s: float) -> list[dict[str, Any]]:
        """The windows in the summary's fault-window form (open ones end at ``end_s``)."""
        return [
            {
                "index": f"runtime-{i}",
                "kind": f"runtime {w.name} {w.value}",
                "start_s": w.start_s,
                "end_s": end_s if w.end_s is None else w.end_s,
                "sysids": [w.sysid],
            }
            for i, w in enumerate(self.windows)
        ]
