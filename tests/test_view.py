"""The live view's scene and the exports, on short in-memory runs (no sockets)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from emulator.modes.simulate import simulate
from emulator.runtime.run.options import SimulateOptions
from emulator.view.show import find_run, finished_run
from emulator.view.viewer import GUARD, offline_index
from ground.outputs.export import KML_NS, write_geojson, write_kml, write_mcap
from ground.outputs.view import LiveView, SceneBatch, fault_marks

PAPER = Path(__file__).resolve().parents[1] / "emulator" / "scenarios" / "paper.toml"
#: two members off from 1 s to 2 s: the leader hears two of four, so no fix there
OFF = """
[[faults]]
kind = "off"
sysids = [2, 3]
start_s = 1.0
end_s = 2.0
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("view")
    scenario = root / "gapped.toml"
    scenario.write_text(PAPER.read_text().replace('name = "paper"', 'name = "gapped"') + OFF)
    out = root / "run"
    simulate(SimulateOptions(scenario=scenario, duration_s=4.0, run_dir=out), plots=False)
    return out


def test_the_scene_is_the_flight_seen_from_the_leader(run_dir: Path) -> None:
    run = finished_run(run_dir)
    batch = run.batch()
    assert batch is not None and len(batch.t_s) == len(run.rows) == 40
    flight = run.flight
    truth = flight.states(batch.t_s).position
    # the leader sits at the origin of the formation frame; the others at their
    # true offsets, in the run's east/north/up (round trip through pymap3d)
    assert np.all(batch.truth_formation[:, 0] == 0.0)
    lat, lon, h = run.scene.origin
    e, n, u = pymap3d.ecef2enu(truth[..., 0], truth[..., 1], truth[..., 2], lat, lon, h)
    back = np.stack([e, n, u], axis=-1)
    np.testing.assert_allclose(batch.truth_track, back, rtol=0, atol=1e-6)
    spacing = np.linalg.norm(batch.truth_formation[:, 1:], axis=-1)
    offsets = flight.planned_offsets
    planned = [math.hypot(*offsets[s][:2]) for s in flight.sysids[1:]]
    np.testing.assert_allclose(spacing[0], planned, rtol=1e-3)
    # the fix in the formation frame is its error: the monitor's east/north/up
    # (in the origin's axes, not the leader's: they turn 5e-5 rad in 344 m)
    ok = batch.available
    rows = [r for r in run.rows if r.available]
    enu = np.array([[r.err_e_m, r.err_n_m, r.err_u_m] for r in rows])
    got = batch.fix_formation[ok]
    # the same vector (a rotation keeps its length) turned by at most the angle the
    # leader moved through about the Earth's centre
    np.testing.assert_allclose(
        np.linalg.norm(got, axis=1), np.linalg.norm(enu, axis=1), rtol=1e-9, atol=1e-12
    )
    angle = np.linalg.norm(batch.truth_track[ok, 0], axis=1) / 6.35e6
    turn = np.linalg.norm(got - enu, axis=1)
    assert np.all(turn <= 1.01 * angle * np.linalg.norm(enu, axis=1) + 1e-15)


def test_a_frame_without_a_fix_is_a_gap_not_a_sample(run_dir: Path) -> None:
    batch = finished_run(run_dir).batch()
    assert batch is not None
    gap = ~batch.available
    # the members are off from 1 s to 2 s: those frames have no fix
    in_window = (batch.t_s > 1.1) & (batch.t_s < 1.9)
    assert gap[in_window].all() and not gap[batch.t_s < 0.9].any()
    for a in (batch.err_h_m, batch.err_v_m, batch.fix_track[:, 0]):
        assert np.isnan(a[gap]).all() and np.isfinite(a[~gap]).all()
    # a sigma may be infinite with a fix (a coplanar formation's vertical), never NaN
    for a in (batch.sigma_h_m, batch.sigma_v_m):
        assert np.isnan(a[gap]).all() and not np.isnan(a[~gap]).any()
    assert (batch.lost_slots[in_window] == 2).all()
    # availability after each frame: fixes so far over frames so far
    expect = np.cumsum(batch.available) / np.arange(1, len(gap) + 1)
    np.testing.assert_array_equal(batch.availability, expect)


