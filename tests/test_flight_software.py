"""The leader's flight software on synthetic measurements, without a network."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.inertial import InertialSensor
from emulator.models.inertial import InertialConfig
from emulator.modes.simulate import simulate
from emulator.node.clock_line import line_fit
from emulator.node.flight_software import FlightSoftware
from emulator.node.radio import RangeMeasurement
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.runtime.run.options import SimulateOptions
from emulator.truth.config import ConfigError
from ground.core.store import FixStore
from protocol.ranging import RangingMode
from protocol.status import FixStatus
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S

LEADER = np.array([4_000_000.0, 1_400_000.0, 4_800_000.0])
MEMBERS = LEADER + np.array(
    [[-300.0, 50.0, 10.0], [-500.0, -80.0, -20.0], [-700.0, 120.0, 60.0], [-860.0, -140.0, -40.0],
     [-400.0, 300.0, -200.0]]
)  # fmt: skip


def _software(method: str = "closed_form", **kw: object) -> FlightSoftware:
    clock = ClockModel(ClockConfig(), 0, (), (0.0, 100.0))
    ins = InertialSensor.leader(
        InertialConfig(), lambda t: np.broadcast_to(LEADER, (len(t), 3)).copy(), clock,
        seed=0, span_s=(0.0, 100.0), frame_s=0.1,
        velocity=lambda t: np.zeros((len(t), 3)),
    )  # fmt: skip
    return FlightSoftware(ins, method=method, **kw)  # type: ignore[arg-type]


def _frame(
    frame: int,
    bias_m: float,
    noise: np.ndarray | None = None,
    rate_mps: float = 0.0,
    sigma_m: float = 0.0,
) -> list[RangeMeasurement]:
    """Exact one-way measurements of a leader standing still, its clock ``bias_m`` ahead
    at the frame's start and drifting ``rate_mps``."""
    out = []
    for i, a in enumerate(MEMBERS):
        t_rx_s = frame * 0.1 + 0.02 * (i + 1)
        bias = bias_m + rate_mps * (t_rx_s - frame * 0.1)
        rho = float(np.linalg.norm(LEADER - a)) + bias + (0.0 if noise is None else noise[i])
        t_tx_ps = round((t_rx_s - rho / C_MPS) * PS_PER_S)
        out.append(RangeMeasurement(i + 2, frame, t_tx_ps, Instant.from_seconds(t_rx_s),
                                    tuple(float(v) for v in a), sigma_m))  # fmt: skip
    return out


def test_exact_ranges_give_the_leader_and_its_bias() -> None:
    fsw = _software()
    out = fsw.solve(0, _frame(0, 123.0))
    assert out.fix is not None and bool(out.fix.ok)
    # exact but for the picosecond stamps (0.3 mm) times the geometry's DOP
    assert np.linalg.norm(out.fix.position - LEADER) < 1e-2
    assert float(out.fix.bias) == pytest.approx(123.0, abs=1e-2)
    assert int(out.fix.members_used) == len(MEMBERS)


def test_two_fixes_give_no_bias_rate_three_exact_ones_do() -> None:
    """A slope through two fixes has no standard error: it is not used (it spoiled every
    later frame of a noisy wls_baro run). Three exact fixes on a line: it is."""
    fsw = _software()
    for f in range(2):
        fsw.solve(f, _frame(f, 100.0 + 30.0 * f, rate_mps=300.0))  # a 1 ppm clock
    assert fsw._bias_rate() == 0.0
    fsw.solve(2, _frame(2, 160.0, rate_mps=300.0))
    assert fsw._bias_rate() == pytest.approx(300.0, rel=1e-3)


def test_a_slope_of_noise_is_not_significant() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    rng = np.random.default_rng(1)
    c0, c1, se = line_fit(t, 5.0 + 20.0 * rng.standard_normal(5))
    assert abs(c1) < 3.0 * se
    c0, c1, se = line_fit(t, 5.0 + 300.0 * t)
    assert c0 == pytest.approx(5.0)
    assert c1 == pytest.approx(300.0) and se == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(line_fit(t[:2], t[:2])[2])


def test_an_unusable_fix_after_a_rate_restarts_the_line() -> None:
    fsw = _software()
    for f in range(3):
        fsw.solve(f, _frame(f, 100.0 + 30.0 * f, rate_mps=300.0))
    assert fsw._bias_rate() != 0.0 and len(fsw._history) == 3
    fsw._forget_rate()
    assert len(fsw._history) == 1 and fsw._bias_rate() == 0.0


def test_excluded_fixes_count_only_the_members_used() -> None:
    """wls_baro with one member's range 300 m off: excluded, and members_used says so
    (it said members_heard: 249 of 249 EXCLUDED fixes of a meaconer run)."""
    fsw = _software("wls_baro", baro=lambda f, t: _height(), baro_sigma_m=1.0)
    noise = np.zeros(len(MEMBERS))
    noise[2] = 30.0
    out = fsw.solve(0, _frame(0, 50.0, noise, sigma_m=1.0))
    assert out.fix is not None and int(out.fix.status) & FixStatus.EXCLUDED
    assert int(out.fix.members_used) == len(MEMBERS) - 1
    assert np.linalg.norm(out.fix.position - LEADER) < 1.0


