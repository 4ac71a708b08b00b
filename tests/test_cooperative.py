"""The cooperative study and its command: the GNSS jammer's reach, the methods by name,
`tsitl geometry --cooperative`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from emulator.cli import main
from emulator.devices.fault_plan import GnssJammer
from emulator.devices.gnss import GNSS_SIGNAL_DBM, denied, jamming_to_signal_db
from emulator.fix.registry import COOPERATIVE, MethodError, build_cooperative
from emulator.study import cooperative as coop
from emulator.study import cooperative_bounds as bounds
from emulator.truth.config import ConfigError
from protocol.units import C_MPS
from tests import coop_draws


def test_a_gnss_jammer_names_one_place_and_one_reach() -> None:
    with pytest.raises(ConfigError, match="position_ecef_km"):
        GnssJammer(radius_m=100.0)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1, radius_m=100.0, power_dbm=30.0)
    with pytest.raises(ConfigError, match="radius_m"):
        GnssJammer(carrier_sysid=1, radius_m=-1.0)


def test_the_link_budget_reach_is_friis_against_the_weakest_signal() -> None:
    # J/S = P - 20 log10(4 pi d f / c) - S: at 30 dBm and a 40 dB limit the reach solves it
    d = np.array([1000.0, 10_000.0])
    fspl = 20.0 * np.log10(4.0 * math.pi * d * 1575.42e6 / C_MPS)
    np.testing.assert_allclose(jamming_to_signal_db(30.0, d), 30.0 - fspl - GNSS_SIGNAL_DBM)
    reach = C_MPS / (4.0 * math.pi * 1575.42e6) * 10.0 ** ((30.0 - GNSS_SIGNAL_DBM - 40.0) / 20.0)
    f = GnssJammer(position_ecef_km=(0.0, 0.0, 0.0), power_dbm=30.0)
    p = np.array([[[reach * 0.99, 0.0, 0.0], [reach * 1.01, 0.0, 0.0]]])
    assert denied((f,), (1, 2), np.array([0.0]), p).tolist() == [[True, False]]


def test_denial_keeps_to_the_window_the_reach_and_the_sysids() -> None:
    f = GnssJammer(carrier_sysid=1, radius_m=500.0, sysids=(2, 3), start_s=10.0, end_s=20.0)
    p = np.zeros((3, 4, 3))
    p[:, 1, 0], p[:, 2, 0], p[:, 3, 0] = 400.0, 600.0, 100.0  # UAV 3 is out of reach
    out = denied((f,), (1, 2, 3, 4), np.array([5.0, 10.0, 20.0]), p)
    assert out.tolist() == [
        [False, False, False, False],
        [False, True, False, False],  # 1 carries it and is not named; 4 is not named
        [False, False, False, False],
    ]


@pytest.mark.slow
@pytest.mark.parametrize("method", list(COOPERATIVE))
def test_every_registered_method_is_exact_on_exact_data(method: str) -> None:
    d = coop_draws.exact()
    spec, _ = build_cooperative(method)
    track = coop.run(lambda: build_cooperative(method)[1], d, batched=spec.batched)
    assert float(np.abs(track.position - d.truth.position[None]).max()) <= 1e-6


def test_an_unknown_method_or_option_is_named() -> None:
    with pytest.raises(MethodError, match="coop_smoother, coop_ci"):
        build_cooperative("coop_magic")
    with pytest.raises(MethodError, match="window_seconds"):
        build_cooperative("coop_smoother", options={"window_seconds": 3.0})
    with pytest.raises(MethodError, match="expects a float"):
        build_cooperative("coop_smoother", options={"window_s": "long"})


@pytest.mark.slow
def test_the_bound_along_the_flight_is_the_motion_recursion(tmp_path: Path) -> None:
    """`tsitl geometry --cooperative`: the table, the JSON and the plot; the denied UAVs'
    snapshot bound above the anchors', the motion bound below every snapshot."""
    out = tmp_path / "bound.json"
    argv = ["geometry", "--cooperative", "--keep", "4,5", "--duration", "40", "--json",
            str(out), "--plot", str(tmp_path / "bound.png")]  # fmt: skip
    assert main(argv) == 0
    uavs = {u["sysid"]: u for u in json.loads(out.read_text())["uavs"]}
    assert uavs[4]["denied_share"] == 0 and uavs[1]["denied_share"] > 70
    for s in (1, 2, 3):
        assert uavs[s]["snapshot_h_median_m"] > uavs[4]["snapshot_h_median_m"]
        assert uavs[s]["motion_h_median_m"] < uavs[s]["snapshot_h_median_m"]
    assert (tmp_path / "bound.png").stat().st_size > 0


