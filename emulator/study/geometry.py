"""The geometry study: how well each measurement set can position the leader, along the flight.

For every epoch of the flight the Cramér-Rao bound of the leader's east,
north and up position (:mod:`emulator.fix.snapshot.bounds`) for one-way and two-way
ranging, with and without a baro height; and, for the formation at the
start, what would help: the leader inside the formation (a pair of members
mirrored through it) or the members stacked in height. Numbers from the
bound, not from a solver: a solver can at best reach them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.fix.snapshot.bounds import CONFIGURATIONS, Configuration, enu_sigma
from emulator.truth.geodesy import enu_rotation
from emulator.truth.portable import dot, matmul, norm
from emulator.truth.trajectory import FlightTruth

__all__ = ["Variant", "along_flight", "formation_variants"]

F64 = NDArray[np.float64]

#: The height staggers tried, m: members alternately up and down by this much.
STAGGERS_M = (150.0, 300.0)


def along_flight(
    truth: FlightTruth, range_sigma_m: float, configs: tuple[Configuration, ...] = CONFIGURATIONS
) -> dict[str, F64]:
    """The bound (T, 3) east, north, up of each configuration at every epoch of ``truth``."""
    leader, members = truth.position[:, 0], truth.position[:, 1:]
    return {c.name: enu_sigma(members, leader, c, range_sigma_m) for c in configs}


@dataclass(frozen=True)
class Variant:
    """A formation the leader could fly in, and its bound per configuration."""

    name: str
    members: F64  # (n, 3) ECEF m
    sigma_enu_m: dict[str, F64]  # configuration name -> (3,) east, north, up


def _variant(
    name: str, leader: F64, members: F64, range_sigma_m: float, configs: tuple[Configuration, ...]
) -> Variant:
    return Variant(
        name, members, {c.name: enu_sigma(members, leader, c, range_sigma_m) for c in configs}
    )


def formation_variants(
    leader: F64,
    members: F64,
    range_sigma_m: float,
    configs: tuple[Configuration, ...] = CONFIGURATIONS,
) -> list[Variant]:
    """The formation as flown, every pair of members mirrored through the leader, staggers.

    ``leader`` (3,) and ``members`` (n, 3) ECEF m, at one epoch. A mirrored member
    keeps its height and its distance to the leader (its east and north offsets
    negated), so the formation stays inside the paper's 300-1000 m.
    """
    rot = enu_rotation(leader)  # rows east, north, up
    offsets = matmul(members - leader, rot.T)  # (n, 3) ENU
    out = [_variant("as flown", leader, members, range_sigma_m, configs)]
    for pair in itertools.combinations(range(len(members)), 2):
        moved = offsets.copy()
        moved[list(pair), :2] *= -1.0
        label = "members " + " and ".join(str(i + 1) for i in pair) + " ahead (mirrored)"
        out.append(_variant(label, leader, leader + matmul(moved, rot), range_sigma_m, configs))
    # the two sides of the formation: across the mean direction to the members
    back = offsets[:, :2].mean(axis=0)
    across = np.array([back[1], -back[0]]) / norm(back)
    side = np.where(dot(offsets[:, :2], across) >= 0.0, 1.0, -1.0)
    alternate = np.where(np.arange(len(members)) % 2 == 0, 1.0, -1.0)
    for dz in STAGGERS_M:
        for label, sign in (
            ("one side up, one down", side),
            ("alternately up and down", alternate),
        ):
            moved = offsets.copy()
            moved[:, 2] += dz * sign
            name = f"heights +-{dz:g} m, {label}"
            out.append(_variant(name, leader, leader + matmul(moved, rot), range_sigma_m, configs))
    return out
