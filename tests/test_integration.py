"""Integration over loopback: real processes, real UDP sockets, real SQLite files."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from emulator.cli import main
from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.options import SimulateOptions
from protocol.ports import uav_port
from tests.conftest import free_base_port, gcs_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def ideal_scenario(tmp_path: Path) -> Path:
    """The paper's scenario with an ideal leader clock."""
    text = DEFAULT_SCENARIO.read_text()
    text = text.replace("offset_s = 2.5e-6", "offset_s = 0.0").replace(
        "drift = 1.0e-11", "drift = 0.0"
    )
    path = tmp_path / "ideal.toml"
    path.write_text(text)
    return path


def up(tmp_path: Path, name: str, *args: str) -> dict:  # type: ignore[type-arg]
    run_dir = tmp_path / name
    port = free_base_port()
    argv = ["up", "--run-dir", str(run_dir), "--base-port", str(port), "--no-progress"]
    argv += ["--gcs", f"127.0.0.1:{gcs_port(port)}", *args]
    assert main(argv) == 0
    return json.loads((run_dir / "summary.json").read_text())  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:  # type: ignore[type-arg]
    tmp = tmp_path_factory.mktemp("runs")
    ideal = str(ideal_scenario(tmp))
    # 950-990 s: the end of the straight leg, the roll-in and the start of turn 1
    seg = ["--start", "950", "--duration", "40"]
    return {
        "ideal": up(tmp, "ideal", "--scenario", ideal, *seg, "--lockstep"),
        "ideal_slow": up(tmp, "ideal_slow", "--scenario", ideal, *seg, "--speedup", "8"),
        "no_align": up(tmp, "no_align", "--scenario", ideal, *seg, "--lockstep", "--no-align"),
        "default": up(tmp, "default", "--duration", "30", "--lockstep"),
        "dir": {"path": str(tmp)},
    }


def test_short_flight_no_lost_slots(runs: dict) -> None:  # type: ignore[type-arg]
    s = runs["ideal"]
    assert s["frames"] == 400
    assert s["lost_slots"] == 0
    assert s["availability"] == 1.0
    for key in ("fixes", "error_var_m2", "error_p95_m", "error_max_m", "seed", "method", "digest"):
        assert key in s


def test_k0_ideal_clock_mean_error_below_a_centimetre_turn_included(runs: dict) -> None:  # type: ignore[type-arg]
    assert runs["ideal"]["error_mean_m"] <= 0.01
    # the run's rows are in a real SQLite file, one per frame, the turn included
    db = sqlite3.connect(Path(runs["dir"]["path"]) / "ideal" / "metrics.sqlite")
    t_min, t_max, n = db.execute("SELECT MIN(t_s), MAX(t_s), COUNT(*) FROM fixes").fetchone()
    assert n == 400 and t_min < 958.2 < t_max  # 958.2 s: the end of the straight leg
    (turn_mean,) = db.execute("SELECT AVG(err_m) FROM fixes WHERE t_s > 958.2").fetchone()
    assert turn_mean <= 0.01


def test_without_alignment_the_error_is_metres(runs: dict) -> None:  # type: ignore[type-arg]
    assert runs["no_align"]["error_mean_m"] > 1.0


def test_default_clock_bias_within_a_centimetre(runs: dict) -> None:  # type: ignore[type-arg]
    s = runs["default"]
    assert s["availability"] == 1.0
    assert s["bias_error_rms_m"] <= 0.01


def test_a_paced_run_gives_the_lockstep_digest_or_says_why_not(runs: dict) -> None:  # type: ignore[type-arg]
    """Paced at 8x, the run keeps up or it does not (the machine decides): without a lost
    slot its digest is the lockstep run's; with one, it says so in its warnings."""
    paced = runs["ideal_slow"]
    if paced["lost_slots"] == 0:
        assert paced["digest"] == runs["ideal"]["digest"] and paced["warnings"] == []
    else:
        assert paced["lost_slots_unexplained"] == paced["lost_slots"]
        assert len(paced["warnings"]) == 1 and "not comparable" in paced["warnings"][0]
    assert runs["ideal"]["digest"] != runs["no_align"]["digest"]