def test_each_members_reported_position_is_its_truth_at_its_send_time(run_dir: Path) -> None:
    run = finished_run(run_dir)
    batch = run.batch()
    assert batch is not None
    flight = run.flight
    assert sorted(batch.reported) == [2, 3, 4, 5]
    for sysid, (t, where) in batch.reported.items():
        # k = 0: the beacon reports the member's true position at its send instant
        states = flight.states(t).position
        i = flight.sysids.index(sysid)
        lead = run.scene.enu(states[:, 0])
        np.testing.assert_allclose(where, run.scene.enu(states[:, i]) - lead, atol=1e-6)
    # members 2 and 3 were off for a second: ten frames' beacons fewer
    counts = {s: len(t) for s, (t, _) in batch.reported.items()}
    assert counts[2] == counts[3] == counts[4] - 10 == counts[5] - 10


class _Collect:
    def __init__(self) -> None:
        self.batches: list[SceneBatch] = []
        self.closed = False

    def send(self, batch: SceneBatch) -> None:
        self.batches.append(batch)

    def close(self) -> None:
        self.closed = True


def test_a_live_view_sends_each_frame_and_fault_mark_once(run_dir: Path) -> None:
    run = finished_run(run_dir)
    sink = _Collect()
    view = LiveView(run.scene, sink)
    half = len(run.rows) // 2
    view.add(run.rows[:half], run.frames)
    view.flush()
    view.flush()  # nothing new: nothing sent
    view.add(run.rows[half:], [])
    view.close()
    assert sink.closed and len(sink.batches) == 2
    frames = np.concatenate([b.frame for b in sink.batches])
    assert frames.tolist() == [r.frame for r in run.rows]
    marks = [m for b in sink.batches for m in b.marks]
    assert [m.text for m in marks] == [
        "fault 0 (off, a member's transmitter, UAV 2, 3) opens, until 2 s",
        "fault 0 (off, a member's transmitter, UAV 2, 3) closes",
    ]
    # the availability runs on across batches
    assert sink.batches[1].availability[-1] == pytest.approx(
        sum(r.available for r in run.rows) / len(run.rows)
    )


def test_fault_marks_of_a_window_that_never_closes() -> None:
    from emulator.devices.fault_plan import NEVER_S, Loss

    marks = fault_marks([Loss(start_s=5.0, probability=0.5)], NEVER_S)
    assert [(m.t_s, m.text, m.opens) for m in marks] == [
        (5.0, "fault 0 (loss, the members' links) opens, to the end", True)
    ]


def test_fault_marks_name_what_the_fault_acts_on() -> None:
    from emulator.devices.fault_plan import ClockPpm, Off

    marks = fault_marks([ClockPpm(start_s=1.0, end_s=2.0, ppm=1.0), Off(start_s=3.0, end_s=4.0,
                         sysids=(3,))], 100.0)  # fmt: skip
    assert marks[0].text == "fault 0 (clock_ppm, the leader's clock) opens, until 2 s"
    assert marks[2].text == "fault 1 (off, a member's transmitter, UAV 3) opens, until 4 s"


def test_geojson_round_trips_the_tracks_and_keeps_the_gap(run_dir: Path, tmp_path: Path) -> None:
    run = finished_run(run_dir)
    tracks = run.tracks()
    doc = json.loads(write_geojson(tracks, tmp_path / "f.geojson").read_text())
    truth = [f for f in doc["features"] if f["properties"]["kind"] == "truth"]
    assert [f["properties"]["sysid"] for f in truth] == [1, 2, 3, 4, 5]
    geod = run.flight.states(tracks.t_s).geodetic
    for i, f in enumerate(truth):
        lonlat = np.array(f["geometry"]["coordinates"])
        np.testing.assert_allclose(lonlat[:, [1, 0, 2]], geod[:, i], rtol=0, atol=1e-9)
    (fix,) = [f for f in doc["features"] if f["properties"]["kind"] == "fix"]
    pieces = fix["geometry"]["coordinates"]
    assert len(pieces) == 2  # before the members went off, and after they came back
    assert (
        sum(len(p) for p in pieces)
        == fix["properties"]["fixes"]
        == sum(r.available for r in run.rows)
    )


