"""Processes: `tsitl uav`, `tsitl ground` and `tsitl up`, which starts them all.

Ports (all moved by one ``--base-port B``, default 14600): UAV sysid N
listens on UDP B + 10 N (14610..14650), the ground on B + 100 (14700). The
ground forwards the UAVs' MAVLink to a GCS at ``--gcs`` (default
127.0.0.1:14550).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from emulator.node import NodeConfig, UavNode, schedule_of
from emulator.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from emulator.shell import Address, bind_udp, serve
from emulator.sync import release, reset
from emulator.trajectory import FormationFlight
from ground.service import GroundConfig
from protocol.timebase import Timebase

__all__ = ["RunOptions", "addresses", "run_ground_process", "run_uav", "up"]

log = logging.getLogger(__name__)

DEFAULT_BASE_PORT = 14600


@dataclass(frozen=True)
class RunOptions:
    """What every process of one run shares (typed; from the command line)."""

    scenario_path: Path = DEFAULT_SCENARIO
    epoch: float | None = None  # wall time at which sim time is `start`
    speedup: float = 1.0
    seed: int | None = None
    k: float | None = None
    model: str | None = None
    duration: float | None = None
    start: float = 0.0
    base_port: int = DEFAULT_BASE_PORT
    bind: str = "127.0.0.1"
    uav_host: str = "127.0.0.1"  # may hold "{sysid}"
    ground_host: str = "127.0.0.1"
    gcs: Address = ("127.0.0.1", 14550)
    method: str | None = None
    align: bool | None = None
    run_dir: Path = Path("runs/latest")
    progress: bool = True
    #: with `up`: a child reports ready in sync_dir/NAME.ready, then waits for
    #: sync_dir/epoch, so that slow starts on a loaded machine lose no frame
    sync_dir: Path | None = None

    def scenario(self) -> Scenario:
        return load_scenario(self.scenario_path)

    def node_config(self, scenario: Scenario, sysid: int) -> NodeConfig:
        fix = scenario.fix
        nav = scenario.navigation
        return NodeConfig(
            scenario=scenario,
            sysid=sysid,
            start_s=self.start,
            duration_s=self.duration,
            seed=scenario.seed if self.seed is None else self.seed,
            k=nav.k if self.k is None else self.k,
            model=nav.model if self.model is None else self.model,
            method=fix.method if self.method is None else self.method,  # type: ignore[arg-type]
            align=fix.align if self.align is None else self.align,
            bias_rate=fix.bias_rate == "estimate",
            # beacons later than this are lost: allow a second of wall-clock lag
            fix_deadline_s=max(3 * scenario.tdma.frame_ms / 1000.0, 1.0 * self.speedup),
        )

    def timebase(self) -> Timebase:
        epoch = time.time() if self.epoch is None else self.epoch
        return Timebase(epoch - self.start / self.speedup, self.speedup)

    async def synchronise(self, name: str, timeout_s: float = 120.0) -> RunOptions:
        """Report ready and wait for the run's epoch (no-op without sync_dir)."""
        if self.sync_dir is None:
            return self
        (self.sync_dir / f"{name}.ready").touch()
        epoch_file = self.sync_dir / "epoch"
        deadline = time.time() + timeout_s
        while True:
            if epoch_file.exists():
                epoch = float(epoch_file.read_text())
                if epoch > time.time() - 5.0:  # not a stale one from an earlier run
                    return replace(self, epoch=epoch)
            if time.time() > deadline:
                raise TimeoutError(f"no epoch in {epoch_file} after {timeout_s} s")
            await asyncio.sleep(0.02)


def addresses(opts: RunOptions, scenario: Scenario) -> dict[str, Address]:
    out: dict[str, Address] = {
        f"uav{s}": (opts.uav_host.format(sysid=s), opts.base_port + 10 * s) for s in scenario.sysids
    }
    out["ground"] = (opts.ground_host, opts.base_port + 100)
    out["gcs"] = opts.gcs
    return out


def _install_signals(stop: asyncio.Event) -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)