def test_plots_and_store_written(runs: dict) -> None:  # type: ignore[type-arg]
    d = Path(runs["dir"]["path"]) / "default"
    for name in ("error.png", "tracks.png"):
        assert (d / name).read_bytes()[:4] == b"\x89PNG"
    assert (d / "logs" / "uav1.log").exists()


def test_mavutil_client_sees_five_vehicles(tmp_path: Path) -> None:
    from pymavlink import mavutil

    base = free_base_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port(base)}", source_system=255)
    seen_hb: set[int] = set()
    positions: dict[int, tuple[float, float, float]] = {}
    done = threading.Event()
    result: list[int] = []

    def run() -> None:
        result.append(
            main(
                [
                    "up",
                    "--run-dir",
                    str(tmp_path / "gcs"),
                    "--base-port",
                    str(base),
                    "--gcs",
                    f"127.0.0.1:{gcs_port(base)}",
                    "--no-progress",
                    "--duration",
                    "8",
                    "--speedup",
                    "4",
                ]
            )
        )
        done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    deadline = time.time() + 60.0
    while time.time() < deadline and not done.is_set() and (len(seen_hb) < 5 or len(positions) < 5):
        msg = conn.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        sysid = msg.get_srcSystem()
        if msg.get_type() == "HEARTBEAT":
            seen_hb.add(sysid)
        else:
            positions[sysid] = (msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)
    thread.join(timeout=90.0)
    conn.close()
    assert result == [0]
    assert seen_hb == {1, 2, 3, 4, 5}
    assert set(positions) == {1, 2, 3, 4, 5}
    for lat, lon, alt in positions.values():
        # near Sliač: the start of the flight, at 1850 m
        assert 48.5 < lat < 48.7 and 19.55 < lon < 19.75
        assert alt == pytest.approx(1850.0, abs=1.0)


def test_a_gcs_counts_no_link_loss_over_a_whole_run(tmp_path: Path) -> None:
    """pymavlink's own loss count (``mav_loss``, per system and component, what MAVProxy's
    ``link`` shows) over every frame a GCS gets in a 10 s run on loopback: none lost,
    by a client without the project's dialect (TELEMETRIC_FIX unknown to it)."""
    from pymavlink import mavutil

    base = free_base_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port(base)}", source_system=255)
    done = threading.Event()
    result: list[int] = []
    argv = ["up", "--run-dir", str(tmp_path / "loss"), "--base-port", str(base)]
    argv += ["--gcs", f"127.0.0.1:{gcs_port(base)}", "--no-progress", "--duration", "10"]
    argv += ["--speedup", "4"]

    def run() -> None:
        result.append(main(argv))
        done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    deadline = time.time() + 90.0
    sources: set[tuple[int, int]] = set()
    while time.time() < deadline and not (done.is_set() and conn.recv_match(timeout=0.2) is None):
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is not None:
            sources.add((msg.get_srcSystem(), msg.get_srcComponent()))
    thread.join(timeout=90.0)
    conn.close()
    assert result == [0]
    assert {s for s, _ in sources} >= {1, 2, 3, 4, 5}  # and 0: the frames it cannot parse
    assert conn.mav_count > 500  # 10 s of five vehicles
    assert conn.mav_loss == 0


def test_up_rejects_bad_values_before_starting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = str(free_base_port())
    argv = ["up", "--run-dir", str(tmp_path / "bad"), "--base-port", base, "--k", "-1"]
    assert main(argv) == 2
    assert "--k -1.0: expected a finite number >= 0" in capsys.readouterr().err


