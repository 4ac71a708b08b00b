"""`tsitl up`: every UAV process and the ground on this host, started, watched, reported.

`tsitl up` writes the run's options once, to RUN_DIR/run.toml, and starts
every child with ``--config RUN_DIR/run.toml``: one declaration of each
option, no flags rebuilt from values. With ``--mavproxy`` it starts MAVProxy
on the GCS output first, with ``--view`` Rerun's viewer.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from emulator.plan.scenario import Scenario
from emulator.processes.counters import merge_counters
from emulator.processes.mavproxy import MavProxyLaunch, find_mavproxy
from emulator.processes.supervisor import Child, Supervisor
from emulator.runtime.lifetime import (
    PARENT_ENV,
    Interrupted,
    death_signal,
    signals_interrupt,
    stopping,
    terminate,
)
from emulator.runtime.run.flags import write_options
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import (
    RunOptions,
    UpOptions,
)
from emulator.runtime.run.rundir import claim
from emulator.runtime.shells.sync import reset
from emulator.view.viewer import ViewServer
from protocol.signing import new_key_file

__all__ = ["up"]

log = logging.getLogger(__name__)


def _check_signing(opts: UpOptions, scenario: Scenario) -> str | None:
    """The key file the run names (--signing-key, the scenario's), if any; an error for
    --no-signing with one."""
    named = opts.signing_key_file or scenario.security.signing_key_file
    if named is not None and not opts.sign:
        where = "--signing-key" if opts.signing_key_file else "the scenario"
        raise ValueError(
            f"--no-signing, but the run has a signing key ({named}, from {where}): "
            "give one or the other"
        )
    return None if named is None else str(named)


#: a paced run longer than this in wall seconds says how to make it shorter
LONG_WAIT_S = 120.0
LOCKSTEP_PACE = "in lockstep (as fast as the processes go)"


def _pace(speedup: float, sim_s: float) -> str:
    """How long a paced run will take, and how to make it shorter when that is long."""
    wall_s = sim_s / speedup
    pace = f"at speedup {speedup:g} (~{wall_s:.0f} s after start-up"
    if wall_s > LONG_WAIT_S:  # the whole flight at speedup 1 is 19 minutes
        pace += f", {wall_s / 60:.0f} min: --lockstep or --duration S for less"
    return pace + ")"


def up(opts: UpOptions, *, verbose: bool = False) -> int:
    """Start the UAV processes and the ground, wait for them, report; returns the exit code."""
    scenario = opts.load_scenario()
    if opts.is_lockstep(scenario) and opts.restart_on_failure:
        where = "--lockstep" if opts.lockstep else f"{opts.scenario}: [run] lockstep"
        raise ValueError(
            f"{where} and --restart-on-failure: a restarted process joins at the wall "
            "clock's frame, and a lockstep run has no wall clock; use one or the other"
        )
    named_key = _check_signing(opts, scenario)
    run_dir = claim(opts.run_dir, overwrite=opts.overwrite)
    if named_key is None and opts.sign:  # signed by default, with a key of its own
        key = run_dir / "signing.key"
        key.unlink(missing_ok=True)
        opts = dataclasses.replace(opts, signing_key_file=new_key_file(key))
    logs = run_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    sync = run_dir / "sync"
    reset(sync)
    command = opts.command or " ".join(["tsitl", *sys.argv[1:]])
    view = _start_view(opts, run_dir) if opts.view else None
    shared = dataclasses.replace(
        opts,
        sync_dir=sync,
        epoch=None,
        command=command,
        view_url=view.url if view is not None else opts.view_url,
    )
    config = write_options(shared, run_dir / "run.toml", RunOptions)
    exe = [sys.executable, "-m", "emulator.cli"] + (["-v"] if verbose else [])
    layout = RunLayout.of(shared)  # what every process will build from run.toml: checked here
    frames = layout.leader.frames(layout.flight)
    sim_s = len(frames) * scenario.tdma.frame_ms / 1000.0
    pace = _pace(opts.speedup, sim_s) if not opts.is_lockstep(scenario) else LOCKSTEP_PACE
    print(
        f"tsitl up: {scenario.name}, {len(frames)} frames ({sim_s:.1f} s of flight) {pace}, "
        f"run dir {run_dir}",
        flush=True,
    )
    children = [
        Child(
            f"uav{s}",
            [
                *exe,
                "uav",
                "--config",
                str(config),
                "--sysid",
                str(s),
                "--counters",
                str(logs / f"uav{s}.json"),
            ],
            logs / f"uav{s}.log",
        )
        for s in scenario.sysids
    ]
    ground = [*exe, "ground", "--config", str(config), "--run-dir", str(run_dir)]
    # with MAVProxy in the terminal, the live table would write over its console
    ground.append("--progress" if opts.progress and not opts.mavproxy else "--no-progress")
    if shared.view_url is not None:
        ground += ["--view-url", shared.view_url]
    children.append(Child("ground", ground, logs / "ground.log", piped=True))
    env = {**os.environ, PARENT_ENV: str(os.getpid())}  # children die with us
    sup = Supervisor(children, env, sync)
    gcs = _start_mavproxy(shared, run_dir) if opts.mavproxy else None
    try:
        code = _fly(sup, opts, run_dir, scenario.sysids)
        if gcs is not None:
            log.info("MAVProxy ended (%s)", terminate(gcs))
            gcs = None
        if view is not None and code < SIGNALLED:
            _hold_view(view)
        return code
    finally:
        if gcs is not None:
            log.info("MAVProxy ended (%s)", terminate(gcs))
        if view is not None:
            view.stop()


def _start_mavproxy(opts: UpOptions, run_dir: Path) -> subprocess.Popen[bytes]:
    """MAVProxy on the first GCS output, in this terminal (docs/EMULATOR.md, "MAVProxy")."""
    script = find_mavproxy()
    if script is None:
        raise ValueError(
            "--mavproxy: MAVProxy is not installed here or on PATH "
            "(pip install 'telemetric-sitl[gcs]', or make test, which installs every extra)"
        )
    key = None
    if opts.sign and opts.signing_key_file is not None:
        key = Path(opts.signing_key_file).read_text().strip()
    launch = MavProxyLaunch(
        script,
        opts.outputs[0],
        run_dir,
        key_hex=key,
        console=opts.mavproxy_console,
        map=opts.mavproxy_map,
    )
    print(
        f"tsitl up: MAVProxy ({script}) on udpin:{launch.master[0]}:{launch.master[1]}", flush=True
    )
    env = {**os.environ, "MAVLINK20": "1"}
    proc = subprocess.Popen(launch.command(), env=env, cwd=run_dir, preexec_fn=death_signal())  # noqa: PLW1509
    # MAVProxy opens its tlog after its link: once the file is there it takes every
    # frame, the run's first included (its start-up takes seconds on a busy machine)
    tlog = launch.tlog
    deadline = time.monotonic() + MAVPROXY_READY_S
    while not tlog.exists():
        if proc.poll() is not None:
            raise ValueError(f"--mavproxy: MAVProxy exited with code {proc.returncode} at start")
        if time.monotonic() > deadline:
            log.warning(
                "MAVProxy opened no tlog in %.0f s; the run starts anyway", MAVPROXY_READY_S
            )
            break
        time.sleep(0.05)
    print(f"tsitl up: MAVProxy records {tlog}", flush=True)
    return proc


#: how long `up --mavproxy` waits for MAVProxy to open its link and its tlog, s
MAVPROXY_READY_S = 60.0


#: an exit code at or over this is a signal's (128 + its number)
SIGNALLED = 128


def _start_view(opts: UpOptions, run_dir: Path) -> ViewServer:
    """Rerun's viewer for ``--view`` (its files in RUN_DIR/view), or an error saying why not."""
    try:
        server = ViewServer.start(run_dir / "view", web_port=opts.view_port)
    except ImportError as exc:
        raise ValueError(f"--view: {exc}") from exc
    except RuntimeError as exc:
        raise ValueError(f"--view: {exc}") from exc
    print(f"tsitl up: the live view is at {server.page}", flush=True)
    return server


def _hold_view(view: ViewServer) -> None:
    """After the run: the view stays until Ctrl-C (or SIGTERM, SIGHUP)."""
    print(f"tsitl up: the run is over; its view stays at {view.page} until Ctrl-C", flush=True)
    with signals_interrupt():
        try:
            while view.process.poll() is None:
                time.sleep(0.2)
            print(f"tsitl up: the viewer exited ({view.process.returncode})", file=sys.stderr)
        except (KeyboardInterrupt, Interrupted):
            print("tsitl up: the view is closed", file=sys.stderr)


def _fly(sup: Supervisor, opts: UpOptions, run_dir: Path, sysids: tuple[int, ...]) -> int:
    """Start the children, wait for them, report; the exit code (128 + a signal's number)."""
    with signals_interrupt():
        try:
            sup.start()
            if not sup.release():
                return 1
            code = sup.wait(restart_on_failure=opts.restart_on_failure)
            sup.print_output()
            refused = merge_counters(run_dir, [f"uav{s}" for s in sysids])
            if refused:
                said = ", ".join(f"{k} {v}" for k, v in refused.items())
                print(f"refused: {said} (summary.json: processes)", flush=True)
            return code
        except (KeyboardInterrupt, Interrupted) as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
            name = signal.Signals(signum).name
            print(f"tsitl up: {name}, stopping the processes", file=sys.stderr)
            with stopping("tsitl up"):
                sup.stop()
                sup.print_output()
            return SIGNALLED + signum