async def _uav_main(opts: RunOptions, sysid: int) -> int:
    scenario = opts.scenario()
    node = UavNode(opts.node_config(scenario, sysid))
    port = opts.base_port + 10 * sysid
    # bound before it says it is ready: nothing sent to it after the start is lost
    sock = bind_udp((opts.bind, port))
    opts = await opts.synchronise(f"uav{sysid}")
    stop = asyncio.Event()
    _install_signals(stop)
    role = "leader" if node.is_leader else "member"
    log.info("uav %d (%s) on %s:%d, frames %s", sysid, role, opts.bind, port, node.frames)
    stats = await serve(
        node,
        bind=(opts.bind, port),
        addresses=addresses(opts, scenario),
        timebase=opts.timebase(),
        shutdown=stop,
        sock=sock,
    )
    extra = f", fixes {node.fixes}, late beacons {node.late}" if node.is_leader else ""
    log.info("uav %d done: sent %d, received %d%s", sysid, stats.sent, stats.received, extra)
    print(
        f"uav {sysid} ({role}): sent {stats.sent}, received {stats.received}, "
        f"malformed {node.decoder.stats.malformed}{extra}, timer calls {stats.timer_calls}, "
        f"cpu {time.process_time():.2f} s",
        file=sys.stderr,
    )
    return 0


def run_uav(opts: RunOptions, sysid: int) -> int:
    return asyncio.run(_uav_main(opts, sysid))


def ground_config(opts: RunOptions, scenario: Scenario, flight: FormationFlight) -> GroundConfig:
    """What the ground needs to know of the run."""
    cfg = opts.node_config(scenario, scenario.leader.sysid)
    frames = cfg.frames(flight)
    tdma = schedule_of(scenario)
    return GroundConfig(
        run_dir=opts.run_dir,
        leader_sysid=scenario.leader.sysid,
        sysids=scenario.sysids,
        members=len(scenario.members),
        expected_frames=len(frames),
        end_s=tdma.frame_end_ps(frames.stop - 1) / 1e12 + cfg.fix_deadline_s,
        seed=cfg.seed,
        method=cfg.method,
        progress=opts.progress,
        frame_s=tdma.frame_s,
        frame_end_offset_s=tdma.frame_end_ps(0) / 1e12,
        windows=fault_windows(scenario, flight.duration_s),
    )


async def _ground_main(opts: RunOptions) -> dict[str, Any]:
    from ground.service import run_ground
    from protocol.codec import Decoder

    scenario = opts.scenario()
    gconf = ground_config(opts, scenario, FormationFlight(scenario))
    Decoder()  # load the dialect before the clock starts
    bind = (opts.bind, opts.base_port + 100)
    sock = bind_udp(bind)
    opts = await opts.synchronise("ground")
    stop = asyncio.Event()
    _install_signals(stop)
    return await run_ground(
        gconf,
        bind=bind,
        addresses=addresses(opts, scenario),
        timebase=opts.timebase(),
        shutdown=stop,
        sock=sock,
    )


def run_ground_process(opts: RunOptions) -> dict[str, Any]:
    return asyncio.run(_ground_main(opts))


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


def child_args(opts: RunOptions, epoch: float) -> list[str]:
    """The flags every child gets, so that all share one run."""
    args = ["--scenario", str(opts.scenario_path)]
    args += (
        ["--epoch", repr(epoch)] if opts.sync_dir is None else ["--sync-dir", str(opts.sync_dir)]
    )
    args += ["--speedup", repr(opts.speedup), "--base-port", str(opts.base_port)]
    args += ["--start", repr(opts.start)]
    for flag, value in (
        ("--duration", opts.duration),
        ("--seed", opts.seed),
        ("--k", opts.k),
        ("--model", opts.model),
        ("--method", opts.method),
    ):
        if value is not None:
            args += [flag, str(value)]
    if opts.align is False:
        args.append("--no-align")
    args += ["--bind", opts.bind, "--uav-host", opts.uav_host, "--ground-host", opts.ground_host]
    args += ["--gcs", f"{opts.gcs[0]}:{opts.gcs[1]}"]
    return args


