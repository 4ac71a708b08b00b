"""A run's figures and its one-page HTML report."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from emulator.cli import main
from emulator.plan.scenario import DEFAULT_SCENARIO
from ground.core.monitor import FixRow
from ground.outputs.html import FIGURES
from ground.outputs.report import frames_touched, lost_slot_warnings, summarise


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report") / "run"
    scenario = str(DEFAULT_SCENARIO.parent / "two-way-ekf.toml")
    argv = ["simulate", "--scenario", scenario, "--start", "950"]
    assert main([*argv, "--duration", "15", "--run-dir", str(out)]) == 0
    return out


@pytest.mark.slow
def test_every_figure_renders(run: Path) -> None:
    for name in FIGURES:
        img = mpimg.imread(run / name)
        assert img.shape[0] > 400 and img.shape[1] > 800  # a real figure, not a stub
        assert float(np.std(img[..., :3])) > 0.05  # something is drawn on it


@pytest.mark.slow
def test_the_report_is_one_self_contained_page(run: Path) -> None:
    assert main(["report", str(run)]) == 0
    page = (run / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(FIGURES)
    assert "http://" not in page and "https://" not in page and "src='/" not in page
    summary = json.loads((run / "summary.json").read_text())
    assert summary["digest"] in page and "two-way-ekf" in page  # the summary and the scenario
    assert "[ranging]" in page  # the scenario file itself


def test_report_of_a_directory_that_is_not_a_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


def _rows(heard: list[int]) -> list[FixRow]:
    nan = float("nan")
    out = []
    for frame, h in enumerate(heard):
        values: dict[str, object] = {f.name: 0.0 for f in dataclasses.fields(FixRow)}
        values.update(frame=frame, t_s=frame * 0.1, available=True, status=0)
        values.update(members_used=h, members_heard=h, err_m=0.01, latency_s=nan)
        out.append(FixRow(**values))  # type: ignore[arg-type]
    return out


def test_slots_lost_outside_every_fault_window_are_a_warning() -> None:
    heard = [4] * 10 + [2] * 5 + [4] * 5  # frames 10-14 lost two slots each
    kw = {"expected_frames": 20, "members": 4, "seed": 1, "method": "paper", "frame_s": 0.1}
    jam = [{"index": 0, "kind": "jamming", "start_s": 1.0, "end_s": 1.5, "sysids": [2]}]
    paced = summarise(_rows(heard), **kw)  # type: ignore[arg-type]
    assert paced["lost_slots"] == paced["lost_slots_unexplained"] == 10
    (warning,) = paced["warnings"]
    assert "lost 10 of its 80 member slots" in warning and "not comparable" in warning
    assert "--lockstep" in warning and "--speedup" in warning
    faulted = summarise(_rows(heard), windows=jam, **kw)  # type: ignore[arg-type]
    assert faulted["lost_slots"] == 10 and faulted["lost_slots_unexplained"] == 0
    assert faulted["warnings"] == []
    # a frame whose fix never came lost every slot, whatever the windows
    gap = summarise(_rows(heard)[:-1], windows=jam, **kw)  # type: ignore[arg-type]
    assert gap["lost_slots_unexplained"] == 4 and len(gap["warnings"]) == 1


def test_a_fault_window_counts_every_frame_it_touches() -> None:
    # `tsitl fault --sysid 3 link off`, then `link ok`, at speedup 1: the ground
    # recorded the window 13.7269-19.5973 s from the answers, member 3 lost its slot in
    # frames 137-195, the first and the last of them touched mid-frame
    heard = [4] * 137 + [3] * (196 - 137) + [4] * 10
    kw = {"expected_frames": len(heard), "members": 4, "seed": 1, "method": "paper"}
    link = [
        {
            "index": "runtime-0",
            "kind": "runtime link off",
            "start_s": 13.7269,
            "end_s": 19.5973,
            "sysids": [3],
        }
    ]
    s = summarise(_rows(heard), windows=link, frame_s=0.1, **kw)  # type: ignore[arg-type]
    assert s["lost_slots"] == 59 and s["lost_slots_unexplained"] == 0 and s["warnings"] == []
    assert s["fault_windows"][0]["frames"] == 59
    # the frames around it stay outside: a slot lost there is still the host's
    heard[136] = heard[196] = 3
    s = summarise(_rows(heard), windows=link, frame_s=0.1, **kw)  # type: ignore[arg-type]
    assert s["lost_slots_unexplained"] == 2
    assert list(frames_touched(1.0, 1.5, 0.1)) == [10, 11, 12, 13, 14]
    assert list(frames_touched(2.05, 2.05, 0.1)) == [20]  # a clock step: its own frame


@pytest.mark.slow
def test_the_report_shows_the_warning(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lossy = tmp_path / "lossy"
    lossy.mkdir()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["warnings"] == []  # in memory nothing is lost
    summary["warnings"] = lost_slot_warnings(7, 7, 600)
    (lossy / "summary.json").write_text(json.dumps(summary))
    shutil.copy(run / "metrics.sqlite", lossy / "metrics.sqlite")
    assert main(["report", str(lossy)]) == 0
    page = (lossy / "report.html").read_text()
    assert "<li class='warning'>This run lost 7 of its 600 member slots" in page
    # the verdict comes before the summary table
    assert page.index("class='verdict'") < page.index("<h2>Summary</h2>")


@pytest.mark.slow
def test_the_report_leads_with_its_verdict(run: Path) -> None:
    assert main(["report", str(run)]) == 0
    page = (run / "report.html").read_text()
    title = page[page.index("<title>") + 7 : page.index("</title>")]
    assert title == f"telemetric-sitl: two-way-ekf, run {run.name}"
    head = page[: page.index("<h2>Summary</h2>")]
    assert "<b>Complete</b>: 150 of 150 frames, 0 lost slots, availability 99.3%" in head
    # flown from 950 s: not the shipped reference's run, and the page says why
    assert "NONE</b> no shipped reference: the run is not two-way-ekf.toml as shipped " in head
    assert "(it starts at 950 s)" in head
    assert "No warnings." in head


@pytest.mark.slow
def test_a_shipped_run_is_matched_against_its_reference(tmp_path: Path) -> None:
    from emulator.modes.verify import reference_verdict
    from ground.outputs.html import run_record, verdict

    out = tmp_path / "run"
    scenario = str(DEFAULT_SCENARIO.parent / "leader-centred.toml")
    argv = ["simulate", "--scenario", scenario, "--duration", "60", "--run-dir", str(out)]
    assert main([*argv, "--processes", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    record = run_record(out)
    v = verdict(summary, record, reference_verdict)
    assert (v.digest_word, v.ok) == ("MATCH", True)
    assert "shipped reference for leader-centred.toml 60 s" in v.digest_note
    summary["digest"] = "0" * 64
    v = verdict(summary, record, reference_verdict)
    assert (v.digest_word, v.ok) == ("DIFFER", False)
    assert "0000000000000000 differs from the shipped reference" in v.digest_note
    summary.update(complete=False, frames=300, availability=0.5, fixes=150)
    v = verdict(summary, record, reference_verdict)
    assert v.warnings[0] == "the run is not complete: 300 of 600 frames flown"
    assert "availability 50.0%: the leader had a usable fix in 150 of 300 frames" in v.warnings


def test_values_are_for_people() -> None:
    from ground.outputs.html import human

    assert human("started_unix_s", 0.0) == "1970-01-01 00:00:00 UTC"
    assert human("wall_s", 83.4) == "1 min 23 s" and human("wall_s", 7322.0) == "2 h 02 min"
    assert human("wall_s", 0.41) == "0.41 s"
    assert human("complete", True) == "yes" and human("duration_s", None) == "—"
    assert human("error_rms_m", 0.0123) == "0.0123 m" and human("error_var_m2", 2.0) == "2 m²"
    assert human("availability", 0.634) == "63.4%" and human("frames", 12) == "12"
    assert human("fix_latency_p99_ms", 3.25) == "3.25 ms"


@pytest.mark.slow
def test_the_report_shows_nested_values_as_tables_not_json(run: Path) -> None:
    assert main(["report", str(run)]) == 0
    page = (run / "report.html").read_text()
    summary = json.loads((run / "summary.json").read_text())
    assert isinstance(summary["members"], dict) and summary["members"]
    # the members, the rejections and the versions: tables, never a JSON dump
    assert '{"' not in page and "{&quot;" not in page
    assert "<th>fix_error_h_rms_m</th>" in page and "<th>numpy</th>" in page


@pytest.mark.slow
def test_the_summary_says_what_the_members_error_was(run: Path) -> None:
    summary = json.loads((run / "summary.json").read_text())
    # two-way-ekf.toml flies k = 0.5 m, a new draw every frame
    assert summary["members_error"] == "k = 0.5 m per ECEF axis, a new draw every frame (white)"


def test_cell_renders_each_kind_of_value() -> None:
    from ground.outputs.html import cell

    assert cell("error_rms_m", 0.125) == "0.125 m"
    assert cell("sysids", [2, 3]) == "2, 3"
    assert cell("x", {"a": 1}) == "<table><tr><th>a</th><td>1</td></tr></table>"
    assert cell("v", '{"numpy": "2.4"}').count("<td>2.4</td>") == 1  # the record's JSON text
    assert cell("w", [{"k": 1}, {"k": 2, "j": None}]).count("<tr>") == 3