def test_up_reports_a_dead_child(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    # somebody else holds uav3's port: that child cannot bind and exits
    base = free_base_port()
    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    squatter.bind(("127.0.0.1", uav_port(base, 3)))
    try:
        argv = ["up", "--run-dir", str(tmp_path / "dead"), "--base-port", str(base)]
        argv += ["--no-progress", "--gcs", f"127.0.0.1:{gcs_port(base)}", "--duration", "5"]
        assert main(argv) == 1
    finally:
        squatter.close()
    err = capsys.readouterr().err
    assert "uav3 exited with code 1" in err
    assert f"cannot bind UDP 127.0.0.1:{uav_port(base, 3)} for uav 3: Address already in use" in err
    assert "--base-port or --instance moves every port of the run" in err


def _start_up(run_dir: Path) -> tuple[subprocess.Popen[bytes], int]:
    base = free_base_port()
    # as a script's background job (`tsitl up ... &`) starts: with SIGINT ignored, which an
    # exec keeps; `up` must stop on it all the same
    background = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    background += "os.execv(sys.executable, [sys.executable, '-m', 'emulator.cli', *sys.argv[1:]])"
    cmd = [sys.executable, "-c", background, "up", "--run-dir", str(run_dir)]
    cmd += ["--base-port", str(base), "--gcs", f"127.0.0.1:{gcs_port(base)}"]
    cmd += ["--no-progress", "--speedup", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60.0
    while not (run_dir / "sync" / "epoch").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # a few seconds of flight
    return proc, base


def _children(run_dir: Path) -> list[int]:
    """Pids of processes started with this run's options file."""
    import os

    mine = str(run_dir / "run.toml").encode()
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if mine in cmdline:
                pids.append(int(entry))
    return pids


@pytest.mark.parametrize(("signame", "code"), [("SIGINT", 130), ("SIGTERM", 143), ("SIGHUP", 129)])
def test_up_stops_cleanly_on_a_signal_and_reports_what_was_flown(
    tmp_path: Path, signame: str, code: int
) -> None:
    import signal

    run_dir = tmp_path / "int"
    proc, _ = _start_up(run_dir)
    assert len(_children(run_dir)) == 6
    proc.send_signal(getattr(signal, signame))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err.decode()
    assert _children(run_dir) == []  # nothing orphaned, every port freed
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["frames_planned"] == 11250
    assert 0 < summary["frames"] < 11250
    # only what was flown counts (availability over flown frames, not 0.179 of the planned);
    # a slot lost by a busy machine is said in words, and only then
    assert summary["availability"] > 0.5
    assert (summary["lost_slots"] > 0) == bool(summary["warnings"])
    assert b"incomplete:" in out and b"summary: frames" in out
    assert summary["fix_latency_median_ms"] > 0


def test_children_die_with_up_even_by_sigkill(tmp_path: Path) -> None:
    import signal

    run_dir = tmp_path / "kill"
    proc, _ = _start_up(run_dir)
    assert len(_children(run_dir)) == 6
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.time() + 15.0
    while _children(run_dir) and time.time() < deadline:
        time.sleep(0.1)
    assert _children(run_dir) == []


def test_a_killed_member_comes_back(tmp_path: Path) -> None:
    """Processes by hand, signed: member 3 is killed and restarted; the others fly on,
    and take its stream again (its signing timestamps follow the wall clock)."""
    import subprocess
    import sys

    from emulator.runtime.shells.sync import release, reset
    from protocol.signing import new_key_file

    base = free_base_port()
    sync = tmp_path / "sync"
    reset(sync)
    # 2x: 15 s of wall time, so a restart slowed by a busy machine still lands before 25 s
    common = ["--duration", "30", "--speedup", "2", "--base-port", str(base)]
    common += ["--gcs", f"127.0.0.1:{gcs_port(base)}"]
    common += ["--signing-key", str(new_key_file(tmp_path / "signing.key"))]
    exe = [sys.executable, "-m", "emulator.cli"]

    def start(*args: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen([*exe, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    procs = {
        n: start("uav", "--sysid", str(n), "--sync-dir", str(sync), *common) for n in range(1, 6)
    }
    ground = start(
        "ground",
        "--run-dir",
        str(tmp_path / "run"),
        "--no-progress",
        "--sync-dir",
        str(sync),
        *common,
    )
    epoch = release(sync, 6, timeout_s=120.0)
    try:
        time.sleep(3.0)  # the epoch is 0.5 s after the release: 5 s of flight
        procs[3].kill()
        procs[3].wait(timeout=10)
        time.sleep(1.0)  # and it takes a second or two to start again
        procs[3] = start("uav", "--sysid", "3", "--epoch", repr(epoch), *common)
        assert ground.wait(timeout=120) == 0
        for n, p in procs.items():
            assert p.wait(timeout=30) in (0, -9), n
    finally:
        for p in [*procs.values(), ground]:
            if p.poll() is None:
                p.kill()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    db = sqlite3.connect(tmp_path / "run" / "metrics.sqlite")
    rows = db.execute("SELECT t_s, available FROM fixes ORDER BY frame").fetchall()
    assert summary["frames"] == 300
    # the seconds without member 3 (how many: the machine's restart time)
    assert summary["availability"] < 1.0
    assert any(not a for t, a in rows if 4.0 <= t <= 25.0)
    assert all(a for t, a in rows if t < 4.0)  # before the kill
    assert all(a for t, a in rows if t > 25.0)  # it came back, restarted, at the current frame
    assert "bad signature or replay" not in summary["rejected"]


def _stored(db_path: Path) -> list[Any]:
    """The rows the ground has committed so far."""
    with sqlite3.connect(db_path) as db:
        return db.execute("SELECT * FROM fixes ORDER BY frame").fetchall()


def _frames_down(rows: list[Any], after: int) -> list[int]:
    """Frames after ``after`` without a usable fix: missing rows (a leader back after
    their deadline) or unavailable ones (back within it)."""
    have = {r[0]: r[2] for r in rows}
    top = max(have, default=after)
    return [f for f in range(after + 1, top + 1) if not have.get(f, 0)]


def _assert_missed_is_the_grounds_gap(
    frames: list[int], missed: tuple[int, int], counted: int
) -> None:
    """The restarted ground records every frame ended by then as missed; a fix sent
    at its frame's end that arrives after the restart still gets its row. So the
    frames without a row are the start of that range, the rest and on are stored."""
    first, last = missed
    unseen = sorted(set(range(first, last + 1)) - set(frames))
    assert unseen and counted == len(unseen)
    assert first - 1 in frames and unseen == list(range(first, first + len(unseen)))
    assert all(f in frames for f in range(unseen[-1] + 1, last + 2))


def test_up_restarts_a_killed_leader_and_ground_and_loses_nothing_committed(
    tmp_path: Path,
) -> None:
    """kill -9 the leader, then the ground: both come back; committed rows stay as they were."""
    import signal

    run_dir = tmp_path / "restart"
    base = free_base_port()
    cmd = [sys.executable, "-m", "emulator.cli", "up", "--run-dir", str(run_dir)]
    cmd += ["--base-port", str(base), "--gcs", f"127.0.0.1:{gcs_port(base)}", "--no-progress"]
    cmd += ["--duration", "60", "--speedup", "4", "--restart-on-failure"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def pid_of(marker: str) -> int:
        deadline = time.time() + 60.0
        while time.time() < deadline:
            for pid in _children(run_dir):
                if marker.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return pid
            time.sleep(0.1)
        raise AssertionError(f"no child {marker}")

    import os

    while not (run_dir / "sync" / "epoch").exists():
        time.sleep(0.1)
    time.sleep(3.0)
    db_path = run_dir / "metrics.sqlite"
    killed_at = max((r[0] for r in _stored(db_path)), default=0)
    os.kill(pid_of("--sysid\x001"), signal.SIGKILL)  # the leader

    def leader_down(rows: list[Any]) -> list[int]:
        return _frames_down(rows, killed_at)

    # wait until the store shows the leader down and back with its fix under 1 cm again,
    # then kill the ground
    deadline, before = time.time() + 30.0, []
    while time.time() < deadline:
        before = _stored(db_path)
        down = leader_down(before)
        if down and any(r[0] > down[-1] and r[2] and r[17] < 0.01 for r in before):
            break
        time.sleep(0.2)
    os.kill(pid_of("ground\x00"), signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    assert err.count(b"restarting it (1 of 3)") == 2
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is True and summary["store_integrity_ok"] is True
    assert summary["duplicate_rows"] == 0 and summary["frames_missed_by_ground"] > 0
    # signed (the default): the restarted leader and ground took the others' streams
    assert (run_dir / "signing.key").exists()
    assert "bad signature or replay" not in summary["rejected_total"]
    after = _stored(db_path)
    with sqlite3.connect(db_path) as db:
        missed = db.execute("SELECT first_frame, last_frame FROM missed").fetchall()
    assert after[: len(before)] == before  # nothing committed was rewritten
    assert len(missed) == 1
    # the ground's gap is "missed", rows it never saw; the leader's outage lost slots
    frames = [r[0] for r in after]
    _assert_missed_is_the_grounds_gap(frames, missed[0], summary["frames_missed_by_ground"])
    assert summary["lost_slots"] >= len(leader_down(before))
    # after its restart the leader relearns its clock: back under 1 cm within 100 frames
    err_by_frame = {r[0]: (r[2], r[17]) for r in after}  # available, err_m
    back = leader_down(before)[-1] + 1
    recovered = next(
        f for f in frames if f >= back and err_by_frame[f][0] and err_by_frame[f][1] < 0.01
    )
    assert recovered - back < 100


def _busy_loop(stop_at: float) -> None:
    while time.time() < stop_at:
        pass


def test_under_load_a_run_is_the_quiet_one_or_says_what_it_lost(tmp_path: Path) -> None:
    """Two busy loops on both cores: the same digest, or the slots lost are in the summary."""
    import multiprocessing
    import sqlite3

    def fly(name: str, pace: str) -> tuple[dict, dict[int, tuple[int, float]]]:  # type: ignore[type-arg]
        summary = up(tmp_path, name, "--start", "100", "--duration", "60", pace)
        with sqlite3.connect(tmp_path / name / "metrics.sqlite") as db:
            rows = db.execute("SELECT frame, members_heard, err_m FROM fixes").fetchall()
        return summary, {f: (h, e) for f, h, e in rows}

    quiet, quiet_rows = fly("quiet", "--lockstep")  # the reference: lockstep loses nothing
    assert quiet["lost_slots"] == 0
    for n in range(3):
        loops = [
            multiprocessing.Process(target=_busy_loop, args=(time.time() + 60.0,)) for _ in range(2)
        ]
        for p in loops:
            p.start()
        try:
            loaded, rows = fly(f"loaded{n}", "--speedup=25")
        finally:
            for p in loops:
                p.terminate()
                p.join()
        # the same errors, or the summary says slots were lost: never silently different
        # (a lost slot also changes later frames, through the bias-rate history)
        assert loaded["digest"] == quiet["digest"] or loaded["lost_slots"] > 0
        assert (loaded["lost_slots"] > 0) == bool(loaded["warnings"])  # and says it in words
        # a frame the loaded run never reported (the leader lagging past the end) is
        # not silent either: all its member slots are in lost_slots
        missing = len(quiet_rows) - len(rows)
        assert loaded["complete"] is True and loaded["lost_slots"] >= 4 * missing


def test_lockstep_under_load_loses_nothing_and_gives_the_paced_digest(tmp_path: Path) -> None:
    """--lockstep with two busy loops on both cores, three times: the in-memory digest
    (the paced run's), no slot lost, every frame solved; a run too fast to be paced."""
    import multiprocessing

    args = ["--start", "100", "--duration", "60", "--k", "0.5", "--model", "white"]
    expected = simulate(
        SimulateOptions(
            start_s=100.0, duration_s=60.0, k=0.5, model="white", run_dir=tmp_path / "mem"
        ),
        plots=False,
    )
    for n in range(3):
        stop_at = time.time() + 120.0
        loops = [multiprocessing.Process(target=_busy_loop, args=(stop_at,)) for _ in range(2)]
        for p in loops:
            p.start()
        try:
            # speedup 1000 would lose nearly every slot paced; lockstep ignores it
            s = up(tmp_path, f"lockstep{n}", *args, "--lockstep", "--speedup", "1000")
        finally:
            for p in loops:
                p.terminate()
                p.join()
        assert s["digest"] == expected["digest"]
        assert s["lost_slots"] == 0 and s["availability"] == expected["availability"]
        assert s["frames"] == expected["frames"] == 600 and s["complete"] is True
