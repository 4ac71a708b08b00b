"""The random streams of a run: one table, so that no two models share draws.

Every random draw of the emulator comes from a NumPy generator seeded by the
run's seed and a key naming its stream (NumPy's SeedSequence hashes the whole
key, so keys of different lengths or salts are independent streams). A
result depends on the seed only, never on the order in which frames or
processes happen to run.

| stream | key | draws |
|---|---|---|
| member navigation error, fixed | (seed, sysid) | one 3-vector per run |
| member navigation error, white | (seed, sysid, frame) | one 3-vector per frame |
| clock reading noise | (seed, 0xC10C) | sequential, one per reading |
| clock oscillator | (seed, 0x05C1) | the whole phase/frequency table |
| channel fault i | (seed, frame, sysid, i) | loss or jammer packet error |
| channel burst state of fault i | (seed, frame, sysid, 100 + i) | Gilbert-Elliott step |
| channel timing noise | (seed, frame, sysid, 999) | one normal per beacon |
| runtime link fault | (seed, frame, sysid, 0x5117) | loss, intermittent, noise |
| k study, draw d of the i-th k | (seed, i, d) | every member's error of one flight |
| baro bias random walk | (seed, 0xBA20) | the whole walk |
| baro noise | (seed, 0xBA21, frame) | one normal per reading |
| inertial velocity bias | (seed, 0x1B1A) | the whole Gauss-Markov table |
| inertial velocity noise | (seed, 0x1B1B, frame) | three normals per reading |
| navigation study, draw s | (seed, 0x57D1, k index, model index, s) | one flight's every error |
| a member's dead reckoning | (seed, sysid, 0x1B1C) | its inertial bias and noise, every frame |
| a member's baro noise | (seed, 0xBA21, frame, sysid) | one normal per reading |
| a range between members | (seed, frame, receiver, sender, 0xC0AB) | one normal per range |
| cooperative study, draw s | (seed, 0xC00B, s) | one flight's every error, every UAV |

Fault indices stay below 100 (the scenario loader allows at most
:data:`MAX_FAULTS`), so the salts never collide.
"""

from __future__ import annotations

import enum

import numpy as np

from emulator.devices.fault_plan import MAX_FAULTS

__all__ = [
    "MAX_FAULTS",
    "Salt",
    "baro_noise_rng",
    "channel_rng",
    "clock_rng",
    "cooperative_study_rng",
    "inertial_noise_rng",
    "member_inertial_rng",
    "member_range_rng",
    "navigation_rng",
    "navigation_study_rng",
    "runtime_link_rng",
    "study_rng",
]


class Salt(enum.IntEnum):
    """The last element of a stream's key."""

    CLOCK_READING = 0xC10C
    CLOCK_OSCILLATOR = 0x05C1
    CHANNEL_BURST = 100  # + the fault's index
    CHANNEL_TIMING = 999
    RUNTIME_LINK = 0x5117
    BARO_WALK = 0xBA20
    BARO_NOISE = 0xBA21
    INERTIAL_BIAS = 0x1B1A
    INERTIAL_NOISE = 0x1B1B
    NAVIGATION_STUDY = 0x57D1
    MEMBER_INERTIAL = 0x1B1C
    MEMBER_RANGE = 0xC0AB
    COOPERATIVE_STUDY = 0xC00B


def navigation_rng(seed: int, sysid: int, frame: int | None = None) -> np.random.Generator:
    """A member's navigation error: per run (frame None) or per frame."""
    key = [seed, sysid] if frame is None else [seed, sysid, frame]
    return np.random.default_rng(key)


def clock_rng(seed: int, salt: Salt) -> np.random.Generator:
    """A clock's reading noise or its oscillator table."""
    return np.random.default_rng([seed, int(salt)])


def channel_rng(seed: int, frame: int, sysid: int, salt: int) -> np.random.Generator:
    """The channel's draw for one beacon: ``salt`` is a fault index or a :class:`Salt`."""
    return np.random.default_rng([seed, frame, sysid, int(salt)])


def runtime_link_rng(seed: int, frame: int, sysid: int) -> np.random.Generator:
    """The runtime link fault's draws for one beacon."""
    return np.random.default_rng([seed, frame, sysid, int(Salt.RUNTIME_LINK)])


def member_range_rng(seed: int, frame: int, receiver: int, sender: int) -> np.random.Generator:
    """The noise of the range ``receiver`` measures to ``sender``'s beacon of ``frame``."""
    return np.random.default_rng([seed, frame, receiver, sender, int(Salt.MEMBER_RANGE)])


def baro_noise_rng(seed: int, frame: int) -> np.random.Generator:
    """The leader's baro noise in one frame."""
    return np.random.default_rng([seed, int(Salt.BARO_NOISE), frame])


def inertial_noise_rng(seed: int, frame: int) -> np.random.Generator:
    """The leader's inertial velocity noise in one frame."""
    return np.random.default_rng([seed, int(Salt.INERTIAL_NOISE), frame])


def member_inertial_rng(seed: int, sysid: int) -> np.random.Generator:
    """A member's inertial errors for its dead reckoning (the whole run's table)."""
    return np.random.default_rng([seed, sysid, int(Salt.MEMBER_INERTIAL)])


def navigation_study_rng(
    seed: int, k_index: int, model_index: int, draw: int
) -> np.random.Generator:
    """One draw of the navigation study (:mod:`emulator.study.navigation`)."""
    return np.random.default_rng([seed, int(Salt.NAVIGATION_STUDY), k_index, model_index, draw])


def study_rng(seed: int, k_index: int, draw: int) -> np.random.Generator:
    """One draw of the k study (:func:`emulator.study.sweep.run_sweep`)."""
    return np.random.default_rng([seed, k_index, draw])


def cooperative_study_rng(seed: int, draw: int) -> np.random.Generator:
    """One draw of the cooperative study (:func:`emulator.study.cooperative.draw`)."""
    return np.random.default_rng([seed, int(Salt.COOPERATIVE_STUDY), draw])
