"""Campaigns: the grid file, its cells, and a run on Dask's own LocalCluster."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from emulator.cli import main
from emulator.modes.simulate import simulate
from emulator.runtime.run.options import SimulateOptions
from emulator.study.campaign import load_grid, run_campaign
from emulator.truth.config import ConfigError

GRID = """
[campaign]
duration_s = 2.0

[grid]
seed = [1, 2]
method = ["closed_form", "wls"]

[variants.ideal]
[variants.drift.leader_clock]
drift = 1.0e-6
"""


def grid_file(tmp_path: Path, text: str = GRID) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


def test_the_cells_are_the_product_of_the_axes_and_the_variants(tmp_path: Path) -> None:
    grid = load_grid(grid_file(tmp_path))
    cells = grid.cells()
    assert len(cells) == 2 * 2 * 2
    assert len({c.key for c in cells}) == 8  # each cell its own key ...
    assert [c.key for c in load_grid(grid_file(tmp_path)).cells()] == [c.key for c in cells]
    first = cells[0].axes()  # ... and the same key from the same file
    assert first == {"variant": "ideal", "duration_s": 2.0, "method": "closed_form", "seed": 1}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nspeed = [1]\n", "grid.speed: unknown axis"),
        ("[grid]\nk = []\n", "grid.k: expected a non-empty list"),
        ("[grid]\nseed = [1, 2.5]\n", "grid.seed[1]: expected int, got 2.5"),
        ("[campaign]\nk = 0.5\n[grid]\nk = [1.0]\n", "grid.k: also fixed in [campaign]"),
        ("[campaign]\nscenario = 'nowhere.toml'\n", "campaign.scenario: no file 'nowhere.toml'"),
        ("[runs]\n", "runs: unknown section"),
        ("[variants.bad.leader_clock]\ndrfit = 1.0\n", "variant 'bad'"),
        # a method the variant's ranging cannot run: the registry's one error, before a worker
        (
            "[grid]\nmethod = ['wls_baro', 'closed_form']\n"
            "[variants.tw.ranging]\nmode = 'two_way'\n",
            "variant 'tw': method 'closed_form' cannot run here",
        ),
        # a value bad in one cell only (not the first): named by its cell, at load
        ("[grid]\nk = [0.5, -1.0]\n", "cell {'variant': '', 'k': -1.0}: --k -1.0: expected"),
        ("[grid]\nduration_s = [2.0, 0.0]\n", "'duration_s': 0.0}: --duration 0.0"),
    ],
)
def test_a_bad_grid_names_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_grid(grid_file(tmp_path, text))


def test_the_cli_refuses_a_bad_grid_before_any_cluster(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["campaign", str(grid_file(tmp_path, "[grid]\nspeed = [1]\n"))]) == 2
    assert "grid.speed: unknown axis" in capsys.readouterr().err
    assert main(["campaign", str(grid_file(tmp_path)), "--dry-run"]) == 0
    assert "8 cells" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_campaign_on_a_local_cluster_matches_its_runs_and_resumes(tmp_path: Path) -> None:
    """Eight cells on a LocalCluster of two workers: each row's digest is that of the same
    run done here with `simulate`; a campaign missing one row (killed) runs that one only."""
    grid = load_grid(grid_file(tmp_path))
    out = tmp_path / "out"
    first = run_campaign(grid, out, workers=2)
    assert (first["cells"], first["ran"], first["resumed"]) == (8, 8, 0)
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 8 and (out / "results.csv").exists() and (out / "campaign.png").exists()
    by_axes = {(r["variant"], r["method"], r["seed"]): r for r in table}
    row = by_axes[("ideal", "wls", 2)]
    here = simulate(
        SimulateOptions(duration_s=2.0, method="wls", seed=2, run_dir=tmp_path / "here"),
        plots=False,
    )
    assert row["digest"] == here["digest"] and row["frames"] == here["frames"] == 20
    assert by_axes[("drift", "wls", 2)]["digest"] != row["digest"]  # the variant flew
    # killed before its last row: started again, it runs what is missing only
    (out / "cells" / f"{row['key']}.json").unlink()
    again = run_campaign(grid, out, workers=2)
    assert (again["ran"], again["resumed"]) == (1, 7)
    kept = json.loads((out / "cells" / f"{row['key']}.json").read_text())
    assert kept["digest"] == row["digest"]
    assert len(pq.read_table(out / "results.parquet")) == 8


def test_the_campaign_figure_keeps_an_rms_above_zero(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from emulator.study import figures
    from emulator.study.campaign import _plot

    kept: list[object] = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, path: kept.append(fig))
    rows = [
        {"method": "paper", "k": k, "error_rms_m": rms, "availability": 1.0}
        for k, rms in ((0.0, 2e-6), (0.5, 90.0), (3.0, 400.0))
    ]
    _plot(rows, tmp_path / "campaign.png")
    (fig,) = kept
    ax = fig.axes[0]  # type: ignore[attr-defined]
    assert ax.get_yscale() == "symlog" and ax.get_ylim()[0] == 0.0
