"""A run's tracks for other tools: GeoJSON (QGIS), KML (Google Earth), MCAP (Foxglove).

What is written, in every format: each UAV's true track, and the leader's
fix, split where frames have no fix (a gap is a gap, never a joining
segment). Positions are WGS 84 latitude and longitude (degrees) and height
above the ellipsoid (m). MCAP holds every frame as a message in time order:
``/uavN/truth`` and ``/leader/fix`` as Foxglove's ``foxglove.LocationFix``
(JSON; the fix's covariance from its sigmas, east/north/up), and
``/leader/error`` with the frame's error, its sigma, and the slots lost.
Message times are the run's wall-clock start plus sim time, in ns.

The rrd format (Rerun) is written by ground/outputs/rerun_view.py from the same scene.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import ecef2geodetic_deg
from ground.core.monitor import FixRow, lost_slots
from protocol.extras import require

__all__ = [
    "FORMATS",
    "ExportFormat",
    "Tracks",
    "tracks_of",
    "write_geojson",
    "write_kml",
    "write_mcap",
]

F64 = NDArray[np.float64]
#: What `tsitl export` writes.
ExportFormat = Literal["geojson", "kml", "mcap", "rrd"]
FORMATS: tuple[str, ...] = get_args(ExportFormat)
KML_NS = "http://www.opengis.net/kml/2.2"


@dataclass(frozen=True)
class Tracks:
    """A run's tracks in geodetic coordinates, one row per frame."""

    name: str
    sysids: tuple[int, ...]
    frame: NDArray[np.int64]
    t_s: F64
    #: every UAV's truth (T, n, 3): latitude deg, longitude deg, height m
    truth: F64
    #: the leader's fix (T, 3), NaN without a fix
    fix: F64
    rows: Sequence[FixRow]
    members: int
    #: the run's wall-clock start, Unix s (message times are this plus sim time)
    epoch_s: float

    def fix_runs(self) -> list[slice]:
        """The spans of consecutive frames with a fix."""
        ok = np.isfinite(self.fix[:, 0])
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
        return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def tracks_of(
    name: str,
    rows: Sequence[FixRow],
    truth_geodetic: F64,
    sysids: tuple[int, ...],
    members: int,
    epoch_s: float,
) -> Tracks:
    """The tracks of ``rows`` (the store's, in frame order) with every UAV's truth at
    their times (T, n, 3: latitude deg, longitude deg, height m; leader first)."""
    if not rows:
        raise ValueError(f"{name}: the run has no rows to export")
    if truth_geodetic.shape != (len(rows), len(sysids), 3):
        raise ValueError(
            f"truth_geodetic: expected shape {(len(rows), len(sysids), 3)}, "
            f"got {truth_geodetic.shape}"
        )
    t = np.array([r.t_s for r in rows])
    xyz = np.array([[r.x_m, r.y_m, r.z_m] for r in rows])
    ok = np.array([r.available for r in rows], dtype=bool)
    fix = np.full((len(rows), 3), np.nan)
    if ok.any():
        fix[ok] = ecef2geodetic_deg(xyz[ok])
    return Tracks(
        name,
        sysids,
        np.array([r.frame for r in rows], dtype=np.int64),
        t,
        truth_geodetic,
        fix,
        rows,
        members,
        epoch_s,
    )


def _lonlatalt(p: F64) -> list[list[float]]:
    """GeoJSON's and KML's order: longitude, latitude, height."""
    return [[float(q[1]), float(q[0]), float(q[2])] for q in p]


def write_geojson(tracks: Tracks, path: Path) -> Path:
    features: list[dict[str, Any]] = []
    for i, s in enumerate(tracks.sysids):
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": _lonlatalt(tracks.truth[:, i])},
                "properties": {"kind": "truth", "sysid": s, "leader": i == 0},
            }
        )
    runs = tracks.fix_runs()
    features.append(
        {
            "type": "Feature",
            "geometry": {
                "type": "MultiLineString",
                "coordinates": [_lonlatalt(tracks.fix[r]) for r in runs],
            },
            "properties": {
                "kind": "fix",
                "sysid": tracks.sysids[0],
                "frames": len(tracks.frame),
                "fixes": int(np.isfinite(tracks.fix[:, 0]).sum()),
            },
        }
    )
    doc = {"type": "FeatureCollection", "name": tracks.name, "features": features}
    path.write_text(json.dumps(doc))
    return path


