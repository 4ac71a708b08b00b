"""`tsitl demo`: the main job, the paper's flight end to end, and what its figures show."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from emulator.cli.study import scenario_with, sweep, trajectory
from emulator.fix.registry import snapshot_methods
from emulator.plan.scenario import DEFAULT_SCENARIO

__all__ = ["DEMO_DRAWS", "DEMO_KS", "demo", "flies_the_reference"]

#: the demo's k study: the paper's exact case, its Figure 13 case, and a large error
DEMO_KS = (0.0, 0.5, 3.0)
DEMO_DRAWS = 10


def demo(
    scenario_path: Path | None,
    run_dir: Path | None,
    *,
    speedup: float | None,
    base_port: int,
    overwrite: bool = False,
) -> int:
    """The main job: the paper's flight as UAV processes and the ground, then the k study.

    ``speedup`` None flies in lockstep (no slot can be lost, the digest is the
    reference's); a number paces the flight at that many sim seconds per wall second.
    """
    from emulator.processes.up import up
    from emulator.runtime.run.options import UpOptions
    from emulator.runtime.run.rundir import claim

    scenario = scenario_with(scenario_path)
    run_dir = claim(run_dir, overwrite=overwrite)
    from emulator.runtime.run.layout import members_error

    print(f"tsitl demo: everything goes to {run_dir}", flush=True)
    print(f"tsitl demo: {scenario.name}, the members' error {members_error(scenario)}")
    code = trajectory(
        scenario, rate_hz=10.0, csv=run_dir / "truth.csv", plot=run_dir / "tracks.png"
    )
    if code != 0:
        return code
    flight_opts = UpOptions(
        speedup=speedup or 1.0,
        lockstep=speedup is None,
        base_port=base_port,
        run_dir=run_dir / "flight",
    )
    if scenario_path is not None:
        flight_opts = dataclasses.replace(flight_opts, scenario=scenario_path)
    code = up(flight_opts)
    if code != 0:
        return code
    code = sweep(
        scenario,
        ks=DEMO_KS,
        methods=snapshot_methods(),  # type: ignore[arg-type]
        draws=DEMO_DRAWS,
        model="fixed",
        seed=None,
        rate_hz=1.0,
        json_path=run_dir / "sweep.json",
        plots=run_dir / "sweep",
        command=f"tsitl sweep --k {','.join(f'{k:g}' for k in DEMO_KS)} --draws {DEMO_DRAWS}",
    )
    print(
        f"what it shows: {run_dir}/flight/error.png and tracks.png, the leader's fix minus "
        "truth over the flight; consistency.png, that error against the fix's own sigma; "
        f"{run_dir}/sweep/, the same geometry with member errors of k = "
        f"{', '.join(f'{k:g}' for k in DEMO_KS)} m, where the paper's one-way ranging "
        "amplifies them (README: which configuration to pick)"
    )
    if flies_the_reference(scenario_path):
        _say_reference(run_dir / "flight" / "summary.json")
    return code


def flies_the_reference(scenario_path: Path | None) -> bool:
    """Whether the demo flies the shipped paper flight, whose whole flight has a reference
    digest (emulator/scenarios/digests.toml)."""
    return scenario_path is None or Path(scenario_path).resolve() == DEFAULT_SCENARIO.resolve()


def _say_reference(summary_path: Path) -> None:
    """MATCH or DIFFER: the demo flight's digest against the shipped whole-flight reference."""
    from emulator.modes.verify import load_references

    digest = json.loads(summary_path.read_text())["digest"]
    ref = next(r for r in load_references() if r.scenario == "paper.toml" and r.duration_s is None)
    if digest == ref.digest:
        print(f"reference digest: MATCH ({digest[:16]}, emulator/scenarios/digests.toml)")
    else:
        print(
            f"reference digest: DIFFER (reference {ref.digest[:16]}, this run {digest[:16]}): "
            "a paced run that lost slots, or this machine computes other numbers; "
            "`tsitl verify` tells which"
        )