def test_kml_has_a_line_per_uav_and_the_fix_in_pieces(run_dir: Path, tmp_path: Path) -> None:
    run = finished_run(run_dir)
    tracks = run.tracks()
    root = ET.parse(write_kml(tracks, tmp_path / "f.kml")).getroot()
    ns = {"k": KML_NS}
    marks = root.findall(".//k:Placemark", ns)
    assert [m.findtext("k:name", namespaces=ns) for m in marks] == [
        "uav1 (leader)",
        "uav2",
        "uav3",
        "uav4",
        "uav5",
        "uav1 fix",
    ]
    first = marks[0].findtext(".//k:coordinates", namespaces=ns)
    assert first is not None
    lon, lat, h = (float(v) for v in first.split()[0].split(","))
    geod = run.flight.states(tracks.t_s[:1]).geodetic[0, 0]
    assert (lat, lon) == pytest.approx((geod[0], geod[1]), abs=1e-8)
    assert h == pytest.approx(geod[2], abs=1e-3)
    assert len(marks[-1].findall(".//k:LineString", ns)) == 2


def test_mcap_holds_every_frame_in_time_order(run_dir: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    run = finished_run(run_dir)
    tracks = run.tracks()
    path = write_mcap(tracks, tmp_path / "f.mcap")
    by_topic: dict[str, list[tuple[int, dict[str, object]]]] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            assert schema is not None
            by_topic.setdefault(channel.topic, []).append(
                (message.log_time, json.loads(message.data))
            )
    frames, fixes = len(run.rows), sum(r.available for r in run.rows)
    assert {t: len(m) for t, m in by_topic.items()} == {
        **{f"/uav{s}/truth": frames for s in (1, 2, 3, 4, 5)},
        "/leader/fix": fixes,
        "/leader/error": frames,
    }
    times = [ns for ns, _ in by_topic["/leader/error"]]
    want = [round((run.started_unix_s + r.t_s) * 1e9) for r in run.rows]
    assert times == want
    fix_rows = [r for r in run.rows if r.available]
    _, first = by_topic["/leader/fix"][0]
    cov = first["position_covariance"]
    assert isinstance(cov, list)
    assert cov[0] == pytest.approx(fix_rows[0].sigma_h_m ** 2 / 2) and cov[8] == pytest.approx(
        fix_rows[0].sigma_v_m ** 2
    )
    lost = [m["lost_slots"] for _, m in by_topic["/leader/error"]]
    assert max(lost) == 2 and min(lost) == 0


def test_rrd_holds_the_views_entities(run_dir: Path, tmp_path: Path) -> None:
    from ground.outputs.rerun_view import ENTITIES, RerunView, rrd_rows

    run = finished_run(run_dir)
    batch = run.batch()
    assert batch is not None
    path = tmp_path / "f.rrd"
    view = RerunView.to_file(str(path), batch.sysids, recording_id="t")
    view.send(batch)
    view.close()
    rows = rrd_rows(str(path))
    assert {f"/{e}" for e in ENTITIES} <= set(rows)
    assert {f"/formation/reported/uav{s}" for s in (2, 3, 4, 5)} <= set(rows)
    frames, fixes = len(run.rows), sum(r.available for r in run.rows)
    assert rows["/formation/truth"] == rows["/error/horizontal/error"] == frames
    assert rows["/fix/error"] == fixes
    assert rows["/faults"] == 2


def test_the_demo_directory_finds_its_flight(tmp_path: Path, run_dir: Path) -> None:
    (tmp_path / "flight").symlink_to(run_dir, target_is_directory=True)
    assert find_run(tmp_path) == tmp_path / "flight"
    assert find_run(run_dir) == run_dir
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"no metrics\.sqlite here or in"):
        find_run(empty)
    with pytest.raises(ValueError, match="no such run directory"):
        find_run(tmp_path / "gone")


def test_the_offline_page_drops_remote_links_and_loads_the_guard_first() -> None:
    page = (
        "<html><head><link rel='icon' href='favicon.ico'/>"
        '<link rel="preconnect" href="https://fonts.example.invalid" />'
        "<link\n href='https://fonts.example.invalid/css2?x' rel='stylesheet'\n/>"
        "<script src='re_viewer.js'></script></head></html>"
    )
    out = offline_index(page)
    assert "https://" not in out.replace(GUARD, "")
    assert "favicon.ico" in out
    assert out.index(GUARD) < out.index("re_viewer.js")


