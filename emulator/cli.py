"""The ``tsitl`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from emulator.config import ConfigError
from emulator.scenario import Scenario

__all__ = ["main"]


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


def _scenario(args: argparse.Namespace) -> Scenario:
    """The scenario file with the command-line overrides applied."""
    import dataclasses

    from emulator.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if getattr(args, "straight", None) is not None:
        flight = dataclasses.replace(scenario.flight, straight=args.straight)
        scenario = dataclasses.replace(scenario, flight=flight)
    return scenario


def _cmd_trajectory(args: argparse.Namespace) -> int:
    from emulator.tracks import plot_tracks, write_csv
    from emulator.trajectory import FormationFlight

    scenario = _scenario(args)
    flight = FormationFlight(scenario)
    truth = flight.states(flight.times(args.rate))
    rows = write_csv(truth, args.csv)
    print(
        f"{scenario.name}: {flight.duration_s:.1f} s of flight, {len(truth.t_s)} epochs at "
        f"{args.rate:g} Hz, {rows} rows -> {args.csv}"
    )
    if args.plot is not None:
        plot_tracks(truth, [u.name for u in scenario.uavs], args.plot)
        print(f"plot -> {args.plot}")
    return 0


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _methods(text: str) -> list[str]:
    from emulator.fix import METHODS

    out = [m.strip() for m in text.split(",") if m.strip()]
    for m in out:
        if m not in METHODS:
            raise argparse.ArgumentTypeError(
                f"unknown method {m!r}; expected one of {', '.join(METHODS)}"
            )
    return out


def _cmd_sweep(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from emulator.sweep import run_sweep
    from emulator.sweep_plots import plot_against_k, plot_trace
    from emulator.trajectory import FormationFlight

    scenario = _scenario(args)
    flight = FormationFlight(scenario)
    truth = flight.states(flight.times(args.rate))
    seed = scenario.seed if args.seed is None else args.seed
    total = len(args.k) * len(args.method) * args.draws
    console = Console(stderr=True)
    with Progress(
        TextColumn("sweep"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} draws"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task("sweep", total=total)
        rows, traces = run_sweep(
            truth,
            args.k,
            args.method,
            draws=args.draws,
            model=args.model,
            seed=seed,
            progress=lambda n: bar.advance(task, n),
        )
    doc = {
        "scenario": scenario.name,
        "straight": scenario.flight.straight,
        "seed": seed,
        "rate_hz": args.rate,
        "command": "tsitl sweep " + " ".join(args.argv),
        "rows": [r.to_dict() for r in rows],
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=2) + "\n")
    table = Table(
        title=f"k sweep, model {args.model}, {args.draws} draws x {len(truth.t_s)} epochs"
    )
    for col in ("k", "method", "mean m", "var m²", "rms m", "p95 m", "|Δd| min-max m"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            f"{r.k:g}",
            r.method,
            f"{r.error_mean_m:.4g}",
            f"{r.error_var_m2:.4g}",
            f"{r.error_rms_m:.4g}",
            f"{r.error_p95_m:.4g}",
            f"{r.range_error_min_m:.3g}-{r.range_error_max_m:.3g}",
        )
    Console(width=max(120, Console().width)).print(table)
    print(f"json -> {args.json}")
    if args.plots is not None:
        names = [m.name for m in scenario.members]
        for k in args.k:
            sel = [t for t in traces if t.k == k]
            plot_trace(sel, names, args.plots)
        plot_against_k(rows, args.plots)
        print(f"plots -> {args.plots}/")
    return 0


def _add_run(p: argparse.ArgumentParser, *, process: bool) -> None:
    """Flags shared by `uav`, `ground` and `up`; each overrides the scenario only when given."""
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (default: paper)")
    p.add_argument("--speedup", type=float, default=None, help="sim seconds per wall second")
    p.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    p.add_argument("--k", type=float, default=None, help="members' navigation error k (m)")
    p.add_argument("--model", choices=("fixed", "white"), default=None)
    p.add_argument("--duration", type=float, default=None, help="sim seconds (default: all)")
    p.add_argument("--start", type=float, default=None, help="sim time of the first frame, s")
    p.add_argument("--base-port", type=int, default=None, help="UAV N on B+10N, ground B+100")
    p.add_argument("--method", choices=("paper", "closed_form", "wls"), default=None)
    p.add_argument("--no-align", action="store_true", help="do not bring ranges to one epoch")
    p.add_argument("--gcs", default=None, help="GCS output HOST:PORT (default 127.0.0.1:14550)")
    p.add_argument("--bind", default=None, help="address to bind (default 127.0.0.1)")
    p.add_argument("--uav-host", default=None, help="UAV address, may hold {sysid}")
    p.add_argument("--ground-host", default=None, help="ground address (default 127.0.0.1)")
    if process:
        p.add_argument("--epoch", type=float, default=None, help="wall time of sim time --start")
        p.add_argument("--sync-dir", type=Path, default=None, help="(tsitl up) start handshake")


def _cmd_uav(args: argparse.Namespace) -> int:
    from emulator.launcher import options_from_args, run_uav

    return run_uav(options_from_args(args), args.sysid)


def _cmd_ground(args: argparse.Namespace) -> int:
    from emulator.launcher import options_from_args, run_ground_process

    summary = run_ground_process(options_from_args(args))
    keys = ("frames", "fixes", "lost_slots", "availability", "error_mean_m", "error_rms_m")
    print("summary: " + ", ".join(f"{k} {summary[k]}" for k in keys))
    print(f"digest {summary['digest']}")
    print(f"-> {args.run_dir}/summary.json, metrics.sqlite, error.png, tracks.png")
    return 0


def _cmd_up(args: argparse.Namespace) -> int:
    from emulator.launcher import options_from_args, up

    return up(options_from_args(args), verbose=args.verbose)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from emulator.launcher import options_from_args
    from emulator.simnet import simulate

    summary = simulate(options_from_args(args))
    keys = ("frames", "fixes", "lost_slots", "availability", "error_mean_m", "error_rms_m")
    print("summary: " + ", ".join(f"{k} {summary[k]}" for k in keys))
    for w in summary["fault_windows"]:
        print(
            f"  fault {w['index']} {w['kind']} {w['start_s']:g}-{w['end_s']:g} s: "
            f"availability {w['availability']}, error mean {w['error_mean_m']}"
        )
    print(f"digest {summary['digest']}")
    print(f"-> {args.run_dir}/summary.json, metrics.sqlite, error.png, tracks.png")
    return 0


def _cmd_fault(args: argparse.Namespace) -> int:
    from emulator.faultcli import run_fault

    return run_fault(args)


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job: the paper's flight as five UAV processes and the ground, then the k study."""
    from emulator.launcher import RunOptions, up

    run_dir: Path = args.run_dir
    ns = argparse.Namespace(
        scenario=args.scenario,
        straight=None,
        rate=10.0,
        csv=run_dir / "truth.csv",
        plot=run_dir / "tracks.png",
    )
    code = _cmd_trajectory(ns)
    if code != 0:
        return code
    from emulator.scenario import DEFAULT_SCENARIO

    scenario = DEFAULT_SCENARIO if args.scenario is None else args.scenario
    code = up(RunOptions(scenario_path=scenario, speedup=args.speedup, run_dir=run_dir / "flight"))
    if code != 0:
        return code
    sweep = argparse.Namespace(
        scenario=args.scenario,
        straight=None,
        k=[0.0, 0.5, 3.0],
        draws=10,
        model="fixed",
        method=["paper", "closed_form", "wls"],
        seed=None,
        rate=1.0,
        json=run_dir / "sweep.json",
        plots=run_dir / "sweep",
        argv=["--k", "0,0.5,3", "--draws", "10"],
    )
    return _cmd_sweep(sweep)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsitl",
        description="telemetric-sitl: a UAV formation positioning its leader without satellites",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("trajectory", help="write the truth tracks of the scenario's flight")
    _add_scenario(p)
    p.add_argument("--rate", type=float, default=10.0, help="samples per second (default 10)")
    p.add_argument("--csv", type=Path, required=True, help="output CSV path")
    p.add_argument("--plot", type=Path, default=None, help="output PNG path (like Figure 3)")
    p.set_defaults(func=_cmd_trajectory)

    p = sub.add_parser("sweep", help="the paper's error study: Monte Carlo over k (Figures 9-19)")
    _add_scenario(p)
    p.add_argument("--k", type=_floats, required=True, help="comma-separated k values")
    p.add_argument("--draws", type=int, default=20, help="Monte Carlo draws per k (default 20)")
    p.add_argument("--model", choices=("fixed", "white"), default="fixed")
    p.add_argument(
        "--method", type=_methods, default=["paper", "closed_form", "wls"], help="comma-separated"
    )
    p.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    p.add_argument("--rate", type=float, default=1.0, help="epochs per second (default 1)")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--plots", type=Path, default=None, help="directory for the PNG plots")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("uav", help="one UAV process (member or leader by its sysid)")
    _add_run(p, process=True)
    p.add_argument("--sysid", type=int, required=True)
    p.set_defaults(func=_cmd_uav)

    p = sub.add_parser("ground", help="the ground monitor process")
    _add_run(p, process=True)
    p.add_argument("--run-dir", type=Path, default=Path("runs/latest"))
    p.add_argument("--no-progress", action="store_true", help="no live table")
    p.set_defaults(func=_cmd_ground)

    p = sub.add_parser("up", help="start five UAV processes and the ground on loopback")
    _add_run(p, process=False)
    p.add_argument("--run-dir", type=Path, default=Path("runs/latest"))
    p.add_argument("--no-progress", action="store_true", help="no live table")
    p.set_defaults(func=_cmd_up)

    p = sub.add_parser("simulate", help="the same run as `up`, in one process without sockets")
    _add_run(p, process=False)
    p.add_argument("--run-dir", type=Path, default=Path("runs/latest"))
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("fault", help="inject or clear a fault, or set SIM_* parameters, at runtime")
    p.add_argument("--sysid", type=int, required=True, help="the UAV to address")
    p.add_argument("--via", choices=("ground", "direct"), default="ground")
    p.add_argument("--base-port", type=int, default=14600)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the answer")
    fsub = p.add_subparsers(dest="action", required=True)
    q = fsub.add_parser("link", help="MAV_CMD_INJECT_FAILURE on the UAV's MAVLink signal")
    q.add_argument("type", choices=("ok", "off", "intermittent", "garbage", "delayed"))
    q = fsub.add_parser("set", help="PARAM_SET a SIM_* parameter")
    q.add_argument("name")
    q.add_argument("value", type=float)
    fsub.add_parser("params", help="PARAM_REQUEST_LIST: list the SIM_* parameters")
    p.set_defaults(func=_cmd_fault)

    p = sub.add_parser("demo", help="the main job: run the paper's flight end to end")
    _add_scenario(p)
    p.add_argument("--run-dir", type=Path, default=Path("runs/demo"))
    p.add_argument("--speedup", type=float, default=25.0, help="default 25: about a minute")
    p.set_defaults(func=_cmd_demo)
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
    except ValueError as exc:
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a port taken, a host that does not resolve, a full disk
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
