"""One typed options object per role (`tsitl uav`, `tsitl ground`, `tsitl up`).

After hypercorn: options come from a TOML file (``--config FILE``, keys as
the field names) and flags override only what they name. Each option is
declared once, as a dataclass field with its flag and help in the field's
metadata: the command line, the TOML keys and the file `tsitl up` writes for
its children (RUN_DIR/run.toml) all come from that declaration. Options
left unset (None) fall back to the scenario.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.metadata
import json
import math
import sys
import time
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import tomli_w

from emulator.devices.navigation import ErrorModel
from emulator.fix.registry import BUILTIN, syntax_error
from emulator.node.config import NodeConfig, schedule_of
from emulator.plan.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from emulator.runtime.run.environment import versions
from emulator.runtime.shells.eventloop import EventLoop
from emulator.truth.config import build, read_toml
from emulator.truth.trajectory import FormationFlight
from ground.core.node import GroundConfig
from ground.core.store import RunRecord
from protocol.ports import (
    DEFAULT_BASE_PORT,
    MAX_PORT,
    MAX_SYSID,
    Address,
    Peers,
    check_instance,
    default_gcs,
    instance_base_port,
    validate_base_port,
)
from protocol.signing import load_key
from protocol.timebase import Timebase
from protocol.units import PS_PER_S

__all__ = [
    "FlightOptions",
    "GroundOptions",
    "RunOptions",
    "SimulateOptions",
    "UavOptions",
    "UpOptions",
    "add_flags",
    "from_args",
    "ground_config",
    "parse_address",
    "write_options",
]

OptionsT = TypeVar("OptionsT", bound="FlightOptions")

#: Wall seconds of lag a beacon may have before the leader gives up on its frame.
WALL_LAG_S = 1.0
#: ... and never less than this many frames.
DEADLINE_FRAMES = 3
#: Wall seconds the ground waits after the last fix is due.
GROUND_GRACE_S = 1.0


def opt(default: Any, help: str, *, flag: str | tuple[str, ...] | None = None) -> Any:
    """A field that is also a command-line flag (``--name`` from the field name, or
    ``flag``: one or several spellings, the first the main one). A ``tuple[str, ...]``
    field's flag may be given several times."""
    return field(default=default, metadata={"help": help, "flag": flag})


#: MAVProxy's spellings of an address the ground sends to (``--out udp:HOST:PORT``)
SEND_PREFIXES = ("udp:", "udpout:")


def parse_address(text: str) -> Address:
    """``HOST:PORT`` (or MAVProxy's ``udp:HOST:PORT``, ``udpout:HOST:PORT``) into an
    address; ValueError naming the text otherwise."""
    prefix = next((p for p in SEND_PREFIXES if text.startswith(p)), "")
    body = text[len(prefix) :]
    if not prefix and text.partition(":")[0] in ("udpin", "tcp", "tcpin", "serial"):
        raise ValueError(
            f"{text!r}: the ground sends UDP to its outputs; give HOST:PORT "
            "(or udp:HOST:PORT), where the GCS listens with udpin:"
        )
    host, _, port = body.rpartition(":")
    if not host or (":" in host.strip("[]") and not host.startswith("[")):
        raise ValueError(f"expected HOST:PORT (or udp:HOST:PORT), got {text!r}")
    if not port.isdigit() or not 0 < int(port) <= MAX_PORT:
        raise ValueError(f"expected HOST:PORT with a port in 1..65535, got {text!r}")
    return host.strip("[]"), int(port)