def test_geometry_names_a_uav_that_is_not_in_the_scenario(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["geometry", "--cooperative", "--keep", "4,9", "--duration", "5"]) != 0
    assert "--keep [9]: not UAVs of the scenario [1, 2, 3, 4, 5]" in capsys.readouterr().err


def _old_motion_bound(d: coop.Draw, setup: coop.CoopSetup) -> np.ndarray:
    """The motion bound as the study wrote it before the one Fisher builder: each UAV's
    (T, N, 3, 3), its information blocks made inline (the old figures)."""
    from emulator.truth.geodesy import enu_rotation

    pos = d.truth.position
    n_t, n = pos.shape[:2]
    pairs = coop.all_pairs(n)
    m, dt, dim = setup.motion, 1.0 / setup.rate_hz, 6 * n
    a = m.decay(dt)
    f, q = np.eye(dim), np.zeros((dim, dim))
    for i in range(n):
        for k in range(3):
            f[6 * i + k, 6 * i + 3 + k] = -dt
            f[6 * i + 3 + k, 6 * i + 3 + k] = a
            q[6 * i + k, 6 * i + k] = m.displacement_var(dt)
            q[6 * i + 3 + k, 6 * i + 3 + k] = m.bias_drive_var(dt)
    ups = enu_rotation(pos)[..., 2, :]
    out = np.empty((n_t, n, 3, 3))
    info = np.zeros((dim, dim))
    for i in range(n):
        k0 = 0.0 if d.denied[0, i] else 1.0 / setup.k_m**2
        info[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = np.eye(3) * (k0 if k0 else 1e-6)
        info[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = np.eye(3) / m.bias_sigma_mps**2
    cov = np.linalg.inv(info)
    for t in range(n_t):
        if t > 0:
            cov = f @ cov @ f.T + q
            info = np.linalg.inv(cov)
            for i in range(n):
                if not d.denied[t, i]:
                    info[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] += np.eye(3) / setup.k_m**2
        for i in range(n):
            u = ups[t, i]
            info[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] += np.outer(u, u) / setup.baro_sigma_m**2
        for qi, (i, j) in enumerate(pairs):
            dvec = pos[t, i] - pos[t, j]
            u = dvec / np.sqrt(dvec @ dvec)
            blk = np.outer(u, u) / d.range_sigma_m[t, qi] ** 2
            si, sj = slice(6 * i, 6 * i + 3), slice(6 * j, 6 * j + 3)
            info[si, si] += blk
            info[sj, sj] += blk
            info[si, sj] -= blk
            info[sj, si] -= blk
        cov = np.linalg.inv(info)
        cov = 0.5 * (cov + cov.T)
        for i in range(n):
            out[t, i] = cov[6 * i : 6 * i + 3, 6 * i : 6 * i + 3]
    return out


def test_the_motion_bound_keeps_its_old_figures_with_the_one_fisher_builder() -> None:
    setup = coop.CoopSetup(jammers=(coop_draws.jammed(start_s=1.0),), duration_s=3.0, seeds=1)
    d = coop.draw(coop_draws.paper_flight(), setup)
    new = bounds.motion_bound(d, setup).marginal
    np.testing.assert_allclose(new, _old_motion_bound(d, setup), rtol=1e-8, atol=1e-12)


def test_the_studys_draws_come_from_the_streams_table_and_keep_their_key() -> None:
    """devices/streams.py holds the study's stream now: the same key it always drew from."""
    from emulator.devices.streams import cooperative_study_rng

    got = cooperative_study_rng(7, 3).standard_normal(4)
    np.testing.assert_array_equal(got, np.random.default_rng([7, 0xC00B, 3]).standard_normal(4))