def _tail(path: Path, lines: int = 10) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def up(opts: RunOptions, *, verbose: bool = False) -> int:
    """Start the UAV processes and the ground, wait for them, report; returns the exit code."""
    scenario = opts.scenario()
    run_dir = opts.run_dir
    logs = run_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    sync = run_dir / "sync"
    reset(sync)
    common = child_args(replace(opts, sync_dir=sync), 0.0)
    exe = [sys.executable, "-m", "emulator.cli"] + (["-v"] if verbose else [])
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    flight = FormationFlight(scenario)
    frames = opts.node_config(scenario, scenario.leader.sysid).frames(flight)
    sim_s = len(frames) * scenario.tdma.frame_ms / 1000.0
    print(
        f"tsitl up: {scenario.name}, {len(frames)} frames ({sim_s:.1f} s of flight) at "
        f"speedup {opts.speedup:g} (~{sim_s / opts.speedup:.0f} s after start-up), "
        f"run dir {run_dir}",
        flush=True,
    )
    try:
        for sysid in scenario.sysids:
            log_path = logs / f"uav{sysid}.log"
            fh = log_path.open("wb")
            p = subprocess.Popen(
                [*exe, "uav", "--sysid", str(sysid), *common], stdout=fh, stderr=subprocess.STDOUT
            )
            procs[f"uav{sysid}"] = (p, log_path)
        g_log = logs / "ground.log"
        ground_cmd = [*exe, "ground", "--run-dir", str(run_dir), *common]
        if not opts.progress:
            ground_cmd.append("--no-progress")
        g = subprocess.Popen(ground_cmd, stdout=subprocess.PIPE, stderr=None)
        procs["ground"] = (g, g_log)
        if not _release(procs, sync):
            return 1
        return _wait(procs, g)
    except KeyboardInterrupt:
        print("tsitl up: interrupted, stopping the processes", file=sys.stderr)
        _stop(procs)
        return 130


def _release(procs: dict[str, tuple[subprocess.Popen[bytes], Path]], sync: Path) -> bool:
    """Wait until every child is ready, then give them all one epoch."""

    def failed() -> str | None:
        for name, (p, log_path) in procs.items():
            if p.poll() is not None:
                return f"{name} exited with code {p.returncode} while starting:\n{_tail(log_path)}"
        return None

    started = time.time()
    try:
        release(sync, len(procs), failed=failed)
    except (RuntimeError, TimeoutError) as exc:
        print(f"tsitl up: {exc}", file=sys.stderr)
        _stop(procs)
        return False
    print(
        f"tsitl up: all {len(procs)} processes ready after {time.time() - started:.1f} s",
        flush=True,
    )
    return True


def _stop(procs: dict[str, tuple[subprocess.Popen[bytes], Path]]) -> None:
    for p, _ in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.time() + 10.0
    for p, _ in procs.values():
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=max(0.1, deadline - time.time()))
        if p.poll() is None:
            p.kill()


def _wait(
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]], ground: subprocess.Popen[bytes]
) -> int:
    while True:
        for name, (p, log_path) in procs.items():
            code = p.poll()
            if code not in (None, 0):
                print(f"tsitl up: {name} exited with code {code}; last log lines:", file=sys.stderr)
                print(_tail(log_path), file=sys.stderr)
                _stop(procs)
                return 1
        if all(p.poll() is not None for p, _ in procs.values()):
            break
        time.sleep(0.1)
    out = ground.stdout.read().decode() if ground.stdout else ""
    if out:
        print(out, end="")
    return 0


def parse_address(text: str) -> Address:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def options_from_args(args: Any, fields: Sequence[str] = ()) -> RunOptions:
    """RunOptions from an argparse namespace (flags override only when given)."""
    kw: dict[str, Any] = {}
    if getattr(args, "scenario", None) is not None:
        kw["scenario_path"] = args.scenario
    for name in (
        "epoch",
        "speedup",
        "seed",
        "k",
        "model",
        "duration",
        "start",
        "base_port",
        "bind",
        "uav_host",
        "ground_host",
        "method",
        "run_dir",
        *fields,
    ):
        value = getattr(args, name, None)
        if value is not None:
            kw[name] = value
    if getattr(args, "gcs", None) is not None:
        kw["gcs"] = parse_address(args.gcs)
    if getattr(args, "no_align", False):
        kw["align"] = False
    if getattr(args, "no_progress", False):
        kw["progress"] = False
    if getattr(args, "sync_dir", None) is not None:
        kw["sync_dir"] = args.sync_dir
    return RunOptions(**kw)