@pytest.mark.slow
def test_the_figures_draw_the_gap_as_a_gap(run_dir: Path, tmp_path: Path) -> None:
    from ground.core.store import FixStore
    from ground.outputs.figures import gaps, plot_run

    store = FixStore(run_dir / "metrics.sqlite")
    rows = store.all()
    store.close()
    t = np.array([r.t_s for r in rows])
    ok = np.array([r.available for r in rows])
    spans = gaps(t, ok, 0.1)
    # one span, from the first frame without a fix to the last, half a frame each side
    assert len(spans) == 1
    first, last = t[~ok][0], t[~ok][-1]
    assert spans[0] == pytest.approx((first - 0.05, last + 0.05))
    assert 0.9 < first < 1.1 and 1.9 < last < 2.1
    for path in plot_run(rows, tmp_path):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_along_and_cross_track_of_a_track_due_east() -> None:
    from ground.outputs.figures import along_cross, units

    truth = np.stack([np.arange(5.0) * 10.0, np.zeros(5)], axis=-1)
    err = np.array([[1.0, 2.0]] * 5)
    along, cross = along_cross(truth, err)
    # along the track is east; to its right is south, so a north error is -2 m cross-track
    np.testing.assert_allclose(along, 1.0)
    np.testing.assert_allclose(cross, -2.0)
    north = np.stack([np.zeros(5), np.arange(5.0)], axis=-1)
    along, cross = along_cross(north, err)
    np.testing.assert_allclose(along, 2.0)
    np.testing.assert_allclose(cross, 1.0)  # east is to the right of north
    assert units(5e-5) == (1e6, "µm") and units(0.05) == (1e3, "mm") and units(2.0) == (1.0, "m")


def test_a_finished_run_in_batches_is_the_run_in_one(run_dir: Path) -> None:
    whole = finished_run(run_dir).batch()
    parts = list(finished_run(run_dir).batches(frames=7))
    assert whole is not None and len(parts) == 6  # 40 frames: 5 of 7 and one of 5
    np.testing.assert_array_equal(np.concatenate([b.frame for b in parts]), whole.frame)
    np.testing.assert_array_equal(
        np.concatenate([b.fix_formation for b in parts]), whole.fix_formation
    )
    np.testing.assert_array_equal(
        np.concatenate([b.availability for b in parts]), whole.availability
    )
    for sysid, (t, where) in whole.reported.items():
        got = [b.reported[sysid] for b in parts if sysid in b.reported]
        np.testing.assert_array_equal(np.concatenate([g[0] for g in got]), t)
        np.testing.assert_array_equal(np.concatenate([g[1] for g in got]), where)
    assert [m.text for b in parts for m in b.marks] == [m.text for m in whole.marks]
    with pytest.raises(ValueError, match="frames must be positive"):
        next(finished_run(run_dir).batches(frames=0))


def test_the_error_panels_ceiling_ignores_the_start_up() -> None:
    """The paper's flight: a vertical sigma of 1e3-1e6 m over its first 4 s (the bias
    rate's start), then about 1.2 km; the ceiling is 5 times the median 3 sigma, so the
    start-up cannot set the axis once the run has flown a little longer than it."""
    from ground.outputs.rerun_view import CLIP_FACTOR, Ceiling

    ceiling = Ceiling()
    ramp = np.geomspace(2.4e3, 2.3e6, 35)
    assert ceiling.take(ramp, np.zeros(35)) == pytest.approx(CLIP_FACTOR * 3 * np.median(ramp))
    steady = np.full(100, 1.2e3)
    top = ceiling.take(steady, np.zeros(100))
    assert top == pytest.approx(CLIP_FACTOR * 3 * 1.2e3)
    assert top < ramp.max()
    # no sigma stated (a method without a covariance): the errors set it
    bare = Ceiling()
    assert bare.take(np.full(4, np.nan), np.array([1.0, 2.0, 3.0, np.nan])) == CLIP_FACTOR * 2.0
    assert Ceiling().take(np.array([np.nan]), np.array([np.nan])) == float("inf")
