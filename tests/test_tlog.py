"""The run's flight.tlog and the dialect for pymavlink's tools."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from emulator.cli import main
from emulator.plan.scenario import DEFAULT_SCENARIO
from ground.core.store import FixStore
from ground.core.tlog import TlogWriter, epoch_us, read_run_tlog, read_tlog
from protocol import dialect as dialects
from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect, load_dialect
from protocol.events import Beacon, FixReport, Heartbeat


def fix(frame: int) -> FixReport:
    return FixReport(
        sysid=1, frame=frame, t_epoch_ps=frame * 10**11, position=(3979461.0, 1418527.0, 4764761.0),
        bias_m=749.5, gdop=1.0, hdop=1.0, vdop=1.0, tdop=1.0, residual_m=0.0, status=0,
        members_used=4, members_heard=4, sigma_h_m=0.5, sigma_v_m=1.0,
    )  # fmt: skip


def test_records_round_trip_in_order_with_their_sim_time(tmp_path: Path, dialect: Dialect) -> None:
    enc = Encoder(dialect, 1)
    frames = []
    for f in range(50):
        data = enc.encode([Heartbeat(1), fix(f)])
        frames += [(f * 0.1 + 0.08, raw) for _, raw in Decoder(dialect).decode_raw(data)]
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as w:
        w.write(frames)
    back = list(read_tlog(path))
    assert [raw for _, raw in back] == [raw for _, raw in frames]
    assert [t for t, _ in back] == pytest.approx([t for t, _ in frames], abs=1e-6)
    # a cut-off last record (a killed run) ends the log, nothing else is lost
    path.write_bytes(path.read_bytes()[:-5])
    assert len(list(read_tlog(path))) == len(frames) - 1
    path.write_bytes(b"\x00" * 8 + b"\x42garbage")
    with pytest.raises(ValueError, match="byte 8"):
        list(read_tlog(path))


@pytest.mark.slow
def test_a_run_writes_every_uav_frame_to_its_tlog(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["simulate", "--duration", "3", "--run-dir", str(run)]) == 0
    records, cut = read_run_tlog(run)
    assert cut == 0
    kinds = {
        type(ev).__name__
        for _, raw in records
        for ev in Decoder(dialects.load_dialect()).decode(raw)
    }
    assert {"Beacon", "Truth", "FixReport", "Heartbeat", "GlobalPosition"} <= kinds
    times = [t for t, _ in records]
    assert times == sorted(times) and times[0] > 0.0 and times[-1] < 3.2  # sim time
    # the stamps themselves are wall-clock: the run's start (its store's) plus sim time
    store = FixStore(run / "metrics.sqlite")
    record = store.run()
    store.close()
    assert record is not None and time.time() - 600 < record.started_unix_s < time.time()
    stamped = list(read_tlog(run / "flight.tlog"))
    start = epoch_us(record.started_unix_s) / 1e6
    assert [s - start for s, _ in stamped] == pytest.approx(times, abs=2e-6)
    assert len([1 for _, raw in records if raw[7:10] == bytes([0x5D, 0xA8, 0x00])]) == 30  # fixes


def test_install_writes_the_dialect_for_pymavlink(tmp_path: Path) -> None:
    written = dialects.install(tmp_path)
    assert {p.name for p in written} == {"telemetric.py", "telemetric.xml"}
    assert dialects.installed(tmp_path)
    assert "TELEMETRIC_FIX" in (tmp_path / "telemetric.py").read_text()
    assert {p.name for p in dialects.uninstall(tmp_path)} == {"telemetric.py", "telemetric.xml"}
    assert not dialects.installed(tmp_path)


@pytest.mark.slow
def test_mavlogdump_decodes_a_recorded_run_by_name(tmp_path: Path) -> None:
    """pymavlink's own mavlogdump.py, with the dialect `make` installed, prints the
    TELEMETRIC_FIX fields of a run's flight.tlog."""
    run = tmp_path / "run"
    assert main(["simulate", "--duration", "2", "--run-dir", str(run)]) == 0
    assert dialects.installed(), "the Makefile installs the dialect: run `tsitl dialect --install`"
    script = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run(
        [sys.executable, str(script), "--dialect", "telemetric", "--types", "TELEMETRIC_FIX",
         str(run / "flight.tlog")],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout  # fmt: skip
    lines = [line for line in out.splitlines() if "TELEMETRIC_FIX" in line]
    assert len(lines) == 20
    assert "members_used : 4" in lines[0] and "sigma_h" in lines[0] and "frame : 0" in lines[0]


def summary(run: Path) -> dict:  # type: ignore[type-arg]
    import json

    return json.loads((run / "summary.json").read_text())  # type: ignore[no-any-return]


@pytest.mark.slow
def test_replay_reproduces_the_recording_and_runs_another_estimator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 20 s run recorded in memory, replayed: the same digest with its method; with
    wls_baro, the digest of a run flown with wls_baro from the start. A demo's directory
    (its flight in DIR/flight) is taken as its flight."""
    flags = ["--duration", "20", "--k", "0.5", "--model", "white"]
    assert main(["simulate", *flags, "--run-dir", str(tmp_path / "demo" / "flight")]) == 0
    rec = tmp_path / "demo" / "flight"
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "demo"), "--run-dir", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"tsitl replay: {rec}/flight.tlog through 'closed_form', in memory\n")
    assert "the same flight bit for bit" in out
    assert summary(tmp_path / "rep")["digest"] == summary(rec)["digest"]
    other = ["--method", "wls_baro"]
    assert main(["replay", str(rec), *other, "--run-dir", str(tmp_path / "b")]) == 0
    assert "a new one, as expected: the recording flew 'closed_form', this 'wls_baro'" in (
        capsys.readouterr().out
    )
    assert main(["simulate", *flags, *other, "--run-dir", str(tmp_path / "flown")]) == 0
    replayed, flown = summary(tmp_path / "b"), summary(tmp_path / "flown")
    assert replayed["digest"] == flown["digest"] != summary(rec)["digest"]
    assert replayed["replay_sim_s_per_wall_s"] > 0.0  # its speed is bench_gcs.py's figure


@pytest.mark.slow
def test_replay_names_what_is_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err
    assert main(["simulate", "--duration", "1", "--run-dir", str(tmp_path / "r")]) == 0
    (tmp_path / "r" / "flight.tlog").unlink()
    assert main(["replay", str(tmp_path / "r"), "--run-dir", str(tmp_path / "x")]) == 2
    assert "no flight.tlog" in capsys.readouterr().err
    # a GCS's recording without the ranging traffic: it says why and what would record it
    gcs_only = tmp_path / "gcs.tlog"
    with TlogWriter(gcs_only) as w:
        w.write([(0.1, Encoder(load_dialect(), 2).encode([Heartbeat(2)]))])
    argv = [
        "replay",
        str(tmp_path / "r"),
        "--tlog",
        str(gcs_only),
        "--run-dir",
        str(tmp_path / "y"),
    ]
    assert main(argv) == 2
    assert "no member RANGING_BEACON" in (err := capsys.readouterr().err)
    assert "--forward-ranging" in err
    argv[3] = str(tmp_path / "absent.tlog")
    assert main(argv) == 2
    assert "--tlog" in capsys.readouterr().err and not (tmp_path / "y").exists()


@pytest.mark.slow
def test_a_udp_recording_replays_to_its_digest(tmp_path: Path) -> None:
    """The ground's tlog of a run over UDP replays to its digest. In lockstep: paced, a
    loaded machine loses slots (the run says so) and the replay, which has every
    recorded beacon, then rightly differs; an equivalence run must lose nothing."""
    from tests.conftest import free_base_port, gcs_port

    port = free_base_port()
    argv = ["up", "--duration", "10", "--lockstep", "--run-dir", str(tmp_path / "udp")]
    argv += ["--base-port", str(port), "--gcs", f"127.0.0.1:{gcs_port(port)}", "--no-progress"]
    assert main(argv) == 0
    assert main(["replay", str(tmp_path / "udp"), "--run-dir", str(tmp_path / "rep")]) == 0
    assert summary(tmp_path / "udp")["lost_slots"] == 0
    assert summary(tmp_path / "rep")["digest"] == summary(tmp_path / "udp")["digest"]


@pytest.mark.slow
def test_replay_runs_nothing_a_recording_names_by_itself(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 19: replay imported the method recorded in a copied run directory and did
    not check its scenario; now a plug-in runs only when --method names it, and a
    changed scenario is refused unless --scenario names the file to use."""
    import shutil
    import sqlite3

    scenario = tmp_path / "mine.toml"
    shutil.copy(DEFAULT_SCENARIO, scenario)
    rec = tmp_path / "rec"
    flags = ["--scenario", str(scenario), "--duration", "3", "--run-dir", str(rec)]
    assert main(["simulate", *flags]) == 0
    with sqlite3.connect(rec / "metrics.sqlite") as db:
        db.execute("UPDATE run SET method = 'this:x'")  # importing `this` prints the Zen
    assert main(["replay", str(rec), "--run-dir", str(tmp_path / "a")]) == 2
    out = capsys.readouterr()
    assert "method 'this:x' is a plug-in; replay imports one only when --method" in out.err
    assert "Beautiful is better" not in out.out and not (tmp_path / "a").exists()
    scenario.write_text(scenario.read_text() + "\n# edited\n")
    argv = ["replay", str(rec), "--method", "closed_form", "--run-dir", str(tmp_path / "b")]
    assert main(argv) == 2
    assert "has changed since the recording" in capsys.readouterr().err
    assert main([*argv, "--scenario", str(scenario)]) == 0


@pytest.mark.slow
def test_replay_flies_the_recorded_alignment(tmp_path: Path) -> None:
    """A run flown with --no-align replays with it (it was not recorded: replay used the
    scenario's, and its digest differed)."""
    flags = ["--duration", "5", "--no-align"]
    assert main(["simulate", *flags, "--run-dir", str(tmp_path / "rec")]) == 0
    assert main(["replay", str(tmp_path / "rec"), "--run-dir", str(tmp_path / "rep")]) == 0
    assert summary(tmp_path / "rep")["digest"] == summary(tmp_path / "rec")["digest"]


@pytest.mark.slow
def test_replay_refuses_a_record_outside_the_run_and_warns_of_a_cut_tlog(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", "--duration", "3", "--run-dir", str(tmp_path / "rec")]) == 0
    tlog = tmp_path / "rec" / "flight.tlog"
    far = tmp_path / "far.tlog"
    beacon = Beacon(3, 10, 2, 2**61, (3.98e6, 1.42e6, 4.76e6), 0.0)  # at t = 2^61 ps
    with TlogWriter(far) as w:
        w.write([(0.1, Encoder(load_dialect(), 3).encode([beacon]))])
    argv = ["replay", str(tmp_path / "rec"), "--tlog", str(far), "--run-dir", str(tmp_path / "x")]
    assert main(argv) == 2
    assert "member 3's record at sim 2.30584e+06 s is outside the run" in capsys.readouterr().err
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(tlog.read_bytes()[:-7])
    argv = ["replay", str(tmp_path / "rec"), "--tlog", str(cut), "--run-dir", str(tmp_path / "y")]
    assert main(argv) == 0
    warned = summary(tmp_path / "y")["warnings"]
    assert any("cut-off record" in w for w in warned)


@pytest.mark.slow
def test_replay_of_another_recording_that_misses_frames_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A GCS that started late holds fewer beacons than the ground's own flight.tlog:
    its replay's digest is another, and that is what the verdict says (not a bug)."""
    rec = tmp_path / "rec"
    assert main(["simulate", "--duration", "5", "--run-dir", str(rec)]) == 0
    late = tmp_path / "late.tlog"
    records = list(read_tlog(rec / "flight.tlog"))
    with TlogWriter(late) as w:
        w.write(records[len(records) // 10 :])  # the first half-second missed
    capsys.readouterr()
    argv = ["replay", str(rec), "--tlog", str(late), "--run-dir", str(tmp_path / "r")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"{late} holds other frames than the ground's flight.tlog" in out
    assert "a bug" not in out
