"""The leader's flight software configuration: the scenario's ``[fix]`` table."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

from emulator.fix.filter.ekf import EkfConfig
from emulator.fix.snapshot.integrity import DEFAULT_FALSE_ALARM
from emulator.truth.config import ConfigError
from protocol.ranging import RangingMode

__all__ = ["FixConfig"]


@dataclass(frozen=True)
class FixConfig:
    """The leader's flight software."""

    #: a method of emulator.fix.registry (checked there, with the ranging mode, when
    #: the run is planned: emulator.node.config), or a plug-in "package.module:Class"
    method: str = "closed_form"
    #: bring the frame's ranges to one epoch with the leader's own motion
    align: bool = True
    #: correct the ranges for the bias rate estimated from the last fixes
    bias_rate: Literal["estimate", "off"] = "estimate"
    #: the residual test and exclusion of one member (wls_baro), the innovation gate (ekf)
    integrity: bool = True
    #: the false-alarm probability of that test, per fix (per range for the gate)
    false_alarm: float = 1e-3
    #: a plug-in's own table: the keyword arguments it is built with
    options: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        if not 0.0 < self.false_alarm < 1.0:
            raise ConfigError(
                "", "false_alarm", f"expected a probability in (0, 1), got {self.false_alarm}"
            )


#: A range's weight never exceeds that of this sigma, m (members stating k = 0).
RANGE_SIGMA_FLOOR_M = 0.01
#: Every ranging mode: a method that runs in all of them.
ALL_MODES = frozenset(RangingMode)


@dataclass(frozen=True)
class Settings:
    """What the built-ins are built from: the scenario's ``[fix]`` and the leader's models."""

    #: the residual test of wls_baro, the innovation gate of ekf
    integrity: bool = True
    false_alarm: float = DEFAULT_FALSE_ALARM
    ekf: EkfConfig = field(default_factory=EkfConfig)
