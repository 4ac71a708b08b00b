"""emulator/node/radio.py: the leader radio, truth in, measurements out."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.node.radio import LeaderRadio, RangeMeasurement, light_time
from protocol.events import Beacon, Truth
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S


def test_light_time_solves_for_the_moving_leader() -> None:
    v = np.array([86.1, 0.0, 0.0])

    def leader(t: np.ndarray) -> np.ndarray:
        return np.asarray(np.atleast_1d(t)[:, None] * v)

    radio = LeaderRadio(leader, ClockModel(ClockConfig()))
    p_tx = np.array([[-600.0, 0.0, 0.0]])
    tau = radio.arrival_delays(np.array([0.0]), p_tx)
    # |v tau + 600| = c tau  ->  tau = 600 / (c - v), the leader running away
    assert float(tau[0]) == pytest.approx(600.0 / (C_MPS - 86.1), rel=1e-12)
    # the one function, any receiver: a member's scalar track gives the same tau
    one, at = light_time(lambda dt: leader(np.atleast_1d(dt))[0], p_tx[0])
    assert float(one) == float(tau[0]) and at[0] == pytest.approx(86.1 * float(one))


def test_radio_hands_measurements_without_truth(paper: Scenario, flight: FormationFlight) -> None:
    clock = ClockModel(ClockConfig(offset_s=1e-6))
    radio = LeaderRadio(flight.leader_position, clock)
    t_ps = 10**11 + 21_000_000_000
    p = flight.states([t_ps / PS_PER_S]).position[0, 1]
    pair = (
        Beacon(2, 1, 1, t_ps, (1.0, 2.0, 3.0), 0.0),
        Truth(2, 1, t_ps, 0.0, tuple(p), (0.0, 0.0, 0.0), 0.0),
    )
    [m] = radio.receive([pair])  # type: ignore[list-item]
    assert isinstance(m, RangeMeasurement) and m.position == (1.0, 2.0, 3.0)
    rho = C_MPS * m.t_rx.minus(Instant(m.t_tx_ps))
    true_range = np.linalg.norm(flight.leader_position(np.array([0.121]))[0] - p)
    assert rho - true_range == pytest.approx(C_MPS * 1e-6, abs=0.01)  # range plus clock bias
