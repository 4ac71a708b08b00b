"""Formations of N members from a pattern: the scenario's ``[formation]`` table.

Instead of listing ``[[members]]`` one by one (the paper's Table 1), a
scenario may ask for N members in a pattern around its leader::

    [formation]
    pattern = "vee"          # "vee", "line_abreast", "trail" or "leader_centred"
    members = 16             # 4..254
    spacing_m = 300.0        # between neighbours, and the nearest from the leader
    height_stagger_m = 10.0  # members alternately this much above and below the leader
    first_sysid = 2          # the members' sysids: first_sysid, first_sysid + 1, ...

Member k (0-based) sits at (along-track, right-track, up) from the leader, in
metres, held through the whole flight (the formation turns with its leader):

- ``vee``: rank i = k // 2 + 1 on the left arm (k even) or the right (k odd),
  i * spacing behind and i * spacing to the side at 45 degrees: a distance
  i * spacing from the leader along the arm, the leader at the apex.
- ``line_abreast``: rank i on the left or the right, i * spacing to the side.
- ``trail``: k + 1 spacings straight behind. Every member on one line through
  the leader: the pseudo-ranges cannot tell the leader's cross-track position
  or height (the height stagger only just breaks the line); it is here to show
  that, not to be flown for a fix.
- ``leader_centred``: a ring around the leader, member k at angle 2 pi k / N
  from straight ahead, radius max(spacing, N spacing / 2 pi) so that
  neighbours on the ring are at least a spacing apart.

Up: member k is ``+height_stagger_m`` for even k and ``-height_stagger_m``
for odd k (0 keeps every member at the leader's height, as the paper's are).

The TDMA frame takes N + 1 slots: unless the scenario gives ``[tdma] slot_ms``,
a slot is ``frame_ms / (N + 1)`` (and the guard, unless given, at most half a
slot), so 50 members at 10 Hz get 1.96 ms slots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from emulator.truth.config import ConfigError, build
from emulator.truth.elementary import atan2_f, sincos, sincos_f
from emulator.truth.geodesy import ecef2geodetic_rad, enu_basis
from emulator.truth.portable import dot

__all__ = ["PATTERNS", "FormationConfig", "expand", "offsets"]

PATTERNS = ("vee", "line_abreast", "trail", "leader_centred")
Pattern = Literal["vee", "line_abreast", "trail", "leader_centred"]
#: fewer cannot fix (position and bias); more than the sysids MAVLink has
MIN_GENERATED, MAX_GENERATED = 4, 254
PS_PER_MS = 1e9
#: the guard takes at most this share of a generated slot
GUARD_SHARE = 0.5


@dataclass(frozen=True)
class FormationConfig:
    """N members in a pattern around the leader (module docstring)."""

    #: the members' places around the leader (docs/FORMATIONS.md); it replaces [[members]]
    pattern: Pattern = "vee"
    #: how many members
    members: int = 4
    #: distance between neighbours
    spacing_m: float = 300.0
    #: heights alternate by +- this around the leader's
    height_stagger_m: float = 0.0
    #: the first member's sysid; the others follow
    first_sysid: int = 2

    def __post_init__(self) -> None:
        if not MIN_GENERATED <= self.members <= MAX_GENERATED:
            raise ConfigError(
                "",
                "members",
                f"expected {MIN_GENERATED}..{MAX_GENERATED} members, got {self.members}",
            )
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0.0):
            raise ConfigError("", "spacing_m", f"expected a distance > 0 m, got {self.spacing_m}")
        if not (math.isfinite(self.height_stagger_m) and self.height_stagger_m >= 0.0):
            raise ConfigError(
                "", "height_stagger_m", f"expected >= 0 m, got {self.height_stagger_m}"
            )
        last = self.first_sysid + self.members - 1
        if self.first_sysid < 1 or last > MAX_GENERATED + 1:
            raise ConfigError(
                "",
                "first_sysid",
                f"sysids {self.first_sysid}..{last} must lie within 1..255",
            )


def offsets(cfg: FormationConfig) -> np.ndarray:
    """(N, 3) along-track, right-track and up offsets of the members from the leader, m."""
    k = np.arange(cfg.members)
    s = cfg.spacing_m
    side = np.where(k % 2 == 0, -1.0, 1.0)  # left, right, left, ...
    rank = k // 2 + 1
    out = np.zeros((cfg.members, 3))
    if cfg.pattern == "vee":
        s45, c45 = sincos_f(math.pi / 4)
        out[:, 0] = -rank * s * c45
        out[:, 1] = side * rank * s * s45
    elif cfg.pattern == "line_abreast":
        out[:, 1] = side * rank * s
    elif cfg.pattern == "trail":
        out[:, 0] = -(k + 1) * s
    else:  # leader_centred
        radius = max(s, cfg.members * s / (2.0 * math.pi))
        angle = 2.0 * math.pi * k / cfg.members
        sa, ca = sincos(angle)
        out[:, 0] = radius * ca
        out[:, 1] = radius * sa
    out[:, 2] = np.where(k % 2 == 0, 1.0, -1.0) * cfg.height_stagger_m
    return out


def _start_points(leader: dict[str, object], rel: np.ndarray, where: str) -> np.ndarray:
    """ECEF start points (N, 3) km of members at ``rel`` from the leader's start, along
    the leader's initial heading (towards its end point)."""
    try:
        p0 = np.asarray(leader["start_ecef_km"], dtype=float) * 1e3
        p1 = np.asarray(leader["end_ecef_km"], dtype=float) * 1e3
    except (KeyError, TypeError, ValueError):
        raise ConfigError(
            where, "leader", "a [formation] needs the leader's start_ecef_km and end_ecef_km"
        ) from None
    phi, lam, _ = ecef2geodetic_rad(p0)
    east, north, up = (np.asarray(v) for v in enu_basis(np.asarray(phi), np.asarray(lam)))
    d = p1 - p0
    heading = atan2_f(float(dot(d, east)), float(dot(d, north)))
    sh, ch = sincos_f(heading)
    fwd = sh * east + ch * north
    right = ch * east - sh * north
    pts = p0 + rel[:, :1] * fwd + rel[:, 1:2] * right + rel[:, 2:3] * up
    return np.asarray(pts / 1e3)