@dataclass(frozen=True)
class FlightOptions:
    """What a flight is, in memory or over sockets: the scenario and what overrides it."""

    scenario: Path = opt(DEFAULT_SCENARIO, "scenario TOML (default: the paper's flight)")
    seed: int | None = opt(None, "random seed (default: the scenario's)")
    k: float | None = opt(None, "members' navigation error k, m (default: the scenario's)")
    model: ErrorModel | None = opt(None, "navigation error model (default: the scenario's)")
    duration_s: float | None = opt(None, "sim seconds to fly (default: all)", flag="--duration")
    start_s: float = opt(0.0, "sim time of the first frame, s", flag="--start")
    method: str | None = opt(
        None,
        f"the leader's fix method: {', '.join(BUILTIN)}, or a plug-in package.module:Class "
        "(default: the scenario's)",
    )
    align: bool | None = opt(None, "bring a frame's ranges to one epoch (default: scenario)")
    command: str | None = opt(None, "the command line recorded with the run (default: this one)")
    signing_key_file: Path | None = opt(
        None, "MAVLink 2 signing key file (default: the scenario's)", flag="--signing-key"
    )

    def __post_init__(self) -> None:
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0.0
        ):
            raise ValueError(f"--duration {self.duration_s}: expected a finite number > 0")
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"--start {self.start_s}: expected a finite number >= 0")
        if self.seed is not None and self.seed < 0:
            raise ValueError(f"--seed {self.seed}: expected an integer >= 0")
        if self.k is not None and not (math.isfinite(self.k) and self.k >= 0.0):
            raise ValueError(f"--k {self.k}: expected a finite number >= 0")
        if self.method is not None and (why := syntax_error(self.method)) is not None:
            raise ValueError(f"--method: {why}")

    @property
    def sim_per_wall(self) -> float:
        """Sim seconds per wall second (in memory there is no wall clock: 1)."""
        return 1.0

    # -- derived --------------------------------------------------------------------

    def load_scenario(self) -> Scenario:
        return load_scenario(self.scenario)

    def signing_key(self, scenario: Scenario) -> bytes | None:
        """The run's signing key: --signing-key, else the scenario's, else none."""
        path = self.signing_key_file or scenario.security.signing_key_file
        return None if path is None else load_key(path)

    def node_config(self, scenario: Scenario, sysid: int) -> NodeConfig:
        fix, nav = scenario.fix, scenario.navigation
        return NodeConfig(
            scenario=scenario,
            sysid=sysid,
            start_s=self.start_s,
            duration_s=self.duration_s,
            seed=scenario.seed if self.seed is None else self.seed,
            k=nav.k if self.k is None else self.k,
            model=nav.model if self.model is None else self.model,
            method=fix.method if self.method is None else self.method,
            align=fix.align if self.align is None else self.align,
            bias_rate=fix.bias_rate == "estimate",
            fix_deadline_s=max(
                DEADLINE_FRAMES * scenario.tdma.frame_ms / 1000.0,
                0.0 if self._paced_by_messages(scenario) else WALL_LAG_S * self.sim_per_wall,
            ),
        )

    def ground_config(
        self, scenario: Scenario, flight: FormationFlight, leader: NodeConfig
    ) -> GroundConfig:
        """What the ground needs to know of the run whose leader flies ``leader``."""
        return ground_config(
            scenario,
            flight,
            leader,
            grace_s=0.0
            if self._paced_by_messages(scenario)
            else GROUND_GRACE_S * self.sim_per_wall,
            speedup=self.sim_per_wall,
        )

    def _paced_by_messages(self, scenario: Scenario) -> bool:
        """No wall clock to lag behind (a lockstep run over UDP): the fix deadline is
        the frames' alone and the ground waits no grace. In memory the deadline stays
        that of a run at speedup 1 (its grace is dropped where the run is built)."""
        return False

    def record(self, leader: NodeConfig) -> RunRecord:
        """What made this run whose leader flies ``leader``, for the store's run table."""
        config = leader
        path = Path(self.scenario)
        return RunRecord(
            scenario_path=str(path.resolve()),
            scenario_sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
            seed=config.seed,
            method=config.method,
            speedup=self.sim_per_wall,
            start_s=config.start_s,
            duration_s=config.duration_s,
            version=_version(),
            command=self.command or " ".join(["tsitl", *sys.argv[1:]]),
            versions=json.dumps(versions()),
            align=config.align,
        )