def _height() -> float:
    from emulator.truth.geodesy import ecef2geodetic

    return float(ecef2geodetic(LEADER)[2])


def test_the_estimator_gets_the_frame_at_one_epoch() -> None:
    """The FrameInput the estimator sees: one-way pseudo-ranges at the epoch, NaN two-way,
    sensors it did not declare left out, the previous fix as prior."""
    seen = []
    fsw = _software()
    real = fsw.estimator.fix

    def spy(frame):  # type: ignore[no-untyped-def]
        seen.append(frame)
        return real(frame)

    fsw.estimator.fix = spy  # type: ignore[method-assign]
    fsw.solve(0, _frame(0, 10.0))
    fsw.solve(1, _frame(1, 10.0))
    first, second = seen
    assert first.mode is RangingMode.ONE_WAY and first.prior_ecef_m is None
    assert np.isnan(first.ranges[0].two_way_m) and np.isnan(first.at_epoch.baro_height_m)
    assert first.at_epoch.velocity_ecef_mps is None
    assert first.epoch_s == pytest.approx(0.06)  # the mean of the five receptions
    assert np.linalg.norm(np.array(second.prior_ecef_m) - LEADER) < 1e-2


def test_a_member_start_height_is_flown_or_refused(tmp_path: Path) -> None:
    """A [[members]] start point 70 m above the leader flew at the leader's height;
    now it is refused, naming offset_m (which flies it)."""
    sc = load_scenario()
    m = sc.members[0]
    up = np.array(m.start_ecef_km) * (1.0 + 0.070 / np.linalg.norm(m.start_ecef_km))
    raised = dataclasses.replace(m, start_ecef_km=tuple(float(v) for v in up))
    with pytest.raises(ConfigError, match=r"starts \+69\.\d m from the leader's height.*offset_m"):
        dataclasses.replace(sc, members=(raised, *sc.members[1:]))
    flown = dataclasses.replace(raised, offset_m=(-300.0, 0.0, 70.0))
    dataclasses.replace(sc, members=(flown, *sc.members[1:]))  # accepted


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 11))
def test_flown_wls_baro_keeps_its_fixes_on_the_paper_formation(seed: int) -> None:
    """One-way wls_baro, baro 1 m, k = 0.5 white, 10 s: availability 0.89, 0.02, 0.02,
    0.85, 0.06, 0.87 for seeds 1-6 before (a two-fix bias rate, never recovered)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.toml"
        path.write_text(
            f'extends = "{DEFAULT_SCENARIO}"\nname = "wb"\n[navigation]\nk = 0.5\n'
            'model = "white"\n[fix]\nmethod = "wls_baro"\n[sensors.baro]\nsigma_m = 1.0\n'
        )
        opts = SimulateOptions(scenario=path, seed=seed, duration_s=10.0, run_dir=Path(tmp) / "r")
        summary = simulate(opts, plots=False)
        store = FixStore(Path(tmp) / "r" / "metrics.sqlite")
        rows = store.all()
        store.close()
    assert summary["availability"] >= 0.85
    excluded = [r for r in rows if r.status & FixStatus.EXCLUDED]
    assert all(r.members_used == r.members_heard - 1 for r in excluded)


@pytest.mark.slow
def test_a_singular_vee_is_degenerate_with_its_planned_bound(tmp_path: Path) -> None:
    """A flat vee of 8, one-way + baro: the planned geometry is singular (along-track and
    clock bias one unknown); each fix said sigma_h 11-665 m and status 0. Now every
    usable-looking fix is DEGENERATE and reports the planned geometry's bound."""
    path = tmp_path / "vee8.toml"
    path.write_text(
        f'extends = "{DEFAULT_SCENARIO.with_name("formation-vee.toml")}"\nname = "vee8"\n'
        "[formation]\nmembers = 8\nheight_stagger_m = 0.0\n[navigation]\nk = 0.5\n"
        'model = "white"\n[fix]\nmethod = "wls_baro"\n'
    )
    summary = simulate(SimulateOptions(scenario=path, duration_s=3.0, run_dir=tmp_path / "r"),
                       plots=False)  # fmt: skip
    store = FixStore(tmp_path / "r" / "metrics.sqlite")
    rows = store.all()
    store.close()
    assert summary["fixes"] == 0
    degenerate = [r for r in rows if r.status & FixStatus.DEGENERATE]
    assert len(degenerate) >= 0.9 * len(rows)
    assert all(not r.sigma_h_m < 1000.0 for r in degenerate)  # km and more, or inf


@pytest.mark.slow
def test_the_paper_formation_is_not_degenerate(tmp_path: Path) -> None:
    """The check leaves a weak but regular geometry alone: one-way + baro on Table 1."""
    path = tmp_path / "wb.toml"
    path.write_text(
        f'extends = "{DEFAULT_SCENARIO}"\nname = "wb"\n[navigation]\nk = 0.5\n'
        'model = "white"\n[fix]\nmethod = "wls_baro"\n'
    )
    simulate(SimulateOptions(scenario=path, duration_s=3.0, run_dir=tmp_path / "r"), plots=False)
    store = FixStore(tmp_path / "r" / "metrics.sqlite")
    assert not any(r.status & FixStatus.DEGENERATE for r in store.all())
    store.close()