def _table(value: object) -> dict[str, object]:
    return dict(value) if isinstance(value, dict) else {}


def expand(
    table: dict[str, object], source: str, own: dict[str, object] | None = None
) -> dict[str, object]:
    """The scenario table with its ``[formation]`` turned into ``members`` (and the
    TDMA slot sized for them unless given); a table without one, unchanged.

    ``own``: the scenario file's own table, before what it extends. A formation
    replaces the ``[[members]]`` of a file it extends (``extends = "paper.toml"``
    keeps the paper's leader and flight); both in one file is an error.
    """
    spec = table.get("formation")
    if spec is None:
        return table
    if "members" in (table if own is None else own):
        raise ConfigError(source, "formation", "give either [formation] or [[members]], not both")
    if not isinstance(spec, dict):
        raise ConfigError(source, "formation", f"expected a table, got {spec!r}")
    try:
        cfg = build(FormationConfig, spec, source=source)
    except ConfigError as exc:  # named as the scenario has it: formation.<key>
        raise ConfigError(source, f"formation.{exc.key}", exc.message) from None
    leader = table.get("leader")
    if not isinstance(leader, dict):
        raise ConfigError(source, "leader", "a [formation] needs a [leader] table")
    if cfg.first_sysid <= int(leader.get("sysid", 0)) < cfg.first_sysid + cfg.members:
        raise ConfigError(
            source,
            "formation.first_sysid",
            f"the members' sysids {cfg.first_sysid}..{cfg.first_sysid + cfg.members - 1} "
            f"include the leader's {leader.get('sysid')}",
        )
    rel = offsets(cfg)
    starts = _start_points(leader, rel, source)
    members = [
        {
            "sysid": cfg.first_sysid + k,
            "name": f"{cfg.pattern}-{k + 1}",
            "start_ecef_km": [float(v) for v in starts[k]],
            "offset_m": [float(v) for v in rel[k]],
        }
        for k in range(cfg.members)
    ]
    out = {**table, "members": members}
    # the slot sized for N + 1 unless this file gives one (an extended file's was for its own)
    tdma = _table(table.get("tdma"))
    given = _table((own if own is not None else table).get("tdma"))
    if "slot_ms" not in given:
        frame = float(tdma.get("frame_ms", 100.0))  # type: ignore[arg-type]
        # whole picoseconds, rounded down: N + 1 slots never overrun the frame
        slot = math.floor(frame * PS_PER_MS / (cfg.members + 1)) / PS_PER_MS
        tdma["slot_ms"] = slot
        if "guard_ms" not in given:
            guard = float(tdma.get("guard_ms", 1.0))  # type: ignore[arg-type]
            tdma["guard_ms"] = min(guard, GUARD_SHARE * slot)
    out["tdma"] = tdma
    return out
