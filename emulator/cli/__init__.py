"""The ``tsitl`` command line: ``main(argv) -> exit code``, testable without a process.

Every command is a row of :data:`COMMANDS`: its name, what it does, the
options dataclass its flags are made from (emulator.runtime.run.flags) and
the function that runs it (emulator.cli.commands). A role of a run (`uav`,
`ground`, `up`, `simulate`) also reads ``--config FILE``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any

from emulator.cli import commands as c
from emulator.cli.options import (
    CampaignOptions,
    DemoOptions,
    DialectOptions,
    ExportOptions,
    FaultLinkOptions,
    FaultOptions,
    FaultParamsOptions,
    FaultSetOptions,
    GeometryOptions,
    GlobalOptions,
    KeygenOptions,
    ReplayOptions,
    ReportOptions,
    SweepOptions,
    TrajectoryOptions,
    VerifyOptions,
    ViewOptions,
)
from emulator.cli.parsing import Help, Parser
from emulator.cli.view import cmd_export, cmd_view
from emulator.runtime.run.flags import add_flags, from_args
from emulator.runtime.run.options import GroundOptions, SimulateOptions, UavOptions, UpOptions
from emulator.runtime.shells.sync import HandshakeError
from emulator.truth.config import ConfigError
from protocol.extras import MissingExtraError

__all__ = ["COMMANDS", "main"]

Handler = Callable[[argparse.Namespace], int]

#: (name, what it does, its options, its function, whether it reads --config FILE)
COMMANDS: tuple[tuple[str, str, type, Handler, bool], ...] = (
    ("trajectory", "write the truth tracks of the scenario's flight", TrajectoryOptions,
     c.cmd_trajectory, False),
    ("sweep", "the paper's error study: Monte Carlo over k (Figures 9-19)", SweepOptions,
     c.cmd_sweep, False),
    ("geometry", "Cramér-Rao bounds along the flight, and what helps", GeometryOptions,
     c.cmd_geometry, False),
    ("campaign", "a grid of in-memory runs on Dask, one table", CampaignOptions,
     c.cmd_campaign, False),
    ("demo", "the main job: run the paper's flight end to end", DemoOptions, c.cmd_demo, False),
    ("uav", "one UAV process (member or leader by its sysid)", UavOptions, c.cmd_uav, True),
    ("ground", "the ground monitor process", GroundOptions, c.cmd_ground, True),
    ("up", "start every UAV process and the ground on this host", UpOptions, c.cmd_up, True),
    ("simulate", "the same run as `up`, in memory without sockets", SimulateOptions,
     c.cmd_simulate, True),
    ("fault", "inject or clear a fault, or set SIM_* parameters, at runtime", FaultOptions,
     c.cmd_fault, False),
    ("replay", "a recorded run's flight.tlog through the leader again", ReplayOptions,
     c.cmd_replay, False),
    ("verify", "fly the shipped scenarios in memory against their reference digests",
     VerifyOptions, c.cmd_verify, False),
    ("view", "a finished run in Rerun's viewer, in a browser on 127.0.0.1", ViewOptions,
     cmd_view, False),
    ("export", "a run's tracks for other tools", ExportOptions, cmd_export, False),
    ("report", "one self-contained HTML page of a run", ReportOptions, c.cmd_report, False),
    ("keygen", "a new random MAVLink 2 signing key file (mode 0600)", KeygenOptions,
     c.cmd_keygen, False),
    ("dialect", "the MAVLink dialect: install it for pymavlink's tools", DialectOptions,
     c.cmd_dialect, False),
)  # fmt: skip

#: `tsitl fault`'s actions: (name, what it does, its options)
FAULT_ACTIONS: tuple[tuple[str, str, type], ...] = (
    ("link", "MAV_CMD_INJECT_FAILURE on the UAV's MAVLink signal", FaultLinkOptions),
    ("set", "PARAM_SET a SIM_* parameter", FaultSetOptions),
    ("params", "PARAM_REQUEST_LIST: list the SIM_* parameters", FaultParamsOptions),
)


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
    add_flags(parser, GlobalOptions)
    parser.add_argument(
        "--version", action=_VersionAction, help="the versions of the numerical stack and the BLAS"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help, cls, func, config in COMMANDS:
        p = sub.add_parser(name, help=help, formatter_class=Help)
        p.set_defaults(func=func, options=cls)
        add_flags(p, cls, config=config)
        if cls is FaultOptions:
            actions = p.add_subparsers(dest="action", required=True)
            for action, what, kind in FAULT_ACTIONS:
                add_flags(actions.add_parser(action, help=what, formatter_class=Help), kind)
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
        opts = from_args(args.options, args)  # the command's dataclass checks what was given
        for f in dataclasses.fields(opts):  # and gives the defaults of what was not
            setattr(args, f.name, getattr(opts, f.name))
        code: int = args.func(args)
    except (ConfigError, HandshakeError, MissingExtraError, ValueError) as exc:
        # a bad value, a handshake refused, an optional extra missing
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a port taken, a host that does not resolve, a full disk
        print(f"tsitl: error: {exc}", file=sys.stderr)
        return 1
    return code
