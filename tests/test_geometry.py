"""The Cramér-Rao bounds of each measurement set: Table 1's figures, Monte Carlo, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from emulator import Scenario, load_scenario
from emulator.cli import main
from emulator.fix.snapshot.bounds import Configuration, enu_sigma
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.study.geometry import formation_variants
from emulator.truth.geodesy import enu_rotation


def table1(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    return scenario.leader.start_ecef_m, np.array([m.start_ecef_m for m in scenario.members])


def test_the_leader_inside_and_the_stacked_formation(paper: Scenario) -> None:
    leader, members = table1(paper)
    variants = {v.name: v.sigma_enu_m for v in formation_variants(leader, members, 1.0)}
    inside = variants["members 1 and 3 ahead (mirrored)"]
    assert inside["one-way"] == pytest.approx((0.76, 0.72, 952.0), rel=0.01)
    assert inside["one-way + baro 1 m"][:2] == pytest.approx((0.71, 0.71), rel=0.01)
    stacked = variants["heights +-300 m, one side up, one down"]
    assert stacked["one-way"][0] == pytest.approx(13.0, rel=0.02)


def test_the_shipped_leader_centred_scenario_is_that_formation() -> None:
    scenario = load_scenario(DEFAULT_SCENARIO.with_name("leader-centred.toml"))
    leader, members = table1(scenario)
    e, n, u = enu_sigma(members, leader, Configuration("one_way"))
    assert (e, n, u) == pytest.approx((0.76, 0.72, 952.0), rel=0.01)
    rot = enu_rotation(leader)
    ahead = ((members - leader) @ rot.T)[:, :2] @ np.array([-1.0, 1.0])
    assert sorted(np.sign(ahead)) == [-1.0, -1.0, 1.0, 1.0]  # two on each side of the leader


@pytest.mark.slow
def test_weighted_least_squares_reaches_the_two_way_plus_baro_bound() -> None:
    """Monte Carlo of the bound's own model: Gauss-Newton on ranges and a height."""
    rng = np.random.default_rng(4)
    sc = load_scenario()
    leader, members = table1(sc)
    config = Configuration("two_way", 1.0)
    bound = enu_sigma(members, leader, config, 0.5)
    rot = enu_rotation(leader)
    up = rot[2]
    errors = []
    for _ in range(3000):
        r = np.linalg.norm(members - leader, axis=1) + 0.5 * rng.standard_normal(4)
        h = up @ leader + 1.0 * rng.standard_normal()
        p = leader + rng.standard_normal(3)
        for _ in range(6):  # Gauss-Newton, weighted
            d = p - members
            rng_p = np.linalg.norm(d, axis=1)
            hmat = np.vstack([d / rng_p[:, None], up])
            res = np.concatenate([r - rng_p, [h - up @ p]])
            w = np.concatenate([np.full(4, 1 / 0.25), [1.0]])
            p = p + np.linalg.solve(hmat.T @ (w[:, None] * hmat), hmat.T @ (w * res))
        errors.append(rot @ (p - leader))
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms == pytest.approx(bound, rel=0.1)  # within 10% of its bound, per axis


@pytest.mark.slow
def test_cli_geometry_writes_json_and_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "g.json"
    argv = ["geometry", "--rate", "0.05", "--json", str(out), "--plot", str(tmp_path / "g.png")]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert set(doc["along_flight"]) == {
        "one-way",
        "one-way + baro 1 m",
        "two-way",
        "two-way + baro 1 m",
    }
    assert (tmp_path / "g.png").stat().st_size > 10_000
    assert "the bound favours" in capsys.readouterr().out
    assert main(["geometry", "--k", "0"]) == 2
