"""What each `tsitl` command does with its options: one function a command.

Each gets the parsed command line, whose names are its options dataclass's
fields (emulator.cli.options, emulator.runtime.run.options); the dataclass
itself has checked them before the function runs (emulator.cli.main).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from emulator.devices.navigation import ErrorModel
from emulator.fix.registry import snapshot_methods
from emulator.runtime.run.flags import from_args
from emulator.runtime.run.options import GroundOptions, SimulateOptions, UavOptions, UpOptions

__all__ = ["SUMMARY_KEYS", "print_summary"]

SUMMARY_KEYS = ("frames", "fixes", "lost_slots", "availability", "error_mean_m", "error_rms_m")


def cmd_trajectory(args: argparse.Namespace) -> int:
    from emulator.cli.study import scenario_with, trajectory

    scenario = scenario_with(args.scenario, args.straight)
    return trajectory(scenario, rate_hz=args.rate, csv=args.csv, plot=args.plot)


def cmd_geometry(args: argparse.Namespace) -> int:
    from emulator.cli.study import geometry, scenario_with

    scenario = scenario_with(args.scenario, args.straight)
    if args.cooperative:
        from emulator.cli.study import cooperative_geometry

        keep = None if args.keep is None else list(args.keep)
        return cooperative_geometry(
            scenario, k_m=args.k, rate_hz=10.0 if args.rate is None else args.rate, keep=keep,
            jam_at_s=args.jam_at, duration_s=args.duration, plot=args.plot,
            json_path=args.json,
        )  # fmt: skip
    rate = 1.0 if args.rate is None else args.rate
    return geometry(scenario, k_m=args.k, rate_hz=rate, plot=args.plot, json_path=args.json)


def cmd_sweep(args: argparse.Namespace) -> int:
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
        methods=list(args.method or snapshot_methods()),  # type: ignore[arg-type]
        draws=args.draws,
        model=args.model,
        seed=args.seed,
        rate_hz=args.rate if args.rate is not None else 1.0,
        json_path=args.json,
        plots=args.plots,
        command="tsitl sweep " + " ".join(args.argv),
    )


def print_summary(summary: dict[str, Any]) -> None:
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


def cmd_uav(args: argparse.Namespace) -> int:
    from emulator.processes.launcher import run_uav

    return run_uav(from_args(UavOptions, args))


def cmd_ground(args: argparse.Namespace) -> int:
    from emulator.processes.launcher import run_ground

    print_summary(run_ground(from_args(GroundOptions, args)))
    return 0


def cmd_up(args: argparse.Namespace) -> int:
    from emulator.processes.up import up

    return up(from_args(UpOptions, args), verbose=args.verbose)


def cmd_simulate(args: argparse.Namespace) -> int:
    from emulator.modes.simulate import simulate

    opts = from_args(SimulateOptions, args)
    cores = os.cpu_count() or 1
    print_summary(simulate(opts, processes=opts.processes or (2 if cores > 1 else 1)))
    return 0


def cmd_fault(args: argparse.Namespace) -> int:
    from emulator.cli.fault import run_fault

    return run_fault(args)


def cmd_campaign(args: argparse.Namespace) -> int:
    from emulator.cli.study import campaign

    out = args.out or Path("runs") / f"campaign-{args.grid.stem}"
    return campaign(
        args.grid, out, scheduler=args.scheduler, workers=args.workers,
        dry_run=args.dry_run, progress=args.progress,
    )  # fmt: skip


def cmd_demo(args: argparse.Namespace) -> int:
    from emulator.cli.demo import demo

    return demo(
        args.scenario,
        args.run_dir,
        speedup=args.speedup,
        base_port=args.base_port,
        overwrite=args.overwrite,
    )


def cmd_replay(args: argparse.Namespace) -> int:
    import json

    from emulator.modes.replay import recorded_options, replay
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
    print_summary(summary)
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


def cmd_verify(args: argparse.Namespace) -> int:
    import json

    from emulator.modes import verify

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


def cmd_report(args: argparse.Namespace) -> int:
    from emulator.modes.verify import reference_verdict
    from emulator.view.show import find_run
    from ground.outputs.html import write_report

    run_dir = find_run(args.run_dir)  # the demo's directory: its flight/
    print(f"report -> {write_report(run_dir, args.out, reference=reference_verdict)}")
    return 0


def cmd_keygen(args: argparse.Namespace) -> int:
    from protocol.signing import new_key_file

    path: Path = args.path
    if path.exists() and not args.replace:
        raise ValueError(f"{path}: a key file is there already (--replace: a new key)")
    path.unlink(missing_ok=True)
    new_key_file(path)
    print(f"signing key -> {path} (mode 0600; give it with --signing-key, or to a GCS)")
    return 0


def cmd_dialect(args: argparse.Namespace) -> int:
    from protocol import dialect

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
