"""The scenario loader: every error names the file, the key path and what was expected."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.plan.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from emulator.truth.config import ConfigError

PAPER_TEXT = DEFAULT_SCENARIO.read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def error_of(tmp_path: Path, text: str) -> ConfigError:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    assert str(p) in str(info.value)
    return info.value


def test_paper_scenario_matches_table_1(paper: Scenario) -> None:
    assert paper.flight.speed_mps == 86.1
    assert paper.flight.height_m == 1850.0
    assert paper.sysids == (1, 2, 3, 4, 5)
    assert paper.leader.name == "ZP_V"
    assert paper.leader.start_ecef_km == (3979.461, 1418.527, 4764.761)
    assert paper.members[3].start_ecef_km == (3980.085, 1418.095, 4764.371)
    assert [t.direction for t in paper.turns] == ["left", "right", "left"]


def test_unknown_key(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace("speed_mps = 86.1", "speed_mps = 86.1\nspeed = 3"))
    assert err.key == "flight.speed"
    assert "unknown key" in err.message


def test_missing_key(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace("height_m = 1850.0\n", ""))
    assert err.key == "flight.height_m"
    assert "missing key" in err.message


def test_wrong_type_names_the_array_element(tmp_path: Path) -> None:
    text = PAPER_TEXT.replace(
        "start_ecef_km = [3979.211, 1417.818, 4765.177]",
        'start_ecef_km = [3979.211, "x", 4765.177]',
    )
    err = error_of(tmp_path, text)
    assert err.key == "members[1].start_ecef_km[1]"
    assert "expected a number" in err.message


def test_wrong_array_length(tmp_path: Path) -> None:
    text = PAPER_TEXT.replace(
        "start_ecef_km = [3979.211, 1417.818, 4765.177]", "start_ecef_km = [3979.211, 1417.818]"
    )
    err = error_of(tmp_path, text)
    assert err.key == "members[1].start_ecef_km"
    assert "3 values" in err.message


def test_non_positive_speed(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace("speed_mps = 86.1", "speed_mps = 0"))
    assert err.key == "flight.speed_mps"
    assert "positive" in err.message


def test_bad_choice(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace('straight = "geodesic"', 'straight = "curvy"'))
    assert err.key == "flight.straight"
    assert "'geodesic'" in err.message and "'ecef_chord'" in err.message


def test_member_too_close(tmp_path: Path) -> None:
    # ZP_1 moved to 100 m east of the leader's start (1 km ECEF ~ along x, y)
    text = PAPER_TEXT.replace(
        "start_ecef_km = [3979.345, 1418.168, 4764.963]",
        "start_ecef_km = [3979.461, 1418.627, 4764.761]",
    )
    err = error_of(tmp_path, text)
    assert err.key == "members[0].start_ecef_km"
    assert re.search(r"is 100\.0 m from the leader; expected 300-20000 m", err.message)


def test_member_too_far(tmp_path: Path) -> None:
    text = PAPER_TEXT.replace(
        "start_ecef_km = [3980.085, 1418.095, 4764.371]",
        "start_ecef_km = [4004.461, 1418.527, 4764.761]",
    )
    err = error_of(tmp_path, text)
    assert err.key == "members[3].start_ecef_km"
    assert "25000.0 m from the leader; expected 300-20000 m" in err.message


def test_fewer_than_four_members(tmp_path: Path) -> None:
    head, _, _ = PAPER_TEXT.partition("[[members]]\nsysid = 5")
    turns = PAPER_TEXT[PAPER_TEXT.index("[[turns]]") :]
    err = error_of(tmp_path, head + turns)
    assert err.key == "members"
    assert "at least 4 members" in err.message and "got 3" in err.message


def test_duplicate_sysid(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace("sysid = 5", "sysid = 2"))
    assert err.key == "members"
    assert "unique" in err.message


def test_turn_validation(tmp_path: Path) -> None:
    err = error_of(tmp_path, PAPER_TEXT.replace("radius_m = 2500.0", "radius_m = -1.0", 1))
    assert err.key == "turns[0].radius_m"


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    err = error_of(tmp_path, "name = ")
    assert "not valid TOML" in err.message


_scalars = st.one_of(
    st.booleans(), st.integers(-(10**6), 10**6), st.floats(allow_nan=True), st.text(max_size=8)
)
_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(
    overrides=st.dictionaries(
        st.sampled_from(
            ["name", "seed", "tdma", "flight", "leader", "members", "turns", "faults", "fix"]
        ),
        _values,
        max_size=3,
    )
)
def test_loader_fuzz_only_config_errors(overrides: dict[str, object]) -> None:
    """Whatever the tables hold, the loader answers with a ConfigError or a scenario."""
    import tomllib

    from emulator.truth.config import build

    table = tomllib.loads(DEFAULT_SCENARIO.read_text())
    table.update(overrides)
    try:
        build(Scenario, table, source="fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml")
