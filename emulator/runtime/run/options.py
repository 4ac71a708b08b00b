"""One typed options object per role (`tsitl uav`, `tsitl ground`, `tsitl up`).

After hypercorn: options come from a TOML file (``--config FILE``, keys as
the field names) and flags override only what they name. Each option is
declared once, as a dataclass field with its flag and help in the field's
metadata: the command line, the TOML keys and the file `tsitl up` writes for
its children (RUN_DIR/run.toml) all come from that declaration. Options
left unset (None) fall back to the scenario.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from emulator.devices.navigation import ErrorModel
from emulator.fix.registry import BUILTIN, syntax_error
from emulator.node.config import NodeConfig
from emulator.plan.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from emulator.runtime.run.environment import versions
from emulator.runtime.run.flags import opt
from emulator.runtime.shells.eventloop import EventLoop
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

__all__ = [
    "FlightOptions",
    "GroundOptions",
    "RunOptions",
    "SimulateOptions",
    "UavOptions",
    "UpOptions",
    "parse_address",
]

#: Wall seconds of lag a beacon may have before the leader gives up on its frame.
WALL_LAG_S = 1.0
#: ... and never less than this many frames.
DEADLINE_FRAMES = 3
#: Wall seconds the ground waits after the last fix is due.
GROUND_GRACE_S = 1.0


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

    def ground_grace_s(self, scenario: Scenario) -> float:
        """Sim seconds the ground waits after the last fix is due (none when paced by
        messages)."""
        return 0.0 if self._paced_by_messages(scenario) else GROUND_GRACE_S * self.sim_per_wall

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
    processes: Literal[1, 2] | None = opt(
        None,
        "2: the ground (store, tlog, plots) in a process of its own beside the UAVs, the same "
        "result sooner; 1: all in one (default: 2 on 2 cores or more)",
    )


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
