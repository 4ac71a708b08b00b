"""The formation flight model against the paper's tables and against physics."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from emulator.cli import main
from emulator.plan.scenario import Scenario
from emulator.truth.trajectory import FormationFlight, paper_turn_height_swing

SPEED = 86.1
HEIGHT = 1850.0


@pytest.fixture(scope="module")
def truth(flight: FormationFlight):  # type: ignore[no-untyped-def]
    return flight.states(flight.times(10.0))


def test_shapes_and_segments(flight: FormationFlight, truth) -> None:  # type: ignore[no-untyped-def]
    n = len(truth.t_s)
    assert truth.position.shape == (n, 5, 3)
    assert truth.velocity.shape == (n, 5, 3)
    assert truth.geodetic.shape == (n, 5, 3)
    assert set(np.unique(truth.segment)) == {0, 1, 2, 3}
    # straight leg: the geodesic distance at 1850 m over 86.1 m/s
    assert flight.segment_bounds_s[1] == pytest.approx(82498.77 / SPEED, abs=0.01)
    assert 1100.0 < flight.duration_s < 1150.0


def test_leader_speed_is_exact(truth) -> None:  # type: ignore[no-untyped-def]
    speed = np.linalg.norm(truth.velocity[:, 0], axis=-1)
    assert np.max(np.abs(speed - SPEED)) < 1e-6


def test_leader_velocity_is_the_derivative_of_position(flight: FormationFlight) -> None:
    t = np.linspace(1.0, flight.duration_s - 1.0, 500)
    dt = 1e-3
    fd = (flight.states(t + dt).position - flight.states(t - dt).position) / (2 * dt)
    assert np.max(np.abs(fd[:, 0] - flight.states(t).velocity[:, 0])) < 1e-4


def test_height_is_constant_in_geodesic_mode(truth) -> None:  # type: ignore[no-untyped-def]
    assert np.max(np.abs(truth.geodetic[..., 2] - HEIGHT)) < 0.01


def test_continuity_at_every_boundary(flight: FormationFlight) -> None:
    # segment boundaries and the roll-in/roll-out joints inside each turn
    joints = [p.s0 / flight.speed for p in flight._pieces[1:]]
    assert len(joints) == 9
    eps = 1e-6
    for tb in joints:
        a, b = flight.states([tb - eps]), flight.states([tb + eps])
        predicted = a.position + a.velocity * 2 * eps
        assert np.max(np.linalg.norm(b.position - predicted, axis=-1)) < 1e-3, tb
        assert np.max(np.linalg.norm(b.velocity - a.velocity, axis=-1)) < 1e-3, tb


def test_heading_change_of_each_turn(flight: FormationFlight) -> None:
    bounds = flight.segment_bounds_s
    v = flight.states(bounds).velocity[:, 0]
    lat, lon = flight.states(bounds).geodetic[:, 0, 0], flight.states(bounds).geodetic[:, 0, 1]
    e, n, _ = pymap3d.ecef2enuv(v[:, 0], v[:, 1], v[:, 2], lat, lon)
    heading = np.degrees(np.arctan2(e, n))
    turns = np.diff(heading[1:])
    # left 90, right 90, left 90 in the local horizontal (geodesic curvature adds ~0.01 deg)
    assert turns == pytest.approx([-90.0, 90.0, -90.0], abs=0.05)


def test_end_of_straight_leg_against_table_2(paper: Scenario, flight: FormationFlight) -> None:
    end = flight.states([flight.segment_bounds_s[1]]).position[0]
    table_ecef = {u.name: np.asarray(u.end_ecef_km) * 1e3 for u in paper.uavs}
    table_ll = {
        u.name: np.asarray(pymap3d.geodetic2ecef(*u.end_latlon_deg, HEIGHT)) for u in paper.uavs
    }
    miss = {
        u.name: float(np.linalg.norm(end[i] - table_ecef[u.name])) for i, u in enumerate(paper.uavs)
    }
    miss_ll = {
        u.name: float(np.linalg.norm(end[i] - table_ll[u.name])) for i, u in enumerate(paper.uavs)
    }
    # The leader flies to T_VP (0.6 m is T_VP's own 1849.4 m height).
    assert miss["ZP_V"] < 1.0
    # The inner members keep Table 1's formation and land within 5 m of Table 2.
    assert miss["ZP_1"] < 5.0 and miss["ZP_3"] < 5.0
    # Table 2's outer members sit 22-24 m wider than Table 1's formation (README).
    assert 20.0 < miss["ZP_4"] < 30.0
    assert 20.0 < miss_ll["ZP_2"] < 30.0
    # T_2P's ECEF disagrees with its own latitude/longitude by 267 m: a typo.
    assert 250.0 < miss["ZP_2"] < 270.0
    assert np.linalg.norm(table_ecef["ZP_2"] - table_ll["ZP_2"]) == pytest.approx(267.5, abs=1.0)


def test_distances_inside_the_paper_constraints(truth) -> None:  # type: ignore[no-untyped-def]
    p = truth.position
    to_leader = np.linalg.norm(p[:, 1:] - p[:, :1], axis=-1)
    assert to_leader.max() <= 1000.0
    pair = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    i, j = np.triu_indices(5, 1)
    assert pair[:, i, j].min() >= 300.0
    # the formation is rigid: leader distances constant to a millimetre
    assert np.ptp(to_leader, axis=0).max() < 1e-3


def test_bank_angle_within_mq9_limit(flight: FormationFlight) -> None:
    t = np.linspace(flight.segment_bounds_s[1], flight.duration_s, 4000)
    v = flight.states(t).velocity
    a = np.gradient(v, t, axis=0)
    speed = np.linalg.norm(v, axis=-1)
    lateral = np.linalg.norm(np.cross(a, v / speed[..., None]), axis=-1)
    bank = np.degrees(np.arctan(lateral / 9.80665))
    assert bank.max() <= 30.0
    assert bank[:, 0].max() == pytest.approx(16.8, abs=0.2)


def test_out_of_range_time_is_an_error(flight: FormationFlight) -> None:
    with pytest.raises(ValueError, match="outside the flight"):
        flight.states([-1.0])
    with pytest.raises(ValueError, match="outside the flight"):
        flight.states([flight.duration_s + 1.0])


def test_ecef_chord_mode_sags(paper: Scenario) -> None:
    chord = dataclasses.replace(
        paper, flight=dataclasses.replace(paper.flight, straight="ecef_chord")
    )
    f = FormationFlight(chord)
    t = np.linspace(0.0, f.segment_bounds_s[1], 201)
    h = f.states(t).geodetic[:, 0, 2]
    assert HEIGHT - h.min() == pytest.approx(133.0, abs=1.0)
    speed = np.linalg.norm(f.states(t).velocity[:, 0], axis=-1)
    assert np.max(np.abs(speed - SPEED)) < 1e-6
    # it ends on T_VP exactly, as eq. (2) does at t = 1
    end = f.states([f.segment_bounds_s[1]]).position[0, 0]
    assert np.linalg.norm(end - np.asarray(paper.leader.end_ecef_km) * 1e3) < 1e-6


def test_paper_eq6_turn_does_not_keep_height(paper: Scenario) -> None:
    lo, hi = paper_turn_height_swing(np.asarray(paper.leader.end_ecef_km) * 1e3, 2500.0)
    # a 2.5 km circle in the ECEF x-y plane climbs and dives by kilometres
    assert hi - lo > 3000.0


def test_cli_trajectory_csv_and_plot(tmp_path: Path, flight: FormationFlight) -> None:
    out, png = tmp_path / "t.csv", tmp_path / "t.png"
    assert main(["trajectory", "--rate", "1", "--csv", str(out), "--plot", str(png)]) == 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "uav", "x_m", "y_m", "z_m", "lat_deg", "lon_deg", "alt_m", "segment"]
    n_epochs = int(flight.duration_s) + 1
    assert len(rows) == 1 + 5 * n_epochs
    first = rows[1]
    assert first[1] == "1"
    assert float(first[5]) == pytest.approx(48.62875, abs=1e-5)
    assert float(first[6]) == pytest.approx(19.61922, abs=1e-5)
    assert {r[8] for r in rows[1:]} == {"0", "1", "2", "3"}
    assert png.stat().st_size > 20_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_reports_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    assert main(["trajectory", "--scenario", str(bad), "--csv", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "flight" in err and "missing key" in err


def test_hermite_track_matches_the_model(flight: FormationFlight) -> None:
    from emulator.truth.tracks import HermiteTrack

    track = HermiteTrack.leader(flight, 0.0, flight.duration_s)
    t = np.random.default_rng(0).uniform(0.0, flight.duration_s, 50_000)
    p, v = flight.leader_state(t)
    # the leader's radio and inertial sensor read this table: nanometres off the model
    assert np.abs(track.position(t) - p).max() < 1e-8
    assert np.abs(track.velocity(t) - v).max() < 1e-5


def test_the_geodetic_table_reports_what_pymap3d_does(paper: Scenario) -> None:
    """GLOBAL_POSITION_INT's coordinates from the member's table: exact at a tabulated
    point, within 1 mm (its resolution) for navigation errors up to 100 m, exact beyond."""
    from emulator.truth.geodesy import GeodeticTrack, ecef2geodetic, ecef2nedv

    flight = FormationFlight(paper)
    st = flight.states(np.arange(0.0, 1125.0, 0.5))
    p, v = st.position[:, 2], st.velocity[:, 2]
    table = GeodeticTrack(p)
    rng = np.random.default_rng(5)
    lat_m = 111_200.0
    for i in rng.integers(0, len(p), 100):
        assert table.position(int(i)) == pytest.approx(ecef2geodetic(p[i]), abs=1e-12)
        for scale in (3.0, 25.0, 400.0):  # 400 m: beyond the first-order range
            off = rng.uniform(-1.0, 1.0, 3) * scale
            got, want = table.position(int(i), p[i] + off), ecef2geodetic(p[i] + off)
            assert abs(got[0] - want[0]) * lat_m < 1e-3 and abs(got[2] - want[2]) < 1e-3
            assert abs(got[1] - want[1]) * lat_m * np.cos(np.radians(want[0])) < 1e-3
        want_v = ecef2nedv(v[i], *ecef2geodetic(p[i])[:2])
        assert table.ned(int(i), v[i]) == pytest.approx(want_v, abs=1e-9)


def test_the_geodetic_table_in_floats_is_its_numpy_steps_bit_for_bit(paper: Scenario) -> None:
    """A row read in Python floats: the same bits as numpy's steps on the tabulated row
    (the offset, portable.matvec, the radii), for small and large offsets, NaN included."""
    from emulator.truth.elementary import sincos
    from emulator.truth.geodesy import (
        RAD_PER_DEG,
        GeodeticTrack,
        ecef2geodetic,
        ecef2geodetic_rad,
        enu_basis,
        radii_of_curvature,
    )
    from emulator.truth.portable import matvec

    flight = FormationFlight(paper)
    p = flight.states(np.arange(0.0, 1125.0, 2.5)).position[:, 3]
    table = GeodeticTrack(p)
    phi, lam, h = ecef2geodetic_rad(p)
    m, n = radii_of_curvature(phi)
    rot = np.stack(enu_basis(phi, lam), axis=-2)
    n_h_cos = (n + h) * sincos(phi)[1]
    rng = np.random.default_rng(9)

    def numpy_steps(i: int, q: np.ndarray) -> tuple[float, float, float]:
        offset = q - p[i]
        if not offset.any():
            return float(phi[i] / RAD_PER_DEG), float(lam[i] / RAD_PER_DEG), float(h[i])
        if not float(np.abs(offset).max()) <= 100.0:
            return ecef2geodetic(q)
        e, nn, u = matvec(rot[i], offset).tolist()
        return (
            float(phi[i] / RAD_PER_DEG + nn / (m + h)[i] / RAD_PER_DEG),
            float(lam[i] / RAD_PER_DEG + e / n_h_cos[i] / RAD_PER_DEG),
            float(h[i] + u),
        )

    for i in rng.integers(0, len(p), 200).tolist():
        for q in (p[i], p[i] + rng.normal(0, 3, 3), p[i] + rng.normal(0, 60, 3), p[i] + 500.0):
            assert np.array(table.position(i, q)).tobytes() == np.array(numpy_steps(i, q)).tobytes()
        v = rng.normal(0, 50, 3)
        e, nn, u = matvec(rot[i], v).tolist()
        assert np.array(table.ned(i, v)).tobytes() == np.array((nn, e, -u)).tobytes()
    with np.errstate(invalid="ignore"):  # a NaN offset: converted exactly, NaN out
        assert np.isnan(table.position(0, p[0] + np.array([np.nan, 0, 0]))).all()


def test_the_straight_leg_keeps_clairauts_constant(flight: FormationFlight) -> None:
    """On a geodesic of the constant-height surface, (N + h) cos(phi) sin(alpha) is constant."""
    from emulator.truth.geodesy import radii_of_curvature

    piece = flight._pieces[0]
    assert piece.sol is not None
    s = np.linspace(piece.s0, piece.s1, 997)
    phi, _, alpha = piece.sol(s)
    _, n = radii_of_curvature(phi)
    c = (n + HEIGHT) * np.cos(phi) * np.sin(alpha)
    assert np.ptp(c) / abs(c[0]) < 1e-12


def test_rk4_steps_and_hermite_output_are_converged() -> None:
    """A 1.3 km turn at the model's step against four times finer: ends and midpoints agree."""
    from emulator.truth.leader_path import RungeKuttaPath, _make_rhs, integrate

    y0 = [0.85, 0.33, 0.2]
    kappa, length, r_earth = 1.0 / 1300.0, 4000.0, 6.4e6
    coarse = integrate(HEIGHT, y0, 0.0, length, kappa, 0.0, dense=True)
    assert coarse.step == pytest.approx(13.0, rel=1e-3)  # 1/100 of the radius
    fine = RungeKuttaPath(_make_rhs(HEIGHT, kappa, 0.0, 0.0), 0.0, length, y0, coarse.step / 4.0)
    end_m = max(abs(a - b) for a, b in zip(coarse.end[:2], fine.end[:2], strict=True)) * r_earth
    assert end_m < 1e-6
    mid = np.arange(0.5, 300.0) * coarse.step
    between_m = np.abs(coarse(mid)[:2] - fine(mid)[:2]).max() * r_earth
    assert between_m < 1e-6