def write_kml(tracks: Tracks, path: Path) -> Path:
    ET.register_namespace("", KML_NS)

    def sub(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
        el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}")
        if text is not None:
            el.text = text
        return el

    def line(parent: ET.Element, p: F64) -> None:
        ls = sub(parent, "LineString")
        sub(ls, "altitudeMode", "absolute")
        sub(ls, "coordinates", " ".join(f"{q[0]:.8f},{q[1]:.8f},{q[2]:.3f}" for q in _lonlatalt(p)))

    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = sub(root, "Document")
    sub(doc, "name", tracks.name)
    # KML colours are aabbggrr
    for sid, colour in (("leader", "ff2850e6"), ("member", "ffe67828"), ("fix", "ff3caa14")):
        style = sub(doc, "Style")
        style.set("id", sid)
        ls = sub(style, "LineStyle")
        sub(ls, "color", colour)
        sub(ls, "width", "2")
    folder = sub(doc, "Folder")
    sub(folder, "name", "truth")
    for i, s in enumerate(tracks.sysids):
        pm = sub(folder, "Placemark")
        sub(pm, "name", f"uav{s}" + (" (leader)" if i == 0 else ""))
        sub(pm, "styleUrl", "#leader" if i == 0 else "#member")
        line(pm, tracks.truth[:, i])
    pm = sub(doc, "Placemark")
    sub(pm, "name", f"uav{tracks.sysids[0]} fix")
    sub(pm, "styleUrl", "#fix")
    multi = sub(pm, "MultiGeometry")
    for r in tracks.fix_runs():
        line(multi, tracks.fix[r])
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _location_schema() -> bytes:
    number = {"type": "number"}
    return json.dumps(
        {
            "title": "foxglove.LocationFix",
            "type": "object",
            "properties": {
                "timestamp": {
                    "type": "object",
                    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                },
                "frame_id": {"type": "string"},
                "latitude": number,
                "longitude": number,
                "altitude": number,
                "position_covariance": {"type": "array", "items": number},
                "position_covariance_type": {"type": "integer"},
            },
        }
    ).encode()


def _error_schema() -> bytes:
    fields = ["t_s", "err_e_m", "err_n_m", "err_u_m", "sigma_h_m", "sigma_v_m"]
    props: dict[str, Any] = {f: {"type": ["number", "null"]} for f in fields}
    props |= {k: {"type": "integer"} for k in ("frame", "members_heard", "lost_slots")}
    props["available"] = {"type": "boolean"}
    return json.dumps(
        {"title": "telemetric.FixError", "type": "object", "properties": props}
    ).encode()


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def write_mcap(tracks: Tracks, path: Path) -> Path:
    Writer = require("mcap.writer", "view").Writer

    with path.open("wb") as out:
        w = Writer(out)
        w.start(profile="", library="telemetric-sitl")
        loc = w.register_schema("foxglove.LocationFix", "jsonschema", _location_schema())
        err = w.register_schema("telemetric.FixError", "jsonschema", _error_schema())
        truth_ch = [w.register_channel(f"/uav{s}/truth", "json", loc) for s in tracks.sysids]
        fix_ch = w.register_channel("/leader/fix", "json", loc)
        err_ch = w.register_channel("/leader/error", "json", err)
        for k, row in enumerate(tracks.rows):
            ns = round((tracks.epoch_s + float(tracks.t_s[k])) * 1e9)
            stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

            def put(ch: int, msg: dict[str, Any], seq: int = k, ns: int = ns) -> None:
                data = json.dumps(msg).encode()
                w.add_message(ch, log_time=ns, data=data, publish_time=ns, sequence=seq)

            for i, ch in enumerate(truth_ch):
                lat, lon, h = (float(v) for v in tracks.truth[k, i])
                put(ch, _fix_msg(stamp, f"uav{tracks.sysids[i]}", lat, lon, h, None))
            if row.available:
                lat, lon, h = (float(v) for v in tracks.fix[k])
                sh2 = row.sigma_h_m**2 / 2.0
                cov = [sh2, 0.0, 0.0, 0.0, sh2, 0.0, 0.0, 0.0, row.sigma_v_m**2]
                put(fix_ch, _fix_msg(stamp, "fix", lat, lon, h, cov))
            put(
                err_ch,
                {
                    "frame": row.frame,
                    "t_s": row.t_s,
                    "available": row.available,
                    "err_e_m": _finite(row.err_e_m),
                    "err_n_m": _finite(row.err_n_m),
                    "err_u_m": _finite(row.err_u_m),
                    "sigma_h_m": _finite(row.sigma_h_m),
                    "sigma_v_m": _finite(row.sigma_v_m),
                    "members_heard": row.members_heard,
                    "lost_slots": lost_slots(tracks.members, row.members_heard),
                },
            )
        w.finish()
    return path


def _fix_msg(
    stamp: dict[str, int], frame_id: str, lat: float, lon: float, h: float, cov: list[float] | None
) -> dict[str, Any]:
    known = cov is not None and all(math.isfinite(c) for c in cov)
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "latitude": lat,
        "longitude": lon,
        "altitude": h,
        # ROS's NavSatFix convention: 0 unknown, 2 diagonal known
        "position_covariance": cov if known and cov is not None else [0.0] * 9,
        "position_covariance_type": 2 if known else 0,
    }
