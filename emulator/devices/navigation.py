"""The members' navigation error: k * N(0, 1) per ECEF axis (paper eq. (34)-(41)).

Two models: ``fixed`` (the paper's: one draw per member, held over the whole
flight) and ``white`` (a new draw every frame). The member's reported
position is its true position plus this error; the leader never learns it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from emulator.devices.streams import navigation_rng

__all__ = ["ErrorModel", "MemberNavigation", "draw_errors"]

F64 = NDArray[np.float64]
ErrorModel = Literal["fixed", "white"]
ERROR_MODELS: tuple[ErrorModel, ...] = ("fixed", "white")


class MemberNavigation:
    """One member's navigation error, frame by frame; ``k`` may change at runtime."""

    def __init__(self, k: float, model: ErrorModel, seed: int, sysid: int) -> None:
        if model not in ERROR_MODELS:
            raise ValueError(f"model must be 'fixed' or 'white', got {model!r}")
        self.k = k
        self.model = model
        self.seed = seed
        self.sysid = sysid
        self._unit = navigation_rng(seed, sysid).standard_normal(3)

    def error(self, frame: int) -> F64:
        """The error (3,) ECEF m of the position reported in ``frame``."""
        if self.model == "white":
            return self.k * navigation_rng(self.seed, self.sysid, frame).standard_normal(3)
        return np.asarray(self.k * self._unit)


def draw_errors(
    rng: np.random.Generator, k: float, model: ErrorModel, epochs: int, members: int
) -> F64:
    """Errors (epochs, members, 3) ECEF m of a whole flight, for the batch study."""
    if model == "fixed":
        return k * np.broadcast_to(rng.standard_normal((1, members, 3)), (epochs, members, 3))
    return k * rng.standard_normal((epochs, members, 3))
