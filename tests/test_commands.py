"""emulator/node/commands.py: MAVLink commands and parameters to a UAV."""

from __future__ import annotations

import pytest

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.faults import RuntimeFaults
from emulator.devices.navigation import MemberNavigation
from emulator.node.commands import CommandHandler
from emulator.node.vehicle import MessageRates
from protocol.dialect import Dialect


def test_command_handler_answers_and_denies(dialect: Dialect) -> None:
    m = dialect
    link = RuntimeFaults()
    clock = ClockModel(ClockConfig())
    rates = MessageRates(0.1, {})
    h = CommandHandler(dialect, 3, link, clock, MemberNavigation(0.0, "fixed", 0, 3), rates)
    ack = h.handle(m.MAVLink_command_long_message(3, 1, 420, 0, 105, 1, 0, 0, 0, 0, 0), 1.0)
    assert ack[0].get_type() == "COMMAND_ACK" and ack[0].result == 0 and link.failure == 1
    denied = h.handle(m.MAVLink_command_long_message(3, 1, 420, 0, 999, 1, 0, 0, 0, 0, 0), 1.0)
    assert denied[0].result == 2 and link.failure == 1  # unknown unit: denied, nothing changed
    h.handle(m.MAVLink_command_long_message(3, 1, 420, 0, 105, 0, 0, 0, 0, 0, 0), 1.0)
    assert link.failure == 0  # OK clears
    assert h.handle(m.MAVLink_command_long_message(4, 1, 420, 0, 105, 1, 0, 0, 0, 0, 0), 1.0) == []
    names = [p.param_id for p in h.handle(m.MAVLink_param_request_list_message(3, 1), 1.0)]
    assert names == ["SIM_CLK_PPM", "SIM_CLK_STEP", "SIM_JAM_LOSS", "SIM_JAM_NOISE", "SIM_NAV_K"]
    v = h.handle(m.MAVLink_param_set_message(3, 1, b"SIM_JAM_LOSS", 0.25, 9), 1.0)
    assert v[0].param_value == pytest.approx(0.25) and link.loss == 0.25
    v = h.handle(m.MAVLink_param_set_message(3, 1, b"SIM_JAM_LOSS", -0.5, 9), 1.0)
    assert v[0].param_value == pytest.approx(0.25) and link.loss == 0.25  # refused, echoed
    h.handle(m.MAVLink_param_set_message(3, 1, b"SIM_CLK_PPM", 2.0, 9), 10.0)
    assert clock.offset_s(11.0) == pytest.approx(2e-6, rel=1e-9)
