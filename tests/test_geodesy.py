"""Geodesy written with the portable elementary functions, against pymap3d (the reference)."""

from __future__ import annotations

import math

import numpy as np
import pymap3d

from emulator.truth import geodesy as G  # noqa: N812 - short, as np

RNG = np.random.default_rng(1850)
LAT = np.concatenate([RNG.uniform(-89.99, 89.99, 20_000), [90.0, -90.0, 0.0, 48.6, 48.6]])
LON = np.concatenate([RNG.uniform(-180.0, 180.0, 20_000), [0.0, 10.0, 180.0, 19.15, -19.15]])
H = np.concatenate([RNG.uniform(-500.0, 30_000.0, 20_000), [0.0, 1850.0, -500.0, 1850.0, 0.0]])


def test_geodetic_to_ecef_is_pymap3ds() -> None:
    ours = G.geodetic2ecef_rad(np.radians(LAT), np.radians(LON), H)
    ref = np.stack(pymap3d.geodetic2ecef(LAT, LON, H), axis=-1)
    assert np.abs(ours - ref).max() < 1e-8  # m


def test_ecef_to_geodetic_round_trips_and_is_pymap3ds() -> None:
    p = G.geodetic2ecef_rad(np.radians(LAT), np.radians(LON), H)
    phi, lam, h = G.ecef2geodetic_rad(p)
    assert np.abs(phi - np.radians(LAT)).max() * G.WGS84_A_M < 1e-8  # m along the meridian
    assert np.abs(h - H).max() < 1e-8
    inner = np.abs(LAT) < 89.99  # at the poles the longitude is any
    dlam = np.angle(np.exp(1j * (lam - np.radians(LON))))[inner]
    assert np.abs(dlam).max() * G.WGS84_A_M < 1e-8
    lat2, _, h2 = pymap3d.ecef2geodetic(p[:, 0], p[:, 1], p[:, 2])
    assert np.abs(np.radians(lat2) - phi).max() * G.WGS84_A_M < 2e-8
    assert np.abs(h2 - h).max() < 1e-8


def test_one_point_is_the_arrays_to_the_bit() -> None:
    p = G.geodetic2ecef_rad(np.radians(LAT[:500]), np.radians(LON[:500]), H[:500])
    phi, lam, h = G.ecef2geodetic_rad(p)
    for q, a, b, c in zip(p, phi, lam, h, strict=True):
        assert G.ecef2geodetic(q) == (a / G.RAD_PER_DEG, b / G.RAD_PER_DEG, c)


def test_an_error_in_east_north_up_is_pymap3ds() -> None:
    at = G.geodetic2ecef_rad(np.radians(48.6), np.radians(19.15), 1850.0)
    for err in RNG.normal(size=(50, 3)) * 10.0:
        ours = G.ecef2enu_error(err, at)
        ref = pymap3d.ecef2enuv(*err, 48.6, 19.15)
        np.testing.assert_allclose(ours, ref, atol=1e-12)
    north, east, down = G.ecef2nedv([0.0, 0.0, 1.0], 90.0, 0.0)
    assert math.isclose(down, -1.0) and abs(north) < 1e-15 and abs(east) < 1e-15
