"""The ``tsitl`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from emulator.config import ConfigError

__all__ = ["main"]


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario TOML file (default: scenarios/paper.toml, the paper's flight)",
    )


def _cmd_trajectory(args: argparse.Namespace) -> int:
    from emulator.scenario import load_scenario
    from emulator.tracks import plot_tracks, write_csv
    from emulator.trajectory import FormationFlight

    scenario = load_scenario(args.scenario)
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


def _cmd_demo(args: argparse.Namespace) -> int:
    run_dir: Path = args.run_dir
    ns = argparse.Namespace(
        scenario=args.scenario,
        rate=10.0,
        csv=run_dir / "truth.csv",
        plot=run_dir / "tracks.png",
    )
    return _cmd_trajectory(ns)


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

    p = sub.add_parser("demo", help="the main job: run the paper's flight end to end")
    _add_scenario(p)
    p.add_argument("--run-dir", type=Path, default=Path("runs/demo"))
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsitl``; returns the process exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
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
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
