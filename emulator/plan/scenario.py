"""The scenario: formation, flight plan, TDMA, clocks, radio, navigation, fix, faults.

A scenario is one TOML file loaded into frozen dataclasses; see
docs/SCENARIOS.md. ``scenarios/paper.toml`` is the seed paper's flight
(Tables 1 and 2). Each table's configuration lives beside what consumes it:
the flight plan in emulator.truth.flightplan, the devices' in
emulator.devices.config, the faults in emulator.devices.fault_plan, the
fix's in emulator.fix.config. This module composes them and checks what
concerns more than one (members against the TDMA frame, faults naming UAVs).

Units: metres, seconds, degrees; ECEF coordinates in the file are in km as
the paper prints them (``*_ecef_km``).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path

from emulator.devices.config import (
    ClockConfig,
    NavigationConfig,
    RadioConfig,
    RangingConfig,
    SensorsConfig,
)
from emulator.devices.fault_plan import MAX_FAULTS, Fault
from emulator.fix.config import FixConfig
from emulator.fix.registry import MethodError, check_member
from emulator.truth.config import ConfigError, build, positive, read_extended, read_toml
from emulator.truth.flightplan import FlightConfig, TurnConfig, UavConfig
from emulator.truth.formation import FormationConfig, expand
from emulator.truth.geodesy import ecef2geodetic
from emulator.truth.portable import norm

__all__ = [
    "DEFAULT_SCENARIO",
    "NOT_SCENARIOS",
    "RunConfig",
    "Scenario",
    "SecurityConfig",
    "TdmaConfig",
    "load_scenario",
    "shipped_scenarios",
]

#: The seed paper's flight, shipped with the package.
# a wheel installs unpacked, so the resource is a file on disk
DEFAULT_SCENARIO = Path(str(importlib.resources.files("emulator.scenarios") / "paper.toml"))

#: Files beside the scenarios that are not scenarios (the reference digests).
NOT_SCENARIOS = frozenset({"digests.toml"})


def shipped_scenarios() -> list[str]:
    """The file names of the scenarios shipped with the package, sorted."""
    return sorted(
        p.name for p in DEFAULT_SCENARIO.parent.glob("*.toml") if p.name not in NOT_SCENARIOS
    )


MIN_MEMBER_DISTANCE_M = 300.0
MAX_MEMBER_DISTANCE_M = 20000.0
MIN_MEMBERS = 4
#: A member's start point without ``offset_m`` flies at the leader's height: its own
#: may differ by this much, m (the paper prints its points to the metre).
START_HEIGHT_SLACK_M = 5.0


@dataclass(frozen=True)
class TdmaConfig:
    """The TDMA frame: slot 0 is the leader's, slots 1..n the members'."""

    #: one frame: slot 0 the leader's, then the members' in file order
    frame_ms: float = 100.0
    #: one UAV's slot
    slot_ms: float = 20.0
    #: how far into its slot a UAV sends (light time: 1 ms is 300 km)
    guard_ms: float = 1.0

    def __post_init__(self) -> None:
        positive(self, "frame_ms", "slot_ms")
        if not 0.0 <= self.guard_ms < self.slot_ms:
            raise ConfigError(
                "", "guard_ms", f"expected 0 <= guard_ms < slot_ms, got {self.guard_ms}"
            )


@dataclass(frozen=True)
class SecurityConfig:
    """MAVLink 2 signing of every frame of the run (docs/EMULATOR.md, "MAVLink 2 signing")."""

    #: a key file (64 hex characters, or a passphrase); relative to the scenario file
    signing_key_file: str | None = None


@dataclass(frozen=True)
class RunConfig:
    """How the processes of a run over UDP keep time (docs/LOCKSTEP.md)."""

    #: sim time advanced by the lockstep clock's grants, not by the wall clock
    lockstep: bool = False


@dataclass(frozen=True)
class Scenario:
    #: the scenario's name (runs and digests are labelled with it)
    name: str
    flight: FlightConfig
    leader: UavConfig
    members: tuple[UavConfig, ...]
    turns: tuple[TurnConfig, ...] = field(default=())
    #: the seed of every random stream: equal seeds, equal runs
    seed: int = 0
    tdma: TdmaConfig = field(default_factory=TdmaConfig)
    leader_clock: ClockConfig = field(default_factory=ClockConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    fix: FixConfig = field(default_factory=FixConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    faults: tuple[Fault, ...] = field(default=())
    security: SecurityConfig = field(default_factory=SecurityConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    ranging: RangingConfig = field(default_factory=RangingConfig)
    run: RunConfig = field(default_factory=RunConfig)
    #: the pattern that made ``members`` (emulator/truth/formation.py), if one did
    formation: FormationConfig | None = None

    def __post_init__(self) -> None:
        if len(self.members) < MIN_MEMBERS:
            raise ConfigError(
                "",
                "members",
                f"expected at least {MIN_MEMBERS} members for a fix, got {len(self.members)}",
            )
        sysids = [self.leader.sysid, *(m.sysid for m in self.members)]
        if len(set(sysids)) != len(sysids):
            raise ConfigError("", "members", f"sysids must be unique, got {sysids}")
        slots = len(sysids)
        if slots * self.tdma.slot_ms > self.tdma.frame_ms:
            raise ConfigError(
                "",
                "tdma.slot_ms",
                f"{slots} slots of {self.tdma.slot_ms} ms do not fit in a "
                f"{self.tdma.frame_ms} ms frame",
            )
        if len(self.faults) > MAX_FAULTS:
            raise ConfigError("", "faults", f"at most {MAX_FAULTS} faults, got {len(self.faults)}")
        for i, fault in enumerate(self.faults):
            for s in (*fault.sysids, *fault.carriers):
                if s not in sysids:
                    raise ConfigError(
                        "", f"faults[{i}].sysids", f"sysid {s} is not in the scenario {sysids}"
                    )
        try:  # the member's own estimator: through the one registry (emulator.fix.registry)
            check_member(self.navigation.cooperative)
        except MethodError as exc:
            raise ConfigError("", "navigation.cooperative", str(exc)) from None
        lead = self.leader.start_ecef_m
        h_lead = float(ecef2geodetic(lead)[2])
        for i, m in enumerate(self.members):
            d = float(norm(m.start_ecef_m - lead))
            # (a millimetre of slack: a generated member at exactly the limit rounds)
            if not MIN_MEMBER_DISTANCE_M - 1e-3 <= d <= MAX_MEMBER_DISTANCE_M + 1e-3:
                raise ConfigError(
                    "",
                    f"members[{i}].start_ecef_km",
                    f"member {m.name} (sysid {m.sysid}) is {d:.1f} m from the leader; "
                    f"expected {MIN_MEMBER_DISTANCE_M:.0f}-{MAX_MEMBER_DISTANCE_M:.0f} m",
                )
            up = float(ecef2geodetic(m.start_ecef_m)[2]) - h_lead
            if m.offset_m is None and abs(up) > START_HEIGHT_SLACK_M:
                raise ConfigError(
                    "",
                    f"members[{i}].start_ecef_km",
                    f"member {m.name} (sysid {m.sysid}) starts {up:+.1f} m from the leader's "
                    "height, but without offset_m a member flies at the leader's height; "
                    "give offset_m = [along, right, up] (m) to fly it there",
                )

    @property
    def uavs(self) -> tuple[UavConfig, ...]:
        """Leader first, then the members in file order."""
        return (self.leader, *self.members)

    @property
    def sysids(self) -> tuple[int, ...]:
        return tuple(u.sysid for u in self.uavs)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario TOML file (default: the paper's flight)."""
    p = Path(DEFAULT_SCENARIO if path is None else path)
    table = expand(read_extended(p), str(p), own=read_toml(p))
    scenario = build(Scenario, table, source=str(p))
    key = scenario.security.signing_key_file
    if key is not None and not Path(key).is_absolute():
        security = SecurityConfig(signing_key_file=str(p.resolve().parent / key))
        scenario = dataclasses.replace(scenario, security=security)
    return scenario
