"""The options of every `tsitl` command that is not a run's role, one dataclass each.

Each field is its flag (emulator.runtime.run.flags.opt): the parser is made from
these declarations and the command gets the built, checked dataclass. A flag
that several commands take is declared once and reused (``--scenario``,
``--run-dir``, ``--base-port``, ``--signing-key``: emulator.runtime.run.options),
and a method is named in the registry's one vocabulary (emulator.fix.registry).
The roles' own options (`tsitl uav`, `ground`, `up`, `simulate`) are
emulator.runtime.run.options'.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from emulator.fix.registry import MethodError, resolve, snapshot_methods
from emulator.runtime.run.flags import opt, reuse
from emulator.runtime.run.options import FlightOptions, RunOptions, SimulateOptions
from ground.outputs.export import ExportFormat
from protocol.mav import FAILURE_TYPES

__all__ = [
    "CampaignOptions",
    "DemoOptions",
    "DialectOptions",
    "ExportOptions",
    "FaultLinkOptions",
    "FaultOptions",
    "FaultParamsOptions",
    "FaultSetOptions",
    "GeometryOptions",
    "GlobalOptions",
    "KeygenOptions",
    "ReplayOptions",
    "ReportOptions",
    "SweepOptions",
    "TrajectoryOptions",
    "VerifyOptions",
    "ViewOptions",
]


def floats(text: str) -> tuple[float, ...]:
    """``0.1,0.5,1`` into numbers."""
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def sysids(text: str) -> tuple[int, ...]:
    """``4,5`` into sysids."""
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated sysids, got {text!r}") from None


def snapshot_method_list(text: str) -> tuple[str, ...]:
    """Comma-separated methods of the registry that the k study runs (its snapshot ones)."""
    out = tuple(m.strip() for m in text.split(",") if m.strip())
    allowed = snapshot_methods()
    for m in out:
        if m in allowed:
            continue
        try:
            resolve(m)  # not a method at all: the registry's own words
        except MethodError as exc:
            raise argparse.ArgumentTypeError(
                f"method {m!r} cannot run in the k study: {exc}"
            ) from None
        why = f"it runs the snapshot methods of the ranges alone: {', '.join(allowed)}"
        raise argparse.ArgumentTypeError(f"method {m!r} cannot run in the k study: {why}")
    return out


@dataclass(frozen=True)
class GlobalOptions:
    """What every command takes."""

    verbose: bool = opt(False, "log at DEBUG level", flag=("-v", "--verbose"))


@dataclass(frozen=True)
class ScenarioChoice:
    """A study's scenario, and the straight legs' model it may override."""

    scenario: Path = reuse(FlightOptions, "scenario")
    straight: Literal["geodesic", "ecef_chord"] | None = opt(
        None, "override the scenario's straight-leg model (ecef_chord: the paper's eq. (1)-(2))"
    )


@dataclass(frozen=True)
class TrajectoryOptions(ScenarioChoice):
    """`tsitl trajectory`."""

    rate: float = opt(10.0, "samples per second")
    csv: Path | None = opt(None, "output CSV path", required=True)
    plot: Path | None = opt(None, "output PNG path (like Figure 3)")


@dataclass(frozen=True)
class SweepOptions(ScenarioChoice):
    """`tsitl sweep`."""

    k: tuple[float, ...] = opt((), "comma-separated k values", required=True, parse=floats)
    draws: int = opt(20, "Monte Carlo draws per k")
    model: Literal["fixed", "white", "both"] = opt(
        "fixed", "both: fixed and white (--navigation only)"
    )
    method: tuple[str, ...] | None = opt(
        None, "comma-separated (default: every snapshot method)", parse=snapshot_method_list
    )
    seed: int | None = opt(None, "default: the scenario's seed")
    rate: float | None = opt(
        None, "epochs per second (default 1; 10, the frame rate, with --navigation)"
    )
    navigation: bool = opt(
        False,
        "the navigation study: every configuration against its bound (docs/NAVIGATION.md); "
        "--draws is then the number of seeds",
    )
    markdown: Path | None = opt(None, "--navigation: also its tables as Markdown")
    json: Path | None = opt(None, "the study's results, JSON", required=True)
    plots: Path | None = opt(None, "directory for the PNG plots")


@dataclass(frozen=True)
class GeometryOptions(ScenarioChoice):
    """`tsitl geometry`."""

    k: float = opt(0.5, "range error, m, 1-sigma")
    rate: float | None = opt(
        None, "epochs per second (default 1; with --cooperative 10, the frame rate)"
    )
    plot: Path | None = opt(None, "output PNG path")
    json: Path | None = opt(None, "output JSON path")
    cooperative: bool = opt(
        False, "every UAV's bound from every pair's two-way range, its GNSS, baro and inertial"
    )
    keep: tuple[int, ...] | None = opt(
        None,
        "--cooperative: only these UAVs keep GNSS (comma-separated; default: the scenario's "
        "gnss_jammer faults decide)",
        parse=sysids,
        metavar="SYSIDS",
    )
    jam_at: float = opt(10.0, "--keep: when the others lose GNSS, s")
    duration: float | None = opt(
        None, "--cooperative: sim seconds from the start (default: the whole flight)"
    )


@dataclass(frozen=True)
class CampaignOptions:
    """`tsitl campaign`."""

    grid: Path | None = opt(None, "the grid file (TOML; see docs/CAMPAIGNS.md)", positional=True)
    out: Path | None = opt(None, "default: runs/campaign-<grid name>")
    scheduler: str | None = opt(
        None, "an existing Dask cluster, tcp://HOST:8786 (default: a local cluster, embedded)"
    )
    workers: int | None = opt(None, "local workers (default: cores)")
    dry_run: bool = opt(False, "list the cells, run nothing")
    progress: bool = opt(True, "show the campaign's progress")

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"--workers {self.workers}: expected an integer >= 1")


@dataclass(frozen=True)
class DemoOptions:
    """`tsitl demo`."""

    scenario: Path = reuse(FlightOptions, "scenario")
    run_dir: Path | None = reuse(SimulateOptions, "run_dir")
    overwrite: bool = reuse(SimulateOptions, "overwrite")
    speedup: float | None = opt(
        None, "pace the flight at this many sim s per wall s (default: lockstep, no slot lost)"
    )
    base_port: int = reuse(RunOptions, "base_port")


@dataclass(frozen=True)
class FaultOptions:
    """`tsitl fault`: whom to address, and how."""

    sysid: int = opt(0, "the UAV to address", required=True)
    via: Literal["ground", "direct"] = opt("ground", "through the ground, or to the UAV's port")
    base_port: int = reuse(RunOptions, "base_port")
    instance: int = reuse(RunOptions, "instance")
    host: str = opt("127.0.0.1", "the host the run is on")
    timeout: float = opt(3.0, "seconds to wait for the answer")
    signing_key_file: Path | None = reuse(
        FlightOptions, "signing_key_file",
        help="sign with this key file (tsitl up signs with RUN_DIR/signing.key)",
    )  # fmt: skip


@dataclass(frozen=True)
class FaultLinkOptions:
    """`tsitl fault ... link TYPE`: MAV_CMD_INJECT_FAILURE on the UAV's MAVLink signal."""

    type: str | None = opt(None, "the failure type", positional=True, choices=tuple(FAILURE_TYPES))


