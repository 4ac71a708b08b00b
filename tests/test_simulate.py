"""`tsitl simulate` with the ground in a process of its own: the one-process run exactly."""

from __future__ import annotations

import json
import sqlite3
import struct
from pathlib import Path

import pytest

from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.options import SimulateOptions
from ground.core.tlog import read_run_tlog
from protocol.signing import new_key_file

SCENARIOS = Path(DEFAULT_SCENARIO).parent

#: what differs between two runs of the same plan: where and how long
_NOT_THE_RUN = {"wall_s", "ground_cpu_s", "ground_cpu_flying_s", "run_dir"}


def _run(opts: SimulateOptions, processes: int) -> tuple[dict[str, object], list[tuple], bytes]:  # type: ignore[type-arg]
    summary = simulate(opts, processes=processes)
    assert opts.run_dir is not None
    with sqlite3.connect(opts.run_dir / "metrics.sqlite") as db:
        rows = db.execute("SELECT * FROM fixes ORDER BY frame").fetchall()
    assert json.loads((opts.run_dir / "summary.json").read_text())["digest"] == summary["digest"]
    kept = {k: v for k, v in summary.items() if k not in _NOT_THE_RUN}
    records, cut = read_run_tlog(opts.run_dir)  # sim time: each run has its own start
    assert cut == 0
    return kept, rows, b"".join(struct.pack(">Q", round(t * 1e6)) + raw for t, raw in records)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "signed"),
    [("paper.toml", False), ("two-way-ekf.toml", True), ("leader-centred-baro.toml", False)],
)
def test_the_ground_in_its_own_process_is_the_one_process_run(
    tmp_path: Path, scenario: str, signed: bool
) -> None:
    """Summary, every stored row and the tlog byte for byte, signed or not, one-way and
    two-way (where the members hear the leader: no chain but the ground still a sink)."""
    key = new_key_file(tmp_path / "signing.key") if signed else None
    runs = []
    for processes in (1, 2):
        opts = SimulateOptions(
            scenario=SCENARIOS / scenario,
            start_s=940.0,
            duration_s=30.0,
            signing_key_file=key,
            run_dir=tmp_path / f"p{processes}",
        )
        runs.append(_run(opts, processes))
    (one, rows1, tlog1), (two, rows2, tlog2) = runs
    assert len(rows1) == 300 and one["frames"] == 300
    assert json.dumps(two, sort_keys=True) == json.dumps(one, sort_keys=True)  # NaN too
    assert rows2 == rows1
    assert tlog2 == tlog1 and len(tlog1) > 100_000
    for name in ("error.png", "tracks.png"):  # the plots too, drawn in the ground's process
        assert (tmp_path / "p2" / name).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_a_ground_process_that_cannot_write_raises_what_one_process_raises(
    tmp_path: Path,
) -> None:
    """A tlog path that is a directory: the same error from the ground's own process."""
    raised = []
    for processes in (1, 2):
        run_dir = tmp_path / f"p{processes}"
        (run_dir / "flight.tlog").mkdir(parents=True)
        opts = SimulateOptions(duration_s=2.0, run_dir=run_dir)
        with pytest.raises(IsADirectoryError, match=r"flight\.tlog") as info:
            simulate(opts, processes=processes)
        raised.append(str(info.value))
    assert raised[0].replace("p1", "p2") == raised[1]


def test_processes_is_one_or_two(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="processes must be 1 or 2, got 3"):
        simulate(SimulateOptions(duration_s=1.0, run_dir=tmp_path / "r"), processes=3)