@dataclass(frozen=True)
class SimulateOptions(FlightOptions):
    """`tsitl simulate`: the whole run in one process, in memory (no sockets, no wall clock)."""

    run_dir: Path | None = opt(None, "where the run goes (default: a fresh runs/<time>)")
    overwrite: bool = opt(False, "replace the run already in --run-dir")


@dataclass(frozen=True)
class RunOptions(FlightOptions):
    """What every process of one run over UDP shares."""

    speedup: float = opt(1.0, "sim seconds per wall second")
    base_port: int = opt(
        DEFAULT_BASE_PORT, "instance 0's base port B: UAV N listens on B+N, the ground on B+300"
    )
    instance: int = opt(0, "run instance I (0..49): every port moves by 1000 I, the GCS by I")
    out: tuple[str, ...] = opt(
        (),
        "a GCS output HOST:PORT the ground forwards MAVLink to; repeat for several "
        "(default: 127.0.0.1:14550 + instance)",
        flag=("--out", "--gcs"),
    )
    forward_ranging: bool = opt(
        False,
        "also forward RANGING_BEACON and SIM_TRUTH to the GCS outputs, so a third-party "
        "recorder's tlog can be replayed (off: a listener could forge beacons)",
    )
    bind: str = opt("127.0.0.1", "address the processes bind")
    uav_host: str = opt("127.0.0.1", "UAV address; may hold {sysid} (compose)")
    ground_host: str = opt("127.0.0.1", "the ground's address")
    epoch: float | None = opt(None, "wall time (Unix s) of sim time --start")
    profile_dir: Path | None = opt(
        None, "run every process under cProfile, writing DIR/<role>.prof (uav1.., ground)"
    )
    sync_dir: Path | None = opt(None, "start handshake directory (written by `tsitl up`)")
    lockstep: bool | None = opt(
        None,
        "advance sim time by the clock's grants, as fast as the processes go, never losing "
        "a slot; --speedup is then unused (default: the scenario's [run] lockstep)",
    )
    loop: EventLoop = opt(
        "auto",
        "event loop of every process: uvloop or asyncio (auto: uvloop in lockstep if "
        "installed, asyncio's when paced, whose timers are finer)",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.speedup) and self.speedup > 0.0):
            raise ValueError(f"--speedup {self.speedup}: expected a finite number > 0")
        if not 1 <= self.base_port <= MAX_PORT:
            raise ValueError(f"--base-port {self.base_port}: expected 1..{MAX_PORT}")
        check_instance(self.instance)
        for text in self.out:
            try:
                parse_address(text)
            except ValueError as exc:
                raise ValueError(f"--out: {exc}") from None

    @property
    def ports_base(self) -> int:
        """The base port of this run's instance: every port of the layout counts from it."""
        return instance_base_port(self.base_port, self.instance)

    @property
    def outputs(self) -> tuple[Address, ...]:
        """Where the ground forwards MAVLink: each ``--out``, or the instance's default."""
        if not self.out:
            return (default_gcs(self.instance),)
        return tuple(parse_address(text) for text in self.out)

    @property
    def sim_per_wall(self) -> float:
        return self.speedup

    def _paced_by_messages(self, scenario: Scenario) -> bool:
        return self.is_lockstep(scenario)

    def is_lockstep(self, scenario: Scenario) -> bool:
        """--lockstep, else the scenario's ``[run] lockstep``."""
        return scenario.run.lockstep if self.lockstep is None else self.lockstep

    def load_scenario(self) -> Scenario:
        scenario = load_scenario(self.scenario)
        validate_base_port(self.ports_base, scenario.sysids)
        return scenario

    def peers(self, scenario: Scenario) -> Peers:
        """The run's addresses by the port layout (host names not yet resolved)."""
        return Peers.layout(
            scenario.sysids,
            self.ports_base,
            uav_host=self.uav_host,
            ground_host=self.ground_host,
            gcs=self.outputs,
        )

    def timebase(self, epoch_wall_s: float | None = None) -> Timebase:
        """Sim time of this run: ``epoch`` (or now) is sim time ``start_s``."""
        epoch = epoch_wall_s if epoch_wall_s is not None else self.epoch
        if epoch is None:
            epoch = time.time()
        return Timebase(epoch - self.start_s / self.speedup, self.speedup)

    def run_wall_s(self, gconf: GroundConfig) -> float:
        """Wall seconds from the epoch to the end of the run (its last fix due, and a grace)."""
        return (gconf.end_s + gconf.grace_s - self.start_s) / self.speedup

    def fingerprint(self, scenario: Scenario) -> dict[str, object]:
        """What every process of one run must agree on (compared at the start handshake)."""
        key = self.signing_key(scenario)
        return {
            "scenario_sha256": hashlib.sha256(Path(self.scenario).read_bytes()).hexdigest(),
            "speedup": self.speedup,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "seed": self.seed,
            "k": self.k,
            "model": self.model,
            "method": self.method,
            "align": self.align,
            "base_port": self.ports_base,
            "signing_key_sha256": None if key is None else hashlib.sha256(key).hexdigest(),
            "lockstep": self.is_lockstep(scenario),
        }


