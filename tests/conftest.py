from __future__ import annotations

import os
import socket
from contextlib import ExitStack

import numpy as np
import pytest
from hypothesis import settings

from emulator.plan.scenario import Scenario, load_scenario
from emulator.truth.trajectory import FormationFlight
from protocol.dialect import Dialect, load_dialect
from protocol.ports import clock_port, ground_port, uav_port

# property tests: the same examples on every machine and every run (a failure found once
# is found again where it is cloned), and no deadline (nothing depends on this
# machine's speed); HYPOTHESIS_PROFILE=explore draws new examples each run
settings.register_profile("repeatable", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

#: UAV sysids of the paper's scenario (the port layout needs their ports and the ground's)
PAPER_SYSIDS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return load_scenario()


@pytest.fixture(scope="session")
def flight(paper: Scenario) -> FormationFlight:
    return FormationFlight(paper)


@pytest.fixture(scope="session")
def dialect() -> Dialect:
    return load_dialect()


def free_udp_port() -> int:
    """A UDP port the OS says is free on loopback now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_base_port(sysids: tuple[int, ...] = PAPER_SYSIDS, tries: int = 50) -> int:
    """A base port whose whole port layout (UAVs, ground, clock, and one for a GCS) is free now.

    Asks the OS for a free port and checks that every port of the layout
    binds; two checkouts testing at once get different bases.
    """
    for _ in range(tries):
        base = free_udp_port() - ground_port(0)
        if base < 1024 or clock_port(base) > 65535:
            continue
        ports = [uav_port(base, s) for s in sysids]
        ports += [ground_port(base), clock_port(base), gcs_port(base)]
        with ExitStack() as stack:
            try:
                for p in ports:
                    s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                    s.bind(("127.0.0.1", p))
            except OSError:
                continue
        return base
    raise RuntimeError("no free block of UDP ports on loopback")


def gcs_port(base: int) -> int:
    """Where a test's GCS listens: inside the block checked by free_base_port."""
    return ground_port(base) - 1


@pytest.fixture
def base_port() -> int:
    return free_base_port()


@pytest.fixture(scope="session")
def paper_flight(flight: FormationFlight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's whole flight at 10 Hz: leader, members, and their exact pseudo-ranges."""
    truth = flight.states(flight.times(10.0))
    leader, members = truth.position[:, 0], truth.position[:, 1:]
    rho = np.linalg.norm(members - leader[:, None], axis=-1) + 1234.5
    return leader, members, rho
