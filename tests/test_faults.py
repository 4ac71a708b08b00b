"""Fault injection: each fault changes what it should, and clearing it restores the metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emulator.devices.channel import packet_error_rate, timing_sigma_s
from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig, RadioConfig
from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.runtime.run.options import GroundOptions
from emulator.truth.config import ConfigError
from ground.core.store import FixStore
from protocol.dialect import Dialect
from protocol.units import C_MPS

C = C_MPS


def scenario_with(tmp_path: Path, faults: str, *, ideal_clock: bool = True) -> Path:
    text = DEFAULT_SCENARIO.read_text()
    if ideal_clock:
        text = text.replace("offset_s = 2.5e-6", "offset_s = 0.0").replace(
            "drift = 1.0e-11", "drift = 0.0"
        )
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "s.toml"
    path.write_text(text + "\n" + faults)
    return path


def fly(tmp_path: Path, faults: str, duration: float = 60.0, **kw: object) -> tuple[dict, list]:  # type: ignore[type-arg]
    path = scenario_with(tmp_path, faults, **kw)  # type: ignore[arg-type]
    run_dir = tmp_path / "run"
    summary = simulate(GroundOptions(scenario=path, duration_s=duration, run_dir=run_dir))
    rows = FixStore(run_dir / "metrics.sqlite").all()
    return summary, rows


def window(rows: list, t0: float, t1: float) -> list:  # type: ignore[type-arg]
    return [r for r in rows if t0 <= r.frame * 0.1 < t1]


@pytest.mark.slow
def test_loss_on_one_member_lowers_availability_by_the_rate(tmp_path: Path) -> None:
    faults = (
        '[[faults]]\nkind = "loss"\nstart_s = 10.0\nend_s = 40.0\nsysids = [3]\nprobability = 0.3\n'
    )
    summary, rows = fly(tmp_path, faults)
    w = summary["fault_windows"][0]
    assert w["kind"] == "loss" and w["frames"] == 300
    # 300 frames, 4 ranges needed: availability 1 - 0.3, within 3 sigma (0.079)
    assert w["availability"] == pytest.approx(0.7, abs=0.08)
    before, after = window(rows, 0, 10), window(rows, 40, 60)
    assert all(r.available for r in before + after)  # cleared: restored at once
    # and only that: the frames that have all four ranges are as exact as without it
    assert w["error_mean_m"] < 0.01
    assert summary["lost_slots"] == round((1 - w["availability"]) * 300)


@pytest.mark.slow
def test_member_off_and_back(tmp_path: Path) -> None:
    faults = '[[faults]]\nkind = "off"\nstart_s = 20.0\nend_s = 30.0\nsysids = [4]\n'
    summary, rows = fly(tmp_path, faults, duration=40.0)
    assert summary["fault_windows"][0]["availability"] == 0.0
    assert all(r.members_heard == 3 and not r.available for r in window(rows, 20, 30))
    back = window(rows, 30.2, 40)
    assert all(r.available for r in back)
    assert np.mean([r.err_m for r in back]) < 0.01


@pytest.mark.slow
def test_burst_loss_matches_the_gilbert_elliott_stationary_rate(tmp_path: Path) -> None:
    faults = (
        '[[faults]]\nkind = "burst_loss"\nstart_s = 0.0\nend_s = 100.0\nsysids = [2]\n'
        "p_good_bad = 0.05\np_bad_good = 0.2\nloss_good = 0.0\nloss_bad = 1.0\n"
    )
    summary, rows = fly(tmp_path, faults, duration=100.0)
    # stationary: P(bad) = 0.05 / 0.25 = 0.2; losses come in bursts of mean 1 / 0.2 = 5 frames
    assert 1.0 - summary["availability"] == pytest.approx(0.2, abs=0.07)
    lost = np.array([not r.available for r in rows])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert runs.mean() > 2.5


@pytest.mark.slow
def test_range_noise_raises_the_error_and_clearing_restores_it(tmp_path: Path) -> None:
    faults = '[[faults]]\nkind = "range_noise"\nstart_s = 10.0\nend_s = 20.0\nsigma_m = 0.05\n'
    summary, rows = fly(tmp_path, faults, duration=40.0)
    inside = np.mean([r.err_m for r in window(rows, 10, 20)])
    # the leader relearns its bias rate from its own fixes: about 14 s (docs/FAULTS.md)
    after = np.mean([r.err_m for r in window(rows, 34, 40)])
    assert inside > 1.0  # 5 cm of range noise: metres here (REPRODUCTION.md)
    assert after < 0.01
    assert summary["fault_windows"][0]["error_mean_m"] == pytest.approx(inside, rel=0.02)


@pytest.mark.slow
def test_leader_clock_ppm_moves_the_bias_at_the_injected_rate(tmp_path: Path) -> None:
    faults = '[[faults]]\nkind = "clock_ppm"\nstart_s = 10.0\nend_s = 30.0\nppm = 1.0\n'
    _, rows = fly(tmp_path, faults, duration=50.0)
    w = [r for r in window(rows, 15, 30) if r.available]
    t = np.array([r.t_s for r in w])
    slope = np.polyfit(t, [r.bias_m for r in w], 1)[0]
    assert slope == pytest.approx(C * 1e-6, rel=0.01)  # 299.8 m/s
    before = [r for r in window(rows, 0, 10) if r.available]
    assert np.ptp([r.bias_m for r in before]) < 1e-3
    # after it the bias is still again, 20 s x 1 ppm = 6 km on (the phase stays)
    after = [r for r in window(rows, 44, 50) if r.available]
    assert np.ptp([r.bias_m for r in after]) < 1e-3
    assert abs(after[-1].bias_m - C * 1e-6 * 20.0) < 0.01
    assert np.mean([r.err_m for r in after]) < 0.05


@pytest.mark.slow
def test_member_clock_drift_raises_the_error(tmp_path: Path) -> None:
    # the common-bias model cannot absorb one member's clock
    faults = '[[faults]]\nkind = "member_clock"\nstart_s = 10.0\nsysids = [2]\nppm = 1e-4\n'
    _, rows = fly(tmp_path, faults, duration=40.0)
    before = np.mean([r.err_m for r in window(rows, 0, 10)])
    late = np.mean([r.err_m for r in window(rows, 30, 40)])
    assert late > 100 * max(before, 1e-6)
    assert late > 0.1


@pytest.mark.slow
def test_a_near_jammer_degrades_and_a_far_one_does_not(tmp_path: Path) -> None:
    def jammer(at: str) -> str:
        return f'[[faults]]\nkind = "jammer"\nposition_ecef_km = {at}\npower_dbm = 40.0\n'

    s_near, _ = fly(tmp_path / "near", jammer("[3979.461, 1418.527, 4764.761]"), duration=10.0)
    # 50 km away (along ECEF z)
    s_far, _ = fly(tmp_path / "far", jammer("[3979.461, 1418.527, 4814.761]"), duration=10.0)
    assert s_near["availability"] < 0.5
    assert s_far["availability"] == 1.0
    # far away the receiver floor still leaves centimetre timing noise: metres of fix error
    assert s_far["error_mean_m"] > 0.01


def test_link_budget_physics() -> None:
    r = RadioConfig()
    hi, lo = 10.0**4, 10.0**0.5
    # timing noise falls as 1 / sqrt(SINR) down to the floor (33 ps = 1 cm)
    assert float(timing_sigma_s(lo, r)) > float(timing_sigma_s(hi, r))
    assert float(timing_sigma_s(1e12, r)) == pytest.approx(33e-12, rel=1e-3)
    assert float(packet_error_rate(hi, r)) < 1e-9
    assert float(packet_error_rate(10.0**-1, r)) > 0.99


def test_tcxo_oscillator_statistics() -> None:
    # the two-state model: over 100 s a TCXO's phase wanders by ~sqrt(q1 t + q2 t^3 / 3)
    ends = []
    for seed in range(200):
        clk = ClockModel(ClockConfig(oscillator="tcxo"), seed, (), (0.0, 100.0))
        ends.append(clk.offset_s(100.0))
    q1, q2 = 2e-21 / 2, 2 * np.pi**2 * 2e-20
    expected = np.sqrt(q1 * 100 + q2 * 100**3 / 3)
    assert np.std(ends) == pytest.approx(expected, rel=0.2)


def test_fault_validation_names_the_problem(tmp_path: Path) -> None:
    from emulator.plan.scenario import load_scenario

    bad = [
        (
            '[[faults]]\nkind = "loss"\nprobability = -0.1\n',
            "faults[0].probability",
            "probability in [0, 1]",
        ),
        ('[[faults]]\nkind = "loss"\n', "faults[0].probability", "missing key"),
        ('[[faults]]\nkind = "sunspots"\n', "faults[0].kind", "expected one of"),
        (
            '[[faults]]\nkind = "jammer"\npower_dbm = 30.0\n',
            "faults[0].position_ecef_km",
            "exactly one",
        ),
        ('[[faults]]\nkind = "off"\nsysids = [9]\n', "faults[0].sysids", "sysid 9"),
        (
            '[[faults]]\nkind = "off"\nstart_s = 5.0\nend_s = 1.0\n',
            "faults[0].end_s",
            "end_s > start_s",
        ),
    ]
    for text, key, message in bad:
        with pytest.raises(ConfigError) as info:
            load_scenario(scenario_with(tmp_path, text))
        assert info.value.key == key and message in info.value.message, (text, info.value)


@pytest.mark.slow
def test_leader_clock_step_and_ramp(tmp_path: Path) -> None:
    faults = (
        '[[faults]]\nkind = "clock_step"\nstart_s = 10.0\nstep_s = 1e-6\n'
        '[[faults]]\nkind = "clock_ramp"\nstart_s = 30.0\nend_s = 40.0\nppm_per_s = 0.01\n'
    )
    _, rows = fly(tmp_path, faults, duration=40.0)

    def bias(t0: float, t1: float) -> np.ndarray:
        return np.array([(r.t_s, r.bias_m) for r in window(rows, t0, t1) if r.available])

    jump = bias(20, 30)[:, 1].mean() - bias(0, 10)[:, 1].mean()
    assert jump == pytest.approx(C * 1e-6, abs=0.01)  # 299.79 m
    ramp = bias(33, 40)
    curvature = 2.0 * np.polyfit(ramp[:, 0], ramp[:, 1], 2)[0]
    assert curvature == pytest.approx(C * 0.01e-6, rel=0.05)  # b'' = 3.0 m/s^2


@pytest.mark.slow
def test_a_jammer_carried_by_a_member(tmp_path: Path) -> None:
    faults = '[[faults]]\nkind = "jammer"\nstart_s = 5.0\nend_s = 10.0\ncarrier_sysid = 5\n'
    faults += "power_dbm = 40.0\n"
    summary, rows = fly(tmp_path, faults, duration=15.0)
    w = summary["fault_windows"][0]
    # 853 m from the leader, the 10 W jammer leaves every link 3-9 dB of SINR:
    # the packets get through, the ranges are tens of centimetres noisy
    assert w["availability"] == 1.0
    assert w["error_mean_m"] > 1.0
    assert np.mean([r.err_m for r in window(rows, 0, 5)]) < 0.01


@pytest.mark.parametrize("failure", [3, 6], ids=["garbage", "delayed"])
def test_runtime_link_failures_act_on_that_link_only(
    tmp_path: Path, dialect: Dialect, failure: int
) -> None:
    from emulator.plan.scenario import load_scenario
    from emulator.truth.trajectory import FormationFlight
    from tests.helpers import fly as fly_memory

    scenario = load_scenario(scenario_with(tmp_path, ""))
    flight = FormationFlight(scenario)

    def inject(run: object) -> None:
        run.uavs[3].faults.failure = failure  # type: ignore[attr-defined]

    run = fly_memory(scenario, flight, dialect, start=0.0, duration=10.0, before=inject)
    rows = run.rows
    if failure == 3:  # every datagram of member 3 is corrupt: counted, dropped, frames unavailable
        assert run.leader.decoder.stats.malformed == 100
        assert not any(r.available for r in rows)
        assert all(r.members_heard == 3 for r in rows)
    else:  # 10 ns late on one link: a 3 m range bias there, metres of fix error
        assert all(r.available for r in rows)
        assert np.mean([r.err_m for r in rows]) > 0.5


def test_the_loader_builds_the_kind_it_names(tmp_path: Path) -> None:
    """[[faults]] tables: the class their kind names; a missing parameter or an unknown
    kind is an error naming the key."""
    from emulator.devices.fault_plan import FAULTS, GnssJammer, Meaconer

    def load(body: str) -> object:
        path = tmp_path / "f.toml"
        path.write_text('extends = "paper.toml"\n[[faults]]\n' + body)
        return load_scenario(path)

    sc = load('kind = "meaconer"\nsysids = [3]\ndelay_ns = 40.0\n')
    assert isinstance(sc.faults[0], Meaconer) and sc.faults[0].delay_ns == 40.0  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match=r"faults\[0\]\.delay_ns: missing key"):
        load('kind = "meaconer"\nsysids = [3]\n')
    with pytest.raises(ConfigError, match=r"faults\[0\]\.kind: expected one of 'jammer'"):
        load('kind = "sunspots"\n')
    with pytest.raises(ConfigError, match=r"faults\[0\]\.probability: unknown key"):
        load('kind = "off"\nprobability = 0.5\n')
    assert set(FAULTS) == {
        "jammer", "loss", "burst_loss", "range_noise", "off", "clock_step", "clock_ppm",
        "clock_ramp", "member_clock", "false_position", "meaconer", "gnss_jammer",
    }  # fmt: skip
    jam = load('kind = "gnss_jammer"\ncarrier_sysid = 1\npower_dbm = 30.0\nsysids = [3]\n')
    assert jam.faults[0] == GnssJammer(carrier_sysid=1, power_dbm=30.0, sysids=(3,))  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match=r"faults\[0\]\.radius_m"):
        load('kind = "gnss_jammer"\ncarrier_sysid = 1\n')


def test_faults_md_has_the_registry_table() -> None:
    from emulator.devices.fault_plan import markdown_table

    doc = (Path(__file__).resolve().parent.parent / "docs" / "FAULTS.md").read_text()
    assert markdown_table() in doc
