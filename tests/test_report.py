"""A run's figures and its one-page HTML report."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from emulator.cli import main
from emulator.truth.scenario import DEFAULT_SCENARIO
from ground.html import FIGURES


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report") / "run"
    scenario = str(DEFAULT_SCENARIO.parent / "two-way-ekf.toml")
    argv = ["simulate", "--scenario", scenario, "--start", "950"]
    assert main([*argv, "--duration", "15", "--run-dir", str(out)]) == 0
    return out


def test_every_figure_renders(run: Path) -> None:
    for name in FIGURES:
        img = mpimg.imread(run / name)
        assert img.shape[0] > 400 and img.shape[1] > 800  # a real figure, not a stub
        assert float(np.std(img[..., :3])) > 0.05  # something is drawn on it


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
    assert "not a finished run directory" in capsys.readouterr().err