def test_a_track_at_a_few_times_is_its_value_in_numpy_bit_for_bit() -> None:
    """One to FEW times go through Python floats, more through numpy: the same bits,
    inside the table, at its ends and outside it (clamped to the end nodes)."""
    from emulator.truth.tracks import FEW, HermiteTrack

    rng = np.random.default_rng(7)
    track = HermiteTrack(3.0, 0.01, rng.normal(size=(100, 3)) * 6e6, rng.normal(size=(100, 3)))
    times = np.array([*rng.uniform(2.9, 4.1, 600), 3.0, 3.99, 4.0])
    for n in range(1, FEW + 1):
        for t in times.reshape(-1, 3)[:, :1].repeat(n, axis=1) + rng.uniform(0, 0.05, n):
            assert track.position(t).tobytes() == track._position_stack(t).tobytes()
            assert track.velocity(t).tobytes() == track._velocity_stack(t).tobytes()
            assert track.position(t).shape == (n, 3)
    for t in times:  # a scalar time: one row, as numpy gives it
        assert track.position(np.float64(t)).tobytes() == track._position_stack(t).tobytes()
    many = times[: FEW + 1]
    assert track.position(many).shape == (FEW + 1, 3)  # more than FEW: numpy itself
    with_nan = np.array([3.5, np.nan])  # not finite: numpy's answer, NaN and all
    with np.errstate(invalid="ignore"):  # the cast of NaN to a node index
        assert track.position(with_nan).tobytes() == track._position_stack(with_nan).tobytes()
