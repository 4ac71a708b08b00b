"""docs/SCENARIOS.md's reference is the dataclasses', and it names every key in use."""

from __future__ import annotations

import tomllib
from pathlib import Path

from emulator.plan.reference import BEGIN, END, keys, reference_block

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted(p for p in (ROOT / "emulator" / "scenarios").glob("*.toml")
                   if p.name != "digests.toml")  # fmt: skip
ARRAYS_OF_TABLES = {"members", "turns"}


def test_the_doc_holds_the_generated_reference() -> None:
    text = (ROOT / "docs" / "SCENARIOS.md").read_text()
    block = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert block == reference_block().strip(), "python -m emulator.plan.reference --write ..."


def _used(table: dict[str, object], prefix: str = "") -> set[tuple[str, str]]:
    out: set[tuple[str, str]] = set()
    for key, value in table.items():
        if key == "faults":  # docs/FAULTS.md, a table per kind
            continue
        where = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and key != "options":
            out |= _used(value, where)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for v in value:
                out |= _used(v, where)
        else:
            out.add((prefix, key))
    return out


def test_every_key_of_every_shipped_scenario_is_in_the_reference() -> None:
    known = {(k.table, k.name) for k in keys()}
    for path in SCENARIOS:
        missing = _used(tomllib.loads(path.read_text())) - known
        assert not missing, f"{path.name}: {sorted(missing)}"


def test_the_reference_says_what_is_required_and_the_true_defaults() -> None:
    by = {(k.table, k.name): k for k in keys()}
    assert by[("", "name")].default == "required"
    assert by[("flight", "speed_mps")].default == "required"
    assert (by[("flight", "speed_mps")].unit, by[("radio", "tx_power_dbm")].unit) == ("m/s", "dBm")
    # the paper's clock is not the default one: an ideal clock is
    assert by[("leader_clock", "offset_s")].default == "0"
    assert by[("leader_clock", "h0")].default == "none"
    assert by[("turns", "roll_s")].default == "3"
    assert by[("navigation", "cooperative")].type == '"none", "coop_ci" or package.module:Class'
    assert by[("security", "signing_key_file")].default == "none"
    assert {k.name for k in keys() if k.table == "radio"} >= {"frequency_mhz", "timing_floor_ps"}
