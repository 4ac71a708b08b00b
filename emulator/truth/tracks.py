"""Truth tracks out: CSV rows, and local east/north coordinates for plots."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

from emulator.truth.geodesy import ecef2local_en
from emulator.truth.trajectory import FlightTruth

__all__ = ["CSV_HEADER", "local_en", "write_csv"]

log = logging.getLogger(__name__)

CSV_HEADER = ("t_s", "uav", "x_m", "y_m", "z_m", "lat_deg", "lon_deg", "alt_m", "segment")


def write_csv(truth: FlightTruth, path: str | Path) -> int:
    """Write one row per time and UAV; returns the number of rows."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    rows = 0
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_HEADER)
        for k, t in enumerate(truth.t_s):
            for i, sysid in enumerate(truth.sysids):
                x, y, z = truth.position[k, i]
                lat, lon, alt = truth.geodetic[k, i]
                w.writerow(
                    [
                        f"{t:.3f}",
                        sysid,
                        f"{x:.4f}",
                        f"{y:.4f}",
                        f"{z:.4f}",
                        f"{lat:.9f}",
                        f"{lon:.9f}",
                        f"{alt:.4f}",
                        int(truth.segment[k]),
                    ]
                )
                rows += 1
    log.info("wrote %d rows to %s", rows, p)
    return rows


def local_en(truth: FlightTruth) -> np.ndarray:
    """East and north (T, n, 2) km from the leader's start point."""
    lat0, lon0, h0 = truth.geodetic[0, 0]
    return np.asarray(ecef2local_en(truth.position, lat0, lon0, h0) / 1e3)
