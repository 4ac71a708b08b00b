"""The paper's k study (eq. (34)-(43)) and the `tsitl sweep` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight
from emulator.cli import main
from emulator.study.sweep import fly_draw, run_sweep

FIELDS = {
    "k",
    "method",
    "model",
    "draws",
    "epochs",
    "error_mean_m",
    "error_var_m2",
    "error_rms_m",
    "error_p95_m",
    "range_error_min_m",
    "range_error_max_m",
    "mean_x_m",
    "var_x_m2",
}


@pytest.fixture(scope="module")
def truth(flight: FormationFlight):  # type: ignore[no-untyped-def]
    return flight.states(flight.times(0.5))


def test_fixed_model_range_errors_scale_with_k(truth) -> None:  # type: ignore[no-untyped-def]
    # The same draw at k = 0.5 and k = 3: eq. (43) range errors scale by 6, as
    # the paper's 0.11-0.31 m and 0.67-1.88 m do. To second order
    # Delta d = k u.N - k^2 |N_perp|^2 / (2 D), so r3 - 6 r05 is bounded by
    # (9 - 6 * 0.25) |N|^2 / (2 D_min).
    _, r05, _, _ = fly_draw(truth, 0.5, "wls", model="fixed", rng=np.random.default_rng(4))
    _, r3, _, _ = fly_draw(truth, 3.0, "wls", model="fixed", rng=np.random.default_rng(4))
    unit = np.random.default_rng(4).standard_normal((4, 3))
    dist = np.linalg.norm(truth.position[:, 1:] - truth.position[:, :1], axis=-1)
    bound = 7.5 * np.sum(unit**2, axis=-1) / (2.0 * dist.min(axis=0))
    assert np.all(np.abs(r3 - 6.0 * r05) <= bound + 1e-9)
    assert np.corrcoef(r3.ravel(), r05.ravel())[0, 1] > 0.999
    # A fixed error is a position offset held all flight: over the straight
    # leg the range error of each member changes only with the geometry.
    straight = truth.segment == 0
    assert np.ptp(r05[straight], axis=0).max() < 0.1 * np.abs(r05).max()
    # Its size is k times a unit projection: at most k * |N(0, I_3)|.
    assert np.abs(r05).max() < 0.5 * 4.0


def test_white_model_draws_every_epoch(truth) -> None:  # type: ignore[no-untyped-def]
    _, r, _, _ = fly_draw(truth, 0.5, "wls", model="white", rng=np.random.default_rng(4))
    # independent draws: neighbouring epochs are uncorrelated
    c = np.corrcoef(r[1:, 0], r[:-1, 0])[0, 1]
    assert abs(c) < 0.2
    assert r[:, 0].std() == pytest.approx(0.5, rel=0.15)


def test_k_zero_is_exact(truth) -> None:  # type: ignore[no-untyped-def]
    rows, _ = run_sweep(truth, [0.0], ["closed_form", "wls"], draws=1, model="fixed", seed=1)
    for row in rows:
        assert row.range_error_max_m == 0.0
        assert row.error_mean_m <= 1e-6
        assert row.error_rms_m <= 1e-6


@pytest.mark.slow
def test_error_grows_with_k_and_results_depend_on_the_seed_only(truth) -> None:  # type: ignore[no-untyped-def]
    ks = [0.05, 0.5, 3.0]
    rows, _ = run_sweep(truth, ks, ["wls"], draws=4, model="fixed", seed=9)
    means = [r.error_mean_m for r in rows]
    assert means[0] < means[1] < means[2]
    again, _ = run_sweep(truth, ks, ["wls"], draws=4, model="fixed", seed=9)
    assert [r.error_mean_m for r in again] == means
    other, _ = run_sweep(truth, ks, ["wls"], draws=4, model="fixed", seed=10)
    assert [r.error_mean_m for r in other] != means


def test_sweep_rejects_bad_values(truth) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="k must be a finite number >= 0, got -1"):
        run_sweep(truth, [-1.0], ["wls"], draws=1, model="fixed", seed=0)
    with pytest.raises(ValueError, match="draws must be at least 1"):
        run_sweep(truth, [1.0], ["wls"], draws=0, model="fixed", seed=0)


@pytest.mark.slow
def test_cli_sweep_writes_json_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    plots = tmp_path / "plots"
    argv = ["sweep", "--k", "0,0.5", "--draws", "2", "--rate", "0.2"]
    argv += ["--method", "paper,wls", "--json", str(out), "--plots", str(plots)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["seed"] == 1
    rows = doc["rows"]
    assert len(rows) == 4
    assert set(rows[0]) >= FIELDS
    assert [(r["k"], r["method"]) for r in rows] == [
        (0.0, "paper"),
        (0.0, "wls"),
        (0.5, "paper"),
        (0.5, "wls"),
    ]
    assert rows[1]["error_mean_m"] < 1e-6
    for name in ("errors_vs_k.png", "range_errors_k0p5.png", "position_errors_k0p5.png"):
        assert (plots / name).read_bytes()[:4] == b"\x89PNG"


def test_cli_sweep_rejects_unknown_method(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--k", "1", "--method", "magic", "--json", str(tmp_path / "x.json")])
    assert info.value.code == 2
    # the registry's one wording, whichever command names the method
    err = capsys.readouterr().err
    assert "method 'magic' cannot run in the k study" in err and "got 'magic'" in err


def test_cli_sweep_names_a_method_it_cannot_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A registered method that is not a snapshot of the ranges alone: said why."""
    with pytest.raises(SystemExit):
        main(["sweep", "--k", "1", "--method", "ekf", "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert "method 'ekf' cannot run in the k study: it runs the snapshot methods" in err
    assert "paper, closed_form, wls" in err
