"""Formations of N members from a pattern (emulator/truth/formation.py)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from emulator.fix import dop
from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.runtime.run.options import SimulateOptions
from emulator.truth.config import ConfigError
from emulator.truth.formation import FormationConfig, offsets
from emulator.truth.trajectory import FormationFlight
from protocol.ports import clock_port, ground_port, uav_port

SCENARIOS = Path(DEFAULT_SCENARIO).parent


def _scenario(tmp_path: Path, base: str = "paper", **formation: object) -> Path:
    lines = [f'extends = "{SCENARIOS / (base + ".toml")}"', 'name = "generated"', "[formation]"]
    for k, v in formation.items():
        lines.append(f"{k} = {v!r}".replace("'", '"'))
    path = tmp_path / "formation.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_patterns_are_what_the_docs_say() -> None:
    s = 300.0
    vee = offsets(FormationConfig("vee", 6, s, 10.0))
    # ranks 1, 1, 2, 2, 3, 3 along the arms, left then right, behind the leader
    np.testing.assert_allclose(np.hypot(vee[:, 0], vee[:, 1]), [s, s, 2 * s, 2 * s, 3 * s, 3 * s])
    assert np.all(vee[:, 0] < 0) and list(np.sign(vee[:, 1])) == [-1, 1] * 3
    np.testing.assert_allclose(vee[:, 0], -np.abs(vee[:, 1]))  # 45 degrees
    np.testing.assert_array_equal(vee[:, 2], [10.0, -10.0] * 3)
    line = offsets(FormationConfig("line_abreast", 4, s))
    np.testing.assert_array_equal(line[:, 0], 0.0)
    np.testing.assert_allclose(line[:, 1], [-s, s, -2 * s, 2 * s])
    trail = offsets(FormationConfig("trail", 4, s))
    np.testing.assert_allclose(trail[:, 0], [-s, -2 * s, -3 * s, -4 * s])
    ring = offsets(FormationConfig("leader_centred", 50, s))
    radius = 50 * s / (2 * np.pi)  # neighbours a spacing apart on the ring
    np.testing.assert_allclose(np.hypot(ring[:, 0], ring[:, 1]), radius)
    gaps = np.linalg.norm(np.diff(ring[:, :2], axis=0), axis=1)
    assert gaps.min() >= s * 0.999
    small = offsets(FormationConfig("leader_centred", 4, s))  # the radius never below a spacing
    np.testing.assert_allclose(np.hypot(small[:, 0], small[:, 1]), s)


def test_a_generated_scenario_sizes_its_frame_and_flies_its_offsets(tmp_path: Path) -> None:
    path = _scenario(tmp_path, pattern="vee", members=50, spacing_m=300.0, height_stagger_m=10.0)
    sc = load_scenario(path)
    assert len(sc.members) == 50 and sc.sysids == tuple(range(1, 52))
    assert sc.formation == FormationConfig("vee", 50, 300.0, 10.0, 2)
    # 51 slots in the 100 ms frame, whole picoseconds, and the guard at most half a slot
    assert sc.tdma.slot_ms * 51 <= sc.tdma.frame_ms and sc.tdma.slot_ms > 1.96
    assert sc.tdma.guard_ms <= sc.tdma.slot_ms / 2
    flight = FormationFlight(sc)
    t = np.array([0.0, 1000.0, flight.duration_s])  # straight, in a turn, at the end
    st = flight.states(t)
    rel = offsets(sc.formation)
    d = np.linalg.norm(st.position[:, 1:] - st.position[:, :1], axis=-1)
    # the formation holds its shape through the turns (the up offset adds to the distance)
    np.testing.assert_allclose(d, np.broadcast_to(np.linalg.norm(rel, axis=1), d.shape), atol=0.2)
    heights = st.geodetic[:, 1:, 2] - st.geodetic[:, :1, 2]
    np.testing.assert_allclose(heights, np.broadcast_to(rel[:, 2], heights.shape), atol=0.01)
    # every sysid has its own port, clear of the ground's and the clock's
    ports = [uav_port(14600, s) for s in sc.sysids] + [ground_port(14600), clock_port(14600)]
    assert len(set(ports)) == len(ports)


def test_bad_formations_are_named(tmp_path: Path) -> None:
    cases = [
        ({"pattern": "diamond", "members": 8}, "formation.pattern"),
        ({"members": 3}, r"expected 4\.\.254 members, got 3"),
        ({"members": 8, "spacing_m": 0.0}, "spacing_m: expected a distance > 0 m"),
        ({"members": 8, "height_stagger_m": -1.0}, "height_stagger_m: expected >= 0 m"),
        ({"members": 8, "first_sysid": 250}, r"sysids 250\.\.257 must lie within 1\.\.255"),
        ({"members": 8, "first_sysid": 1}, "include the leader's 1"),
        ({"members": 8, "spacing_m": 100.0}, r"is 100\.0 m from the leader"),
    ]
    for formation, message in cases:
        with pytest.raises(ConfigError, match=message):
            load_scenario(_scenario(tmp_path, **formation))
    both = tmp_path / "both.toml"
    both.write_text((SCENARIOS / "paper.toml").read_text() + "\n[formation]\nmembers = 8\n")
    with pytest.raises(ConfigError, match=r"either \[formation\] or \[\[members\]\]"):
        load_scenario(both)


def test_the_paper_scenarios_are_as_they_were() -> None:
    """Explicit members keep the paper's construction: no up offset, Table 1's points."""
    sc = load_scenario()
    assert sc.formation is None and all(m.offset_m is None for m in sc.members)
    assert sc.tdma.slot_ms == 20.0


@pytest.mark.slow
def test_every_member_is_used_and_more_members_fix_better(tmp_path: Path) -> None:
    """A ring of 8 and of 16 around the leader with a baro: every member's range in
    every fix, the error shrinking as the members multiply (one-way, k = 0.5)."""
    rms = {}
    for n in (8, 16):
        path = _scenario(
            tmp_path, "leader-centred-baro", pattern="leader_centred", members=n, spacing_m=300.0
        )
        run = tmp_path / f"ring{n}"
        s = simulate(SimulateOptions(scenario=path, duration_s=10.0, run_dir=run), plots=False)
        assert s["lost_slots"] == 0 and s["availability"] == 1.0
        with sqlite3.connect(run / "metrics.sqlite") as db:
            heard = {h for (h,) in db.execute("SELECT members_heard FROM fixes")}
        assert heard == {n}
        rms[n] = s["error_rms_m"]
    assert rms[16] < rms[8] < 2.0


def test_a_vee_has_two_directions_only(tmp_path: Path) -> None:
    """Every member of a vee's arm lies on one line through the leader: their lines of
    sight coincide and one-way ranging (position and clock) is singular, whatever N."""
    sc = load_scenario(_scenario(tmp_path, pattern="vee", members=16))
    st = FormationFlight(sc).states([10.0])
    d = dop(st.position[0, 1:], st.position[0, 0])
    ring = load_scenario(
        _scenario(tmp_path, "leader-centred-baro", pattern="leader_centred", members=16)
    )
    st_ring = FormationFlight(ring).states([10.0])
    d_ring = dop(st_ring.position[0, 1:], st_ring.position[0, 0])
    assert float(d.hdop) > 1e5 and float(d_ring.hdop) < 10.0


def test_a_scenario_anywhere_extends_a_shipped_one_by_name(tmp_path: Path) -> None:
    """``extends = "paper.toml"`` from a folder without it: the shipped paper.toml."""
    path = tmp_path / "ring.toml"
    path.write_text(
        'extends = "paper.toml"\nname = "ring"\n[formation]\npattern = "leader_centred"\n'
        "members = 6\n"
    )
    sc = load_scenario(path)
    assert sc.leader == load_scenario().leader and len(sc.members) == 6
    missing = tmp_path / "missing.toml"
    missing.write_text('extends = "no-such.toml"\nname = "x"\n')
    with pytest.raises(ConfigError, match=r"no-such\.toml"):
        load_scenario(missing)