@dataclass(frozen=True)
class FaultSetOptions:
    """`tsitl fault ... set NAME VALUE`: PARAM_SET a SIM_* parameter."""

    name: str | None = opt(None, "the SIM_* parameter", positional=True)
    value: float | None = opt(None, "its new value", positional=True)


@dataclass(frozen=True)
class FaultParamsOptions:
    """`tsitl fault ... params`: PARAM_REQUEST_LIST, the SIM_* parameters."""


@dataclass(frozen=True)
class ReplayOptions:
    """`tsitl replay`."""

    source: Path | None = opt(None, "the recorded run directory", positional=True)
    method: str | None = reuse(
        FlightOptions, "method", help="the leader's fix method (default: the run's)"
    )
    scenario: Path | None = reuse(
        FlightOptions, "scenario", default=None, help="default: the run's scenario"
    )
    run_dir: Path | None = reuse(SimulateOptions, "run_dir")
    overwrite: bool = reuse(SimulateOptions, "overwrite")
    tlog: Path | None = opt(
        None,
        "another recording of the run, e.g. a GCS's with --forward-ranging "
        "(default: SOURCE/flight.tlog)",
    )


@dataclass(frozen=True)
class VerifyOptions:
    """`tsitl verify`."""

    quick: bool = opt(False, "the 60 s runs only (not the whole flight)")
    write: bool = opt(False, "fly them and write the reference file")
    duration: float | None = opt(
        None, "print every shipped scenario's digest for this many sim s, as JSON (no reference)"
    )
    workers: int | None = opt(None, "processes (default: cores)")
    file: Path | None = opt(None, "the reference file (default: the shipped one)")


@dataclass(frozen=True)
class ReportOptions:
    """`tsitl report`."""

    run_dir: Path | None = opt(None, "the run directory", positional=True)
    out: Path | None = opt(None, "default: RUN_DIR/report.html")


@dataclass(frozen=True)
class KeygenOptions:
    """`tsitl keygen`."""

    path: Path | None = opt(None, "the key file to write (64 hex characters)", positional=True)
    replace: bool = opt(False, "replace a key already there")


@dataclass(frozen=True)
class DialectOptions:
    """`tsitl dialect`."""

    install: bool = opt(False, "write telemetric.py and .xml into pymavlink's dialects/v20")
    uninstall: bool = opt(False, "remove what --install wrote")
    into: Path | None = opt(None, "another dialect folder (default: pymavlink's)")

    def __post_init__(self) -> None:
        if self.install and self.uninstall:
            raise ValueError("--install and --uninstall: give one")


@dataclass(frozen=True)
class ViewOptions:
    """`tsitl view`."""

    run_dir: Path | None = opt(
        None, "the run directory (or the demo's: its flight/)", positional=True
    )
    port: int = opt(0, "the page's port (0: a free one)")
    for_s: float | None = opt(
        None, "close after this many seconds (default: at Ctrl-C)", flag="--for"
    )


@dataclass(frozen=True)
class ExportOptions:
    """`tsitl export`."""

    run_dir: Path | None = reuse(ViewOptions, "run_dir")
    format: ExportFormat | None = opt(
        None, "rrd (Rerun), mcap (Foxglove), kml (Google Earth), geojson (QGIS)", required=True
    )
    out: Path | None = opt(None, "default: RUN_DIR/flight.FORMAT")