@dataclass(frozen=True)
class UavOptions(RunOptions):
    """`tsitl uav`: one UAV process."""

    sysid: int = opt(0, "the UAV's MAVLink system id (leader or member by the scenario)")
    counters_file: Path | None = opt(
        None, "write what the process counted (JSON) here when it ends", flag="--counters"
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 1 <= self.sysid <= MAX_SYSID:
            raise ValueError(f"--sysid {self.sysid}: expected 1..255")


@dataclass(frozen=True)
class GroundOptions(RunOptions):
    """`tsitl ground`: the ground monitor process."""

    run_dir: Path | None = opt(None, "where the run goes (default: a fresh runs/<time>)")
    overwrite: bool = opt(False, "replace the run already in --run-dir")
    progress: bool = opt(True, "show the live table")
    view_url: str | None = opt(
        None,
        "send the run live to the Rerun viewer at this gRPC URL "
        "(rerun+http://HOST:PORT/proxy; `tsitl up --view` starts one and sets it)",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        url = self.view_url
        if url is not None and not (url.startswith("rerun+http") and url.endswith("/proxy")):
            raise ValueError(f"--view-url {url!r}: expected rerun+http://HOST:PORT/proxy")


@dataclass(frozen=True)
class UpOptions(GroundOptions):
    """`tsitl up`: every UAV process and the ground on this host."""

    restart_on_failure: bool = opt(
        False, "start a child that dies again; it joins at the current frame"
    )
    sign: bool = opt(
        True,
        "sign every link with a new key for the run (RUN_DIR/signing.key, mode 0600) "
        "unless --signing-key or the scenario names one; --no-signing: unsigned",
        flag="--signing",
    )
    view: bool = opt(
        False,
        "show the run live in a browser: Rerun's web viewer on 127.0.0.1, offline "
        "(the view extra); it stays up after the run until Ctrl-C",
    )
    view_port: int = opt(0, "the view page's port on 127.0.0.1 (0: a free one)")
    mavproxy: bool = opt(
        False,
        "start MAVProxy on the GCS output (as sim_vehicle.py does), the dialect loaded "
        "from the project, nothing installed into MAVProxy's environment",
    )
    mavproxy_console: bool = opt(False, "--mavproxy with its console window", flag="--console")
    mavproxy_map: bool = opt(False, "--mavproxy with its map window", flag="--map")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.view_port <= MAX_PORT:
            raise ValueError(f"--view-port {self.view_port}: expected 0..{MAX_PORT}")
        if (self.mavproxy_console or self.mavproxy_map) and not self.mavproxy:
            raise ValueError("--console and --map are MAVProxy's: give --mavproxy too")


def _version() -> str:
    try:
        return importlib.metadata.version("telemetric-sitl")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - run from a bare tree
        return "unknown"


def ground_config(
    scenario: Scenario,
    flight: FormationFlight,
    leader: NodeConfig,
    *,
    grace_s: float,
    speedup: float,
) -> GroundConfig:
    """The ground's view of a run whose leader flies ``leader``; ``grace_s`` in sim s."""
    frames = leader.frames(flight)
    tdma = schedule_of(scenario)
    return GroundConfig(
        tdma=tdma,
        expected_frames=len(frames),
        first_frame=frames.start,
        end_s=tdma.frame_end_ps(frames.stop - 1) / PS_PER_S + leader.fix_deadline_s,
        seed=leader.seed,
        method=leader.method,
        grace_s=grace_s,
        speedup=speedup,
        deadline_s=leader.fix_deadline_s,
        windows=fault_windows(scenario, flight.duration_s),
        members_error=members_error(scenario),
    )


def members_error(scenario: Scenario) -> str:
    """The members' navigation error in words: what a run's figures and summary show."""
    nav = scenario.navigation
    if nav.k == 0.0:
        return (
            "k = 0 m: the members report their true positions and the ranges are exact, so "
            "the fix error is the solver's rounding (the paper's Figure 10 case)"
        )
    drawn = "a new draw every frame" if nav.model == "white" else "held for the whole flight"
    return f"k = {nav.k:g} m per ECEF axis, {drawn} ({nav.model})"


def fault_windows(scenario: Scenario, duration_s: float) -> tuple[dict[str, Any], ...]:
    """The scenario's fault windows, clipped to the flight, for the summary."""
    return tuple(
        {
            "index": i,
            "kind": f.kind,
            "start_s": f.start_s,
            "end_s": min(f.end_s, duration_s),
            "sysids": list(f.sysids),
        }
        for i, f in enumerate(scenario.faults)
    )


# -- flags and files, from the declarations above -----------------------------------


def _flags(f: dataclasses.Field[Any]) -> tuple[str, ...]:
    flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
    return (flag,) if isinstance(flag, str) else tuple(flag)


def _base_type(tp: Any) -> Any:
    """``X | None`` -> X."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0]
    return tp


def add_flags(parser: argparse.ArgumentParser, cls: type[FlightOptions]) -> None:
    """One flag per option of ``cls``, and ``--config FILE``; every default is None."""
    parser.add_argument("--config", type=Path, default=None, help="options TOML file")
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = _base_type(hints[f.name])
        text = str(f.metadata.get("help") or "")
        if "default" not in text.lower() and f.default not in (None, dataclasses.MISSING, ()):
            # the flag's own default is None (a config file may set it); say the option's
            shown = "on" if f.default is True else "off" if f.default is False else f.default
            text = f"{text} (default: {shown})"
        kw: dict[str, Any] = {"dest": f.name, "default": None, "help": text}
        if tp is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif get_origin(tp) is Literal:
            kw["choices"] = get_args(tp)
        elif get_origin(tp) is tuple:
            kw["action"], kw["type"] = "append", get_args(tp)[0]
        else:
            kw["type"] = tp
        parser.add_argument(*_flags(f), **kw)


def from_args(cls: type[OptionsT], args: argparse.Namespace) -> OptionsT:
    """The options of ``cls``: the ``--config`` file, then the flags given."""
    table: dict[str, object] = {}
    source = "command line"
    config = getattr(args, "config", None)
    if config is not None:
        table = read_toml(config)
        source = str(config)
    names = {f.name for f in dataclasses.fields(cls)}
    given = {n: v for n, v in vars(args).items() if n in names and v is not None}
    return build(cls, table, source=source, overrides=given)


def write_options(opts: FlightOptions, path: Path, cls: type[FlightOptions] | None = None) -> Path:
    """Write the fields of ``cls`` from ``opts`` as TOML (None left out): a child's --config."""
    table: dict[str, Any] = {}
    for f in dataclasses.fields(cls or RunOptions):
        v = getattr(opts, f.name)
        if v is not None:
            table[f.name] = str(v) if isinstance(v, Path) else v
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(tomli_w.dumps(table).encode())
    return path
