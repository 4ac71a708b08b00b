"""Options per role: from TOML, flags override, one declaration, files children read."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from emulator.runtime.run.flags import add_flags, from_args, write_options
from emulator.runtime.run.options import (
    GroundOptions,
    RunOptions,
    UavOptions,
    UpOptions,
    parse_address,
)
from emulator.truth.config import ConfigError


def parse(cls: type, argv: list[str]) -> object:
    p = argparse.ArgumentParser()
    add_flags(p, cls, config=True)
    return from_args(cls, p.parse_args(argv))


def test_flags_override_the_file_only_where_given(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text('speedup = 8.0\nseed = 3\nmethod = "wls"\nduration_s = 40.0\n')
    opts = parse(UpOptions, ["--config", str(cfg), "--seed", "5", "--no-align"])
    assert isinstance(opts, UpOptions)
    assert (opts.speedup, opts.seed, opts.method, opts.duration_s) == (8.0, 5, "wls", 40.0)
    assert opts.align is False and opts.k is None  # unset: the scenario decides


def test_a_child_reads_what_up_wrote(tmp_path: Path) -> None:
    up = UpOptions(speedup=20.0, k=0.5, start_s=950.0, base_port=21000, run_dir=tmp_path)
    path = write_options(up, tmp_path / "run.toml", RunOptions)
    uav = parse(UavOptions, ["--config", str(path), "--sysid", "3"])
    assert isinstance(uav, UavOptions) and uav.sysid == 3
    assert (uav.speedup, uav.k, uav.start_s, uav.base_port) == (20.0, 0.5, 950.0, 21000)
    assert uav.scenario == up.scenario
    ground = parse(GroundOptions, ["--config", str(path), "--run-dir", str(tmp_path / "g")])
    assert isinstance(ground, GroundOptions) and ground.run_dir == tmp_path / "g"


def test_one_declaration_gives_every_flag() -> None:
    p = argparse.ArgumentParser()
    add_flags(p, UpOptions, config=True)
    flags = {s for a in p._actions for s in a.option_strings}
    for flag in ("--duration", "--start", "--base-port", "--no-align", "--no-progress", "--gcs"):
        assert flag in flags
    assert {"--out", "--instance", "--forward-ranging"} <= flags


def test_several_outputs_and_an_instance_move_the_plan(tmp_path: Path) -> None:
    # parsed only, nothing is sent: a second loopback address stands for another host
    opts = parse(UpOptions, ["--out", "127.0.0.1:14550", "--gcs", "127.0.0.2:14551"])
    assert isinstance(opts, UpOptions)
    assert opts.outputs == (("127.0.0.1", 14550), ("127.0.0.2", 14551))
    sc = opts.load_scenario()
    assert opts.peers(sc).outputs == opts.outputs
    # instance 2: every port moves by 2000, the default GCS output by 2
    two = parse(UpOptions, ["--instance", "2"])
    assert isinstance(two, UpOptions)
    peers = two.peers(two.load_scenario())
    assert peers.uav(3) == ("127.0.0.1", 16603) and peers.ground == ("127.0.0.1", 16900)
    assert peers.clock == ("127.0.0.1", 16901)
    assert peers.outputs == (("127.0.0.1", 14552),)
    # what `tsitl up` writes, a child reads back: both outputs, the instance
    path = write_options(
        UpOptions(out=("127.0.0.1:1", "127.0.0.1:2"), instance=3),
        tmp_path / "r.toml",
        RunOptions,
    )
    child = parse(UavOptions, ["--config", str(path), "--sysid", "2"])
    assert isinstance(child, UavOptions)
    assert child.outputs == (("127.0.0.1", 1), ("127.0.0.1", 2)) and child.ports_base == 17600


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speedup", "0"], "--speedup 0.0: expected a finite number > 0"),
        (["--speedup", "inf"], "--speedup inf: expected a finite number > 0"),
        (["--seed", "-3"], "--seed -3: expected an integer >= 0"),
        (["--out", "127.0.0.1:99999"], "--out: expected HOST:PORT"),
        (["--gcs", "127.0.0.1:1", "--out", "nohost"], "--out: expected HOST:PORT"),
        (["--instance", "50"], "--instance 50: expected 0..49"),
        (["--duration", "-1"], "--duration -1.0: expected a finite number > 0"),
    ],
)
def test_bad_values_name_the_flag(argv: list[str], message: str) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        parse(UpOptions, argv)


def test_bad_file_keys_name_the_file(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text("speedup = 'fast'\n")
    with pytest.raises(ConfigError, match=r"run\.toml: speedup: expected a number"):
        parse(UpOptions, ["--config", str(cfg)])
    cfg.write_text("sped = 2.0\n")
    with pytest.raises(ConfigError, match="unknown key"):
        parse(UpOptions, ["--config", str(cfg)])


def test_base_port_plan_must_fit(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--base-port 70000"):
        UpOptions(base_port=70000).load_scenario()


def test_parse_address() -> None:
    assert parse_address("uav3:14630") == ("uav3", 14630)
    # MAVProxy's spellings of an output, as its --out takes them
    assert parse_address("udp:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_address("udpout:localhost:14551") == ("localhost", 14551)
    assert parse_address("[::1]:14550") == ("::1", 14550)
    with pytest.raises(ValueError, match="the ground sends UDP to its outputs"):
        parse_address("udpin:127.0.0.1:14550")
    with pytest.raises(ValueError, match=r"expected HOST:PORT \(or udp:HOST:PORT\)"):
        parse_address("bogus:127.0.0.1:14550")
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        parse_address("14630")


def test_a_profiled_process_writes_its_profile_and_its_top_functions(tmp_path: Path) -> None:
    from emulator.processes.profiling import profiled, top_functions

    def busy() -> int:
        return sum(i * i for i in range(200_000))

    with profiled(tmp_path / "prof", "uav3"):
        busy()
    total, rows = top_functions(tmp_path / "prof" / "uav3.prof", n=5)
    assert total > 0.0 and len(rows) == 5
    assert any("busy" in r.where or "genexpr" in r.where for r in rows)
    assert rows == sorted(rows, key=lambda r: r.own_s, reverse=True)
    with profiled(None, "nothing"):  # no folder: no profile
        busy()
    assert sorted(p.name for p in (tmp_path / "prof").iterdir()) == ["uav3.prof"]
    opts = parse(UavOptions, ["--sysid", "2", "--profile-dir", str(tmp_path / "p")])
    assert isinstance(opts, UavOptions) and opts.profile_dir == tmp_path / "p"


def test_lockstep_from_the_scenario_or_the_flag(tmp_path: Path) -> None:
    """[run] lockstep in the scenario, --lockstep / --no-lockstep over it; the start
    handshake compares it (a paced process cannot join a lockstep run)."""
    from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario

    locked = tmp_path / "locked.toml"
    locked.write_text(f'extends = "{DEFAULT_SCENARIO}"\nname = "locked"\n[run]\nlockstep = true\n')
    scenario = load_scenario(locked)
    assert scenario.run.lockstep and not load_scenario().run.lockstep
    assert RunOptions(scenario=locked).is_lockstep(scenario)
    assert not RunOptions(scenario=locked, lockstep=False).is_lockstep(scenario)
    paced, lockstep = RunOptions(), RunOptions(lockstep=True)
    paper = load_scenario()
    assert paced.fingerprint(paper)["lockstep"] is False
    assert lockstep.fingerprint(paper)["lockstep"] is True
    # no wall clock to lag behind: the fix deadline is three frames and the ground waits no grace
    assert lockstep.node_config(paper, 1).fix_deadline_s == pytest.approx(0.3)
    assert paced.node_config(paper, 1).fix_deadline_s == pytest.approx(1.0)

    assert lockstep.ground_grace_s(paper) == 0.0


def test_members_error_says_what_the_figures_show() -> None:
    import dataclasses

    from emulator.devices.config import NavigationConfig
    from emulator.plan.scenario import load_scenario
    from emulator.runtime.run.layout import members_error

    paper = load_scenario()
    assert paper.navigation.k == 0.0  # the demo's flight
    said = members_error(paper)
    assert said.startswith("k = 0 m: the members report their true positions")
    assert "Figure 10" in said
    white = dataclasses.replace(paper, navigation=NavigationConfig(k=0.5, model="white"))
    assert members_error(white) == "k = 0.5 m per ECEF axis, a new draw every frame (white)"
