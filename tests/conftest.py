from __future__ import annotations

import pytest

from emulator.scenario import Scenario, load_scenario
from emulator.trajectory import FormationFlight


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return load_scenario()


@pytest.fixture(scope="session")
def flight(paper: Scenario) -> FormationFlight:
    return FormationFlight(paper)
