"""The ``tsitl`` command line: ``main(argv) -> exit code``, testable without a process."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from emulator.cli.parsing import Help, Parser
from emulator.devices.navigation import ErrorModel
from emulator.fix.snapshot.solve import SNAPSHOT_METHODS as METHODS
from emulator.runtime.run.options import (
    FlightOptions,
    GroundOptions,
    SimulateOptions,
    UavOptions,
    UpOptions,
    add_flags,
    from_args,
)
from emulator.runtime.shells.sync import HandshakeError
from emulator.truth.config import ConfigError
from protocol.extras import MissingExtraError
from protocol.mav import FAILURE_TYPES
from protocol.ports import DEFAULT_BASE_PORT

__all__ = ["main"]

SUMMARY_KEYS = ("frames", "fixes", "lost_slots", "availability", "error_mean_m", "error_rms_m")


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _methods(text: str) -> list[str]:
    out = [m.strip() for m in text.split(",") if m.strip()]
    for m in out:
        if m not in METHODS:
            raise argparse.ArgumentTypeError(
                f"unknown method {m!r}; expected one of {', '.join(METHODS)}"
            )
    return out


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario TOML file (default: scenarios/paper.toml, the paper's flight)",
    )
    p.add_argument(
        "--straight",
        choices=("geodesic", "ecef_chord"),
        default=None,
        help="override the scenario's straight-leg model (ecef_chord: the paper's eq. (1)-(2))",
    )


def _cmd_trajectory(args: argparse.Namespace) -> int:
    from emulator.cli.study import scenario_with, trajectory

    scenario = scenario_with(args.scenario, args.straight)
    return trajectory(scenario, rate_hz=args.rate, csv=args.csv, plot=args.plot)


def _cmd_geometry(args: argparse.Namespace) -> int:
    from emulator.cli.study import geometry, scenario_with

    scenario = scenario_with(args.scenario, args.straight)
    if args.cooperative:
        from emulator.cli.study import cooperative_geometry

        keep = None if args.keep is None else [int(x) for x in args.keep.split(",") if x]
        return cooperative_geometry(
            scenario, k_m=args.k, rate_hz=10.0 if args.rate is None else args.rate, keep=keep,
            jam_at_s=args.jam_at, duration_s=args.duration, plot=args.plot,
            json_path=args.json,
        )  # fmt: skip
    rate = 1.0 if args.rate is None else args.rate
    return geometry(scenario, k_m=args.k, rate_hz=rate, plot=args.plot, json_path=args.json)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from emulator.cli.navigation import navigation
    from emulator.cli.study import scenario_with, sweep

    if args.navigation:
        if args.method is not None:
            raise ValueError("--method: the navigation study runs every configuration; drop it")
        models: list[ErrorModel] = ["fixed", "white"] if args.model == "both" else [args.model]
        return navigation(
            scenario_with(args.scenario, args.straight),
            ks=args.k,
            models=models,
            seeds=args.draws,
            seed=args.seed,
            rate_hz=args.rate if args.rate is not None else 10.0,
            json_path=args.json,
            plots=args.plots,
            command="tsitl sweep " + " ".join(args.argv),
            markdown_path=args.markdown,
        )
    if args.markdown is not None:
        raise ValueError("--markdown: only with --navigation")
    if args.model == "both":
        raise ValueError("--model both: only with --navigation")

    return sweep(
        scenario_with(args.scenario, args.straight),
        ks=args.k,
        methods=args.method if args.method is not None else list(METHODS),
        draws=args.draws,
        model=args.model,
        seed=args.seed,
        rate_hz=args.rate if args.rate is not None else 1.0,
        json_path=args.json,
        plots=args.plots,
        command="tsitl sweep " + " ".join(args.argv),
    )


def _print_summary(summary: dict[str, Any]) -> None:
    from ground.outputs.html import human

    print("summary: " + ", ".join(f"{k} {human(k, summary[k])}" for k in SUMMARY_KEYS))
    if summary.get("members_error"):
        print(f"  the members' navigation error: {summary['members_error']}")
    for w in summary["fault_windows"]:
        print(
            f"  fault {w['index']} {w['kind']} {w['start_s']:g}-{w['end_s']:g} s: "
            f"availability {human('availability', w['availability'])}, "
            f"error mean {human('error_mean_m', w['error_mean_m'])}"
        )
    print(f"digest {summary['digest']}")
    if not summary["complete"]:
        print(f"  incomplete: {summary['frames']} of {summary['frames_planned']} frames flown")
    print(f"-> {summary['run_dir']}/summary.json, metrics.sqlite, error.png, tracks.png")
    for warning in summary.get("warnings", []):
        print(f"WARNING: {warning}")


def _cmd_uav(args: argparse.Namespace) -> int:
    from emulator.runtime.processes.launcher import run_uav

    return run_uav(from_args(UavOptions, args))


def _cmd_ground(args: argparse.Namespace) -> int:
    from emulator.runtime.processes.launcher import run_ground

    _print_summary(run_ground(from_args(GroundOptions, args)))
    return 0


def _cmd_up(args: argparse.Namespace) -> int:
    from emulator.runtime.processes.launcher import up

    return up(from_args(UpOptions, args), verbose=args.verbose)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from emulator.runtime.modes.simulate import simulate

    _print_summary(simulate(from_args(SimulateOptions, args), processes=args.processes))
    return 0


def _cmd_fault(args: argparse.Namespace) -> int:
    from emulator.cli.fault import run_fault

    return run_fault(args)


def _cmd_campaign(args: argparse.Namespace) -> int:
    from emulator.cli.study import campaign

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected an integer >= 1")
    out = args.out or Path("runs") / f"campaign-{args.grid.stem}"
    return campaign(
        args.grid, out, scheduler=args.scheduler, workers=args.workers,
        dry_run=args.dry_run, progress=args.progress,
    )  # fmt: skip


def _cmd_demo(args: argparse.Namespace) -> int:
    from emulator.cli.study import demo

    return demo(
        args.scenario,
        args.run_dir,
        speedup=args.speedup,
        base_port=args.base_port,
        overwrite=args.overwrite,
    )


def _sub(
    sub: Any, name: str, help: str, func: Callable[[argparse.Namespace], int]
) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(name, help=help, formatter_class=Help)
    p.set_defaults(func=func)
    return p


def _study_parsers(sub: Any) -> None:
    p = _sub(sub, "trajectory", "write the truth tracks of the scenario's flight", _cmd_trajectory)
    _add_scenario(p)
    p.add_argument("--rate", type=float, default=10.0, help="samples per second (default 10)")
    p.add_argument("--csv", type=Path, required=True, help="output CSV path")
    p.add_argument("--plot", type=Path, default=None, help="output PNG path (like Figure 3)")

    p = _sub(sub, "sweep", "the paper's error study: Monte Carlo over k (Figures 9-19)", _cmd_sweep)
    _add_scenario(p)
    p.add_argument("--k", type=_floats, required=True, help="comma-separated k values")
    p.add_argument("--draws", type=int, default=20, help="Monte Carlo draws per k (default 20)")
    p.add_argument(
        "--model",
        choices=("fixed", "white", "both"),
        default="fixed",
        help="both: fixed and white (--navigation only)",
    )
    p.add_argument(
        "--method",
        type=_methods,
        default=None,
        help="comma-separated (default: every snapshot method)",
    )
    p.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        help="epochs per second (default 1; 10, the frame rate, with --navigation)",
    )
    p.add_argument(
        "--navigation",
        action="store_true",
        help="the navigation study: every configuration against its bound "
        "(docs/NAVIGATION.md); --draws is then the number of seeds",
    )
    p.add_argument(
        "--markdown", type=Path, default=None, help="--navigation: also its tables as Markdown"
    )
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--plots", type=Path, default=None, help="directory for the PNG plots")

    p = _sub(sub, "geometry", "Cramér-Rao bounds along the flight, and what helps", _cmd_geometry)
    _add_scenario(p)
    p.add_argument("--k", type=float, default=0.5, help="range error, m, 1-sigma (default 0.5)")
    p.add_argument(
        "--rate", type=float, default=None,
        help="epochs per second (default 1; with --cooperative 10, the frame rate)",
    )  # fmt: skip
    p.add_argument("--plot", type=Path, default=None, help="output PNG path")
    p.add_argument("--json", type=Path, default=None, help="output JSON path")
    p.add_argument(
        "--cooperative", action="store_true",
        help="every UAV's bound from every pair's two-way range, its GNSS, baro and inertial",
    )  # fmt: skip
    p.add_argument(
        "--keep", default=None, metavar="SYSIDS",
        help="--cooperative: only these UAVs keep GNSS (comma-separated; default: the "
        "scenario's gnss_jammer faults decide)",
    )  # fmt: skip
    p.add_argument("--jam-at", type=float, default=10.0,
                   help="--keep: when the others lose GNSS, s (default 10)")  # fmt: skip
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="--cooperative: sim seconds from the start (default: the whole flight)",
    )

    p = _sub(sub, "campaign", "a grid of in-memory runs on Dask, one table", _cmd_campaign)
    p.add_argument("grid", type=Path, help="the grid file (TOML; see docs/CAMPAIGNS.md)")
    p.add_argument("--out", type=Path, default=None, help="default: runs/campaign-<grid name>")
    p.add_argument(
        "--scheduler",
        default=None,
        help="an existing Dask cluster, tcp://HOST:8786 (default: a local cluster, embedded)",
    )
    p.add_argument("--workers", type=int, default=None, help="local workers (default: cores)")
    p.add_argument("--dry-run", action="store_true", help="list the cells, run nothing")
    p.add_argument("--no-progress", dest="progress", action="store_false")

    p = _sub(sub, "demo", "the main job: run the paper's flight end to end", _cmd_demo)
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (default: paper)")
    p.add_argument("--run-dir", type=Path, default=None, help="default: a fresh runs/<time>")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --run-dir")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="pace the flight at this many sim s per wall s (default: lockstep, no slot lost)",
    )
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="moves every port")


def _run_parsers(sub: Any) -> None:
    roles: tuple[tuple[str, str, type[FlightOptions], Callable[[argparse.Namespace], int]], ...] = (
        ("uav", "one UAV process (member or leader by its sysid)", UavOptions, _cmd_uav),
        ("ground", "the ground monitor process", GroundOptions, _cmd_ground),
        ("up", "start every UAV process and the ground on this host", UpOptions, _cmd_up),
        ("simulate", "the same run as `up`, in memory without sockets", SimulateOptions,
         _cmd_simulate),
    )  # fmt: skip
    for name, help, cls, func in roles:
        p = _sub(sub, name, help, func)
        add_flags(p, cls)
        if name == "simulate":
            p.add_argument(
                "--processes",
                type=int,
                choices=(1, 2),
                default=2 if (os.cpu_count() or 1) > 1 else 1,
                help="2: the ground (store, tlog, plots) in a process of its own beside the "
                "UAVs, the same result sooner; 1: all in one (default: 2 on 2 cores or more)",
            )

    p = _sub(
        sub, "fault", "inject or clear a fault, or set SIM_* parameters, at runtime", _cmd_fault
    )
    p.add_argument("--sysid", type=int, required=True, help="the UAV to address")
    p.add_argument("--via", choices=("ground", "direct"), default="ground")
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="instance 0's base")
    p.add_argument("--instance", type=int, default=0, help="the run instance (0..49)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the answer")
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="sign with this key file (tsitl up signs with RUN_DIR/signing.key)",
    )
    fsub = p.add_subparsers(dest="action", required=True)
    q = fsub.add_parser("link", help="MAV_CMD_INJECT_FAILURE on the UAV's MAVLink signal")
    q.add_argument("type", choices=tuple(FAILURE_TYPES))
    q = fsub.add_parser("set", help="PARAM_SET a SIM_* parameter")
    q.add_argument("name")
    q.add_argument("value", type=float)
    fsub.add_parser("params", help="PARAM_REQUEST_LIST: list the SIM_* parameters")


def _cmd_replay(args: argparse.Namespace) -> int:
    import json

    from emulator.runtime.modes.replay import recorded_options, replay
    from emulator.runtime.run.rundir import find_run

    source = find_run(args.source)  # a demo's directory: its flight/
    opts = recorded_options(
        source, method=args.method, scenario=args.scenario, run_dir=args.run_dir,
        overwrite=args.overwrite, command="tsitl replay " + " ".join(args.argv),
    )  # fmt: skip
    said = source / "summary.json"
    recorded = json.loads(said.read_text()) if said.exists() else {}
    print(f"tsitl replay: {source}/flight.tlog through {opts.method!r}, in memory", flush=True)
    summary = replay(source, opts, tlog=args.tlog, progress=sys.stdout.isatty())
    _print_summary(summary)
    print(f"replay: {summary['replay_sim_s_per_wall_s']:.0f} sim seconds per wall second")
    before, flown, now = recorded.get("digest"), recorded.get("method"), summary["method"]
    if before is None:
        print("digest: the recording has no summary.json to compare with")
    elif before == summary["digest"]:
        print(f"digest: the recording's ({before[:16]}), the same flight bit for bit")
    elif flown != now:
        print(f"digest: a new one, as expected: the recording flew {flown!r}, this {now!r}")
    elif args.tlog is not None:
        print(
            f"digest: not the run's own ({str(before)[:16]}): {args.tlog} holds other "
            "frames than the ground's flight.tlog (a GCS that started late, or lost some)"
        )
    else:
        print(
            f"digest DIFFERS from the recording's ({str(before)[:16]}) with its own method "
            f"{flown!r}: a bug, please report it"
        )
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    import json

    from emulator.runtime.modes import verify

    args.file = args.file or verify.REFERENCE_FILE
    if args.duration is not None:  # no reference: this machine's digests, as JSON
        print(json.dumps(verify.digests(args.duration, workers=args.workers), indent=2))
        return 0
    if args.write:
        for ref in verify.write_references(args.file, workers=args.workers):
            print(f"{ref.label:<32} {ref.digest[:16]}")
        print(f"wrote {args.file}")
        return 0
    refs = [r for r in verify.load_references(args.file) if r.quick or not args.quick]
    print(f"tsitl verify: {len(refs)} runs in memory against {args.file}", flush=True)
    verdicts = verify.verify(refs, workers=args.workers, done=lambda v: print(v.line(), flush=True))
    differ = [v for v in verdicts if not v.match]
    if differ:
        print(
            f"{len(differ)} of {len(verdicts)} DIFFER: this machine computes other numbers than "
            "the reference; see README, Troubleshooting"
        )
        return 1
    print(f"all {len(verdicts)} MATCH")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from emulator.runtime.modes.verify import reference_verdict
    from emulator.runtime.view.show import find_run
    from ground.outputs.html import write_report

    run_dir = find_run(args.run_dir)  # the demo's directory: its flight/
    print(f"report -> {write_report(run_dir, args.out, reference=reference_verdict)}")
    return 0


def _cmd_keygen(args: argparse.Namespace) -> int:
    from protocol.signing import new_key_file

    path: Path = args.path
    if path.exists() and not args.replace:
        raise ValueError(f"{path}: a key file is there already (--replace: a new key)")
    path.unlink(missing_ok=True)
    new_key_file(path)
    print(f"signing key -> {path} (mode 0600; give it with --signing-key, or to a GCS)")
    return 0


def _cmd_dialect(args: argparse.Namespace) -> int:
    from protocol import dialect

    if args.install and args.uninstall:
        raise ValueError("--install and --uninstall: give one")
    if args.install:
        for path in dialect.install(args.into):
            print(f"wrote {path}")
        print(f"decode by name with: mavlogdump.py --dialect {dialect.INSTALLED_NAME} FILE.tlog")
        return 0
    if args.uninstall:
        for path in dialect.uninstall(args.into):
            print(f"removed {path}")
        return 0
    state = (
        "installed" if dialect.installed(args.into) else "not installed (tsitl dialect --install)"
    )
    print(f"dialect {dialect.DIALECT_XML} ({state} for pymavlink's tools)")
    return 0


class _VersionAction(argparse.Action):
    """``--version``: what runs would record as their environment, then exit."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kw: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from emulator.runtime.run.environment import versions

        for name, value in versions().items():
            print(f"{name:<16} {value}")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tsitl",
        formatter_class=Help,
        description="telemetric-sitl: a UAV formation positioning its leader without satellites",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    parser.add_argument(
        "--version", action=_VersionAction, help="the versions of the numerical stack and the BLAS"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _study_parsers(sub)
    _run_parsers(sub)
    p = _sub(sub, "replay", "a recorded run's flight.tlog through the leader again", _cmd_replay)
    p.add_argument("source", type=Path, help="the recorded run directory")
    p.add_argument("--method", default=None, help="the leader's fix method (default: the run's)")
    p.add_argument("--scenario", type=Path, default=None, help="default: the run's scenario")
    p.add_argument("--run-dir", type=Path, default=None, help="default: a fresh runs/<time>")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --run-dir")
    p.add_argument(
        "--tlog",
        type=Path,
        default=None,
        help="another recording of the run, e.g. a GCS's with --forward-ranging "
        "(default: SOURCE/flight.tlog)",
    )
    p = _sub(
        sub,
        "verify",
        "fly the shipped scenarios in memory against their reference digests",
        _cmd_verify,
    )
    p.add_argument("--quick", action="store_true", help="the 60 s runs only (not the whole flight)")
    p.add_argument("--write", action="store_true", help="fly them and write the reference file")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="print every shipped scenario's digest for this many sim s, as JSON (no reference)",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    p.add_argument(
        "--file", type=Path, default=None, help="the reference file (default: the shipped one)"
    )
    from emulator.cli.view import parsers as view_parsers

    view_parsers(sub, _sub)
    p = _sub(sub, "report", "one self-contained HTML page of a run", _cmd_report)
    p.add_argument("run_dir", type=Path, help="the run directory")
    p.add_argument("--out", type=Path, default=None, help="default: RUN_DIR/report.html")
    p = _sub(sub, "keygen", "a new random MAVLink 2 signing key file (mode 0600)", _cmd_keygen)
    p.add_argument("path", type=Path, help="the key file to write (64 hex characters)")
    p.add_argument("--replace", action="store_true", help="replace a key already there")
    p = _sub(sub, "dialect", "the MAVLink dialect: install it for pymavlink's tools", _cmd_dialect)
    p.add_argument(
        "--install",
        action="store_true",
        help="write telemetric.py and .xml into pymavlink's dialects/v20",
    )
    p.add_argument("--uninstall", action="store_true", help="remove what --install wrote")
    p.add_argument(
        "--into", type=Path, default=None, help="another dialect folder (default: pymavlink's)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsitl``; returns the process exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)[1:]
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except HandshakeError as exc:
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except MissingExtraError as exc:  # an optional extra this command needs
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a port taken, a host that does not resolve, a full disk
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 1
    return code
