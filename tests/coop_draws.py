"""Draws shared by the cooperative estimators' tests (made once a session)."""

from __future__ import annotations

import functools

import numpy as np

from emulator import FormationFlight
from emulator.plan.scenario import load_scenario
from emulator.study import cooperative as coop
from emulator.study import cooperative_bounds as bounds

KEEP = (4, 5)  # the two members that keep their GNSS in these tests


@functools.cache
def paper_flight() -> FormationFlight:
    return FormationFlight(load_scenario())


def jammed(keep: tuple[int, ...] = KEEP, start_s: float = 5.0) -> coop.GnssJammer:
    sysids = paper_flight().states([0.0]).sysids
    return coop.jam_all_but(sysids, keep, start_s)


@functools.cache
def exact() -> coop.Draw:
    """20 s of exact data, three UAVs losing GNSS at 5 s."""
    setup = coop.CoopSetup(jammers=(jammed(),), duration_s=20.0, seeds=2, exact=True)
    return coop.draw(paper_flight(), setup)


@functools.cache
def noisy() -> tuple[coop.CoopSetup, coop.Draw, np.ndarray, coop.MotionBound]:
    """40 s, 6 draws, k = 0.5 white, three UAVs losing GNSS at 5 s, and the bounds."""
    setup = coop.CoopSetup(jammers=(jammed(),), duration_s=40.0, seeds=6)
    d = coop.draw(paper_flight(), setup)
    return setup, d, bounds.snapshot_bound(d, setup), bounds.motion_bound(d, setup)
