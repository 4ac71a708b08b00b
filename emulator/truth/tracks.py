"""Truth tracks: a UAV's states tabulated for fast lookup (:class:`HermiteTrack`), CSV rows
out, and local east/north coordinates for plots."""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import ecef2local_en
from emulator.truth.trajectory import FlightTruth, FormationFlight

__all__ = ["CSV_HEADER", "HermiteTrack", "local_en", "write_csv"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: A time's fraction past its node, and that node's and the next's positions and velocities.
_Nodes = tuple[float, list[float], list[float], list[float], list[float]]

#: Up to this many times a track is read in Python floats (the leader asks for one to
#: six at a time); more go through numpy.
FEW = 8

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


class HermiteTrack:
    """One UAV's truth tabulated once and interpolated (cubic Hermite on p and v).

    For a process that asks for its own position thousands of times a second
    (the leader's radio and inertial sensor). With nodes 10 ms apart the
    interpolation error is about h^4 |d4p/dt4| / 384, below 1e-9 m on this
    flight (tests/test_trajectory.py measures it).
    """

    def __init__(self, t0_s: float, step_s: float, position: F64, velocity: F64) -> None:
        self.t0 = t0_s
        self.step = step_s
        self.p = position
        self.v = velocity

    @classmethod
    def leader(
        cls, flight: FormationFlight, t0_s: float, t1_s: float, step_s: float = 0.01
    ) -> HermiteTrack:
        n = math.ceil((t1_s - t0_s) / step_s) + 1
        t = np.asarray(t0_s + step_s * np.arange(n), dtype=np.float64)
        p, v = flight.leader_state(t)
        return cls(t0_s, step_s, p, v)

    @classmethod
    def uav(
        cls, flight: FormationFlight, index: int, t0_s: float, t1_s: float, step_s: float = 0.05
    ) -> HermiteTrack:
        """The track of the UAV at ``index`` (0 the leader) over [t0, t1]."""
        n = math.ceil((t1_s - t0_s) / step_s) + 1
        t = np.asarray(t0_s + step_s * np.arange(n), dtype=np.float64)
        st = flight.states(np.clip(t, 0.0, flight.duration_s))
        return cls(t0_s, step_s, st.position[:, index], st.velocity[:, index])

    def _locate(self, t_s: F64) -> tuple[NDArray[np.int64], F64]:
        u = (np.atleast_1d(np.asarray(t_s, dtype=float)) - self.t0) / self.step
        i = np.clip(np.floor(u).astype(np.int64), 0, len(self.p) - 2)
        return i, u - i

    def _few(self, t_s: F64) -> list[_Nodes] | None:
        """At most :data:`FEW` finite times in a vector (or one): for each, the fraction
        past its node (the same arithmetic as :meth:`_locate`) and the positions and
        velocities at that node and the next, as Python numbers; None for anything else."""
        t = np.asarray(t_s, dtype=float)
        if t.size > FEW or t.ndim > 1 or (t.ndim == 1 and t.size == 0):
            return None
        last = len(self.p) - 2
        p, v = self.p, self.v
        out: list[_Nodes] = []
        for x in t.reshape(-1).tolist():
            u = (x - self.t0) / self.step
            if not math.isfinite(u):
                return None
            k = min(max(math.floor(u), 0), last)
            out.append((u - k, p[k].tolist(), p[k + 1].tolist(), v[k].tolist(), v[k + 1].tolist()))
        return out

    def position(self, t_s: F64) -> F64:
        """Position (T, 3) ECEF m at times ``t_s`` inside the table."""
        few = self._few(t_s)
        if few is None:
            return self._position_stack(t_s)
        # a few times (most calls): each step as numpy's, per component
        h, rows = self.step, []
        for y, p0, p1, v0, v1 in few:
            y2, y3 = y * y, y * y * y
            g10, g01, g11 = y3 - 2 * y2 + y, -2 * y3 + 3 * y2, y3 - y2
            rows.append(
                [
                    p0[c] + (g01 * (p1[c] - p0[c]) + h * (g10 * v0[c] + g11 * v1[c]))
                    for c in range(3)
                ]
            )
        return np.array(rows)

    def _position_stack(self, t_s: F64) -> F64:
        """:meth:`position` in numpy, for any number of times."""
        i, x = self._locate(t_s)
        x = x[:, None]
        x2, x3 = x * x, x * x * x
        h10, h01, h11 = x3 - 2 * x2 + x, -2 * x3 + 3 * x2, x3 - x2
        h = self.step
        p, v = self.p, self.v
        # h00 + h01 = 1: interpolate the small step from node i, not the ECEF sum
        step = h01 * (p[i + 1] - p[i]) + h * (h10 * v[i] + h11 * v[i + 1])
        return np.asarray(p[i] + step)

    def velocity(self, t_s: F64) -> F64:
        """Velocity (T, 3) ECEF m/s, the derivative of :meth:`position`."""
        few = self._few(t_s)
        if few is None:
            return self._velocity_stack(t_s)
        h, rows = self.step, []
        for y, p0, p1, v0, v1 in few:
            y2 = y * y
            e00, e10 = 6 * y2 - 6 * y, 3 * y2 - 4 * y + 1
            e01, e11 = -6 * y2 + 6 * y, 3 * y2 - 2 * y
            rows.append(
                [(e00 * p0[c] + e01 * p1[c]) / h + e10 * v0[c] + e11 * v1[c] for c in range(3)]
            )
        return np.array(rows)

    def _velocity_stack(self, t_s: F64) -> F64:
        """:meth:`velocity` in numpy, for any number of times."""
        i, x = self._locate(t_s)
        x = x[:, None]
        x2 = x * x
        d00, d10 = 6 * x2 - 6 * x, 3 * x2 - 4 * x + 1
        d01, d11 = -6 * x2 + 6 * x, 3 * x2 - 2 * x
        p, v = self.p, self.v
        return np.asarray((d00 * p[i] + d01 * p[i + 1]) / self.step + d10 * v[i] + d11 * v[i + 1])
