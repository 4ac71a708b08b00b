"""Runs that cannot be silently wrong: run directories, partial runs, the handshake, flags."""

from __future__ import annotations

import asyncio
import json
import sqlite3
import threading
import time
from pathlib import Path

import pytest

from emulator.cli import main
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.rundir import RunDirError, claim, fresh_run_dir
from emulator.runtime.shells.sync import FRESH_S, HandshakeError, release, synchronise
from ground.outputs.report import SummaryError, check_invariants

SIM = ["simulate", "--duration", "2"]


@pytest.mark.slow
def test_a_second_run_into_the_same_directory_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "r"
    assert main([*SIM, "--run-dir", str(run)]) == 0
    capsys.readouterr()
    assert main([*SIM, "--run-dir", str(run)]) == 2
    err = capsys.readouterr().err
    held = "consistency.png, error.png, metrics.sqlite"
    assert f"--run-dir {run}: holds a run already ({held}" in err
    assert "--overwrite" in err
    assert main([*SIM, "--run-dir", str(run), "--overwrite"]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["frames"] == 20 and summary["fixes"] == 20 and summary["availability"] == 1.0
    with sqlite3.connect(run / "metrics.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM fixes").fetchone()[0] == 20


@pytest.mark.slow
def test_without_run_dir_each_run_is_fresh_and_latest_points_at_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(SIM) == 0
    first = (tmp_path / "runs" / "latest").resolve()
    assert main(SIM) == 0
    second = (tmp_path / "runs" / "latest").resolve()
    assert first != second and first.parent == second.parent == tmp_path / "runs"
    assert (first / "summary.json").exists() and (second / "summary.json").exists()


def test_overwrite_removes_only_the_runs_own_files(tmp_path: Path) -> None:
    run = tmp_path / "r"
    (run / "logs").mkdir(parents=True)
    (run / "summary.json").write_text("{}")
    (run / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError):
        claim(run, overwrite=False)
    claim(run, overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]
    assert fresh_run_dir(tmp_path / "runs", now_s=0.0) != fresh_run_dir(
        tmp_path / "runs", now_s=0.0
    )


@pytest.mark.slow
def test_the_run_table_says_what_made_the_run(tmp_path: Path) -> None:
    import hashlib

    run = tmp_path / "r"
    assert main([*SIM, "--run-dir", str(run), "--seed", "7", "--method", "wls"]) == 0
    with sqlite3.connect(run / "metrics.sqlite") as db:
        db.row_factory = sqlite3.Row
        row = dict(db.execute("SELECT * FROM run").fetchone())
    assert row["scenario_sha256"] == hashlib.sha256(DEFAULT_SCENARIO.read_bytes()).hexdigest()
    assert (row["seed"], row["method"], row["speedup"], row["duration_s"]) == (7, "wls", 1.0, 2.0)
    assert row["complete"] == 1 and row["wall_s"] > 0 and row["version"] == "0.1.0"
    assert row["started_utc"].endswith("Z") and row["command"].startswith("tsitl")


@pytest.mark.parametrize(
    "bad",
    [
        {"fixes": 5, "frames_reported": 5, "frames": 4},
        {"availability": 1.0033},
        {"frames": 12, "frames_planned": 11},
    ],
)
def test_impossible_summaries_are_never_written(bad: dict[str, float]) -> None:
    good = {"frames": 10, "frames_planned": 10, "frames_reported": 10, "fixes": 10}
    good |= {"availability": 1.0, "lost_slots": 0}
    check_invariants(good)
    with pytest.raises(SummaryError):
        check_invariants(good | bad)


@pytest.mark.slow
def test_an_interrupted_run_reports_only_what_was_flown(tmp_path: Path) -> None:
    from emulator.modes.simulate import build_network
    from emulator.runtime.run.options import SimulateOptions
    from ground.service import GroundService

    opts = SimulateOptions(duration_s=30.0)
    net, ground, layout = build_network(opts)
    with GroundService(ground, tmp_path, layout.record) as service:
        net.run(until_s=10.0)
        service.pump(net.now_s)
        summary = service.finish(net.now_s)
    # at 10 s the fixes of the frames ending by 9 s (1 s deadline) were due: 90 frames
    assert summary["complete"] is False
    assert summary["frames_planned"] == 300
    assert 85 <= summary["frames"] <= 100 and summary["fixes"] == summary["frames_reported"]
    assert summary["availability"] == 1.0 and summary["lost_slots"] == 0
    # from the last member's send time: never negative (in memory it is 0, to rounding)
    assert min(ground.latency_s) >= -1e-9


def _ready(sync: Path, name: str, fingerprint: dict[str, object], out: dict[str, object]) -> None:
    try:
        out[name] = asyncio.run(synchronise(sync, name, fingerprint, timeout_s=20.0))
    except HandshakeError as exc:
        out[name] = exc


@pytest.mark.slow
@pytest.mark.parametrize("releaser_first", [True, False], ids=["releaser-first", "releaser-late"])
def test_the_handshake_does_not_depend_on_who_starts_first(
    tmp_path: Path, releaser_first: bool
) -> None:
    sync, out = tmp_path / "sync", {}
    fp = {"speedup": 25.0}
    # an epoch and a ready file left over from an earlier run are never taken
    sync.mkdir()
    (sync / "epoch").write_text(json.dumps({"epoch": time.time(), "tokens": {"uav1": "old"}}))
    threads = [
        threading.Thread(target=_ready, args=(sync, f"uav{n}", fp, out)) for n in range(1, 4)
    ]
    epoch: list[float] = []
    releaser = threading.Thread(target=lambda: epoch.append(release(sync, 3, timeout_s=20.0)))
    if releaser_first:
        releaser.start()
        time.sleep(0.5)
    for t in threads:
        t.start()
    if not releaser_first:
        time.sleep(1.5)  # every process is waiting before the releaser starts
        releaser.start()
    for t in [*threads, releaser]:
        t.join(timeout=30.0)
    assert len(epoch) == 1 and out == {f"uav{n}": epoch[0] for n in range(1, 4)}
    assert not list(sync.glob("*.ready"))  # each took its epoch and cleaned up


def test_a_process_with_other_run_parameters_aborts_the_start(tmp_path: Path) -> None:
    sync, out = tmp_path / "sync", {}
    fps = {"uav1": {"speedup": 25.0}, "uav2": {"speedup": 25.0}, "uav3": {"speedup": 2.0}}
    threads = [threading.Thread(target=_ready, args=(sync, n, fp, out)) for n, fp in fps.items()]
    for t in threads:
        t.start()
    with pytest.raises(HandshakeError, match=r"uav3: speedup 2\.0 \(others 25\.0\)"):
        release(sync, 3, timeout_s=20.0)
    for t in threads:
        t.join(timeout=30.0)
    assert all(
        isinstance(v, HandshakeError) and "uav3: speedup 2.0" in str(v) for v in out.values()
    )


def test_a_ready_file_nobody_refreshes_is_ignored(tmp_path: Path) -> None:
    import os

    sync = tmp_path / "sync"
    sync.mkdir()
    stale = sync / "uav9.ready"
    stale.write_text(json.dumps({"name": "uav9", "token": "t", "fingerprint": {}}))
    old = time.time() - 2 * FRESH_S
    os.utime(stale, (old, old))
    with pytest.raises(TimeoutError, match="only 0 of 1 ready"):
        release(sync, 1, timeout_s=0.3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speedup", "0"], "--speedup 0.0: expected a finite number > 0"),
        (["--speedup", "inf"], "--speedup inf: expected a finite number > 0"),
        (["--base-port", "70000"], "--base-port 70000: expected 1..65535"),
        (["--base-port", "65500"], "--base-port 65500: the port layout needs ports 65500..65801"),
        (["--seed", "-3"], "--seed -3: expected an integer >= 0"),
        (["--gcs", "127.0.0.1:99999"], "--out: expected HOST:PORT with a port in 1..65535"),
        (["--k", "-1"], "--k -1.0: expected a finite number >= 0"),
        (["--lockstep", "--restart-on-failure"], "--lockstep and --restart-on-failure: a"),
    ],
)
def test_every_bad_flag_is_refused_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main(["up", "--run-dir", str(tmp_path / "r"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()  # nothing started, nothing written


def test_simulate_rejects_flags_it_would_ignore(capsys: pytest.CaptureFixture[str]) -> None:
    for flag in (["--gcs", "127.0.0.1:1"], ["--speedup", "3"], ["--base-port", "20000"]):
        with pytest.raises(SystemExit) as info:
            main(["simulate", *flag])
        assert info.value.code == 2
        assert "unrecognized arguments" in capsys.readouterr().err
