"""The port plan of a run: one base port B moves every UDP port.

UAV sysid N listens on B + 10 N, the ground on B + 100; the default base is
14600 (UAVs 14610..14650, ground 14700), clear of a GCS's usual 14550.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    "DEFAULT_BASE_PORT",
    "DEFAULT_GCS",
    "Address",
    "Peers",
    "ground_port",
    "uav_port",
    "validate_base_port",
]

DEFAULT_BASE_PORT = 14600
UAV_STRIDE = 10
GROUND_OFFSET = 100
MAX_SYSID = 255
MAX_PORT = 65535


def uav_port(base_port: int, sysid: int) -> int:
    """The UDP port of UAV ``sysid``."""
    return base_port + UAV_STRIDE * sysid


def ground_port(base_port: int) -> int:
    """The UDP port of the ground monitor."""
    return base_port + GROUND_OFFSET


def validate_base_port(base_port: int, sysids: tuple[int, ...]) -> None:
    """Raise ValueError unless every port of the plan is a valid UDP port."""
    top = max(uav_port(base_port, max(sysids, default=0)), ground_port(base_port))
    if base_port < 1 or top > MAX_PORT:
        raise ValueError(
            f"--base-port {base_port}: the plan needs ports {base_port}..{top}, "
            f"expected them within 1..{MAX_PORT}"
        )


#: A UDP address: an IP literal (or, before resolution, a host name) and a port.
Address = tuple[str, int]

#: Where a GCS listens by default (MAVLink's customary port).
DEFAULT_GCS: Address = ("127.0.0.1", 14550)
LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class Peers:
    """The resolved addresses a node sends to: every UAV by sysid, the ground, the GCS."""

    uavs: Mapping[int, Address]
    ground: Address
    gcs: Address = DEFAULT_GCS

    def uav(self, sysid: int) -> Address:
        try:
            return self.uavs[sysid]
        except KeyError:
            raise ValueError(f"no address for sysid {sysid} (known: {sorted(self.uavs)})") from None

    @classmethod
    def plan(
        cls,
        sysids: Sequence[int],
        base_port: int = DEFAULT_BASE_PORT,
        *,
        uav_host: str = LOOPBACK,
        ground_host: str = LOOPBACK,
        gcs: Address = DEFAULT_GCS,
    ) -> Peers:
        """The port plan's addresses; ``uav_host`` may hold ``{sysid}`` (compose)."""
        uavs = {s: (uav_host.format(sysid=s), uav_port(base_port, s)) for s in sysids}
        return cls(uavs, (ground_host, ground_port(base_port)), gcs)
