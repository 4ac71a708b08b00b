"""The port layout of a run: one base port B moves every UDP port.

UAV sysid N listens on B + N, the ground on B + 300 and the lockstep clock
(in the ground's process) on B + 301; the default base is 14600 (UAVs
14601..14855 for sysids 1..255, ground 14900, clock 14901), clear of a GCS's
usual 14550. Every sysid MAVLink allows has its port, so formations of any
size fit the layout.

Several runs on one host, like SITL's ``-I``/``--instance``: instance I moves
the base by 1000 I and the ground's default GCS output to 14550 + I, so
instances 0..49 never share a port (each takes B+1..B+301; the GCS outputs
stay below 14600).

| instance | UAV N | ground | clock | default GCS output |
|---|---|---|---|---|
| 0 | 14600 + N | 14900 | 14901 | 127.0.0.1:14550 |
| 1 | 15600 + N | 15900 | 15901 | 127.0.0.1:14551 |
| I | 14600 + 1000 I + N | 14900 + 1000 I | 14901 + 1000 I | 127.0.0.1:14550 + I |
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    "DEFAULT_BASE_PORT",
    "DEFAULT_GCS",
    "MAX_INSTANCE",
    "Address",
    "Peers",
    "check_instance",
    "clock_port",
    "default_gcs",
    "ground_port",
    "instance_base_port",
    "uav_port",
    "validate_base_port",
]

DEFAULT_BASE_PORT = 14600
UAV_STRIDE = 1
GROUND_OFFSET = 300
CLOCK_OFFSET = 301
MAX_SYSID = 255
MAX_PORT = 65535
#: instance I moves the base port by this much
INSTANCE_STRIDE = 1000
#: the highest instance: 50 runs side by side, GCS outputs 14550..14599
MAX_INSTANCE = 49
#: MAVLink's customary GCS port, instance 0's default output
GCS_PORT = 14550


def check_instance(instance: int) -> int:
    """``instance``, or ValueError naming the flag unless it is 0..MAX_INSTANCE."""
    if not 0 <= instance <= MAX_INSTANCE:
        raise ValueError(f"--instance {instance}: expected 0..{MAX_INSTANCE}")
    return instance


def instance_base_port(base_port: int, instance: int) -> int:
    """The base port of ``instance`` given instance 0's."""
    return base_port + INSTANCE_STRIDE * check_instance(instance)


def uav_port(base_port: int, sysid: int) -> int:
    """The UDP port of UAV ``sysid``."""
    return base_port + UAV_STRIDE * sysid


def ground_port(base_port: int) -> int:
    """The UDP port of the ground monitor."""
    return base_port + GROUND_OFFSET


def clock_port(base_port: int) -> int:
    """The UDP port of the lockstep clock (the ground's process)."""
    return base_port + CLOCK_OFFSET


def validate_base_port(base_port: int, sysids: tuple[int, ...]) -> None:
    """Raise ValueError unless every port of the layout is a valid UDP port."""
    top = max(uav_port(base_port, max(sysids, default=0)), clock_port(base_port))
    if base_port < 1 or top > MAX_PORT:
        raise ValueError(
            f"--base-port {base_port}: the port layout needs ports {base_port}..{top}, "
            f"expected them within 1..{MAX_PORT}"
        )


#: A UDP address: an IP literal (or, before resolution, a host name) and a port.
Address = tuple[str, int]

LOOPBACK = "127.0.0.1"
#: Where a GCS listens by default (MAVLink's customary port).
DEFAULT_GCS: Address = (LOOPBACK, GCS_PORT)


def default_gcs(instance: int = 0) -> Address:
    """The ground's GCS output when none is given: 127.0.0.1:14550 + instance."""
    return LOOPBACK, GCS_PORT + check_instance(instance)


@dataclass(frozen=True)
class Peers:
    """The resolved addresses a node sends to: every UAV by sysid, the ground, the GCS
    outputs (the ground forwards the UAVs' MAVLink to each, like SITL's ``--out``)."""

    uavs: Mapping[int, Address]
    ground: Address
    outputs: tuple[Address, ...] = (DEFAULT_GCS,)
    #: the lockstep clock (a run paced by the wall clock has no use for it)
    clock: Address | None = None

    def __post_init__(self) -> None:
        if not self.outputs:
            raise ValueError("expected at least one GCS output")

    @property
    def gcs(self) -> Address:
        """The first GCS output."""
        return self.outputs[0]

    def uav(self, sysid: int) -> Address:
        try:
            return self.uavs[sysid]
        except KeyError:
            raise ValueError(f"no address for sysid {sysid} (known: {sorted(self.uavs)})") from None

    @classmethod
    def layout(
        cls,
        sysids: Sequence[int],
        base_port: int = DEFAULT_BASE_PORT,
        *,
        uav_host: str = LOOPBACK,
        ground_host: str = LOOPBACK,
        gcs: Sequence[Address] = (DEFAULT_GCS,),
    ) -> Peers:
        """The port layout's addresses; ``uav_host`` may hold ``{sysid}`` (compose)."""
        uavs = {s: (uav_host.format(sysid=s), uav_port(base_port, s)) for s in sysids}
        clock = (ground_host, clock_port(base_port))
        return cls(uavs, (ground_host, ground_port(base_port)), tuple(gcs), clock)
