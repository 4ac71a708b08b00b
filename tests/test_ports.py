"""protocol/ports.py: the port layout of a run, its instances, and its errors."""

from __future__ import annotations

import pytest

from protocol.ports import (
    DEFAULT_BASE_PORT,
    Peers,
    check_instance,
    clock_port,
    default_gcs,
    ground_port,
    instance_base_port,
    uav_port,
    validate_base_port,
)


def test_the_plan_of_instance_zero() -> None:
    assert uav_port(DEFAULT_BASE_PORT, 3) == 14603 and ground_port(DEFAULT_BASE_PORT) == 14900
    assert clock_port(DEFAULT_BASE_PORT) == 14901 and default_gcs() == ("127.0.0.1", 14550)
    peers = Peers.layout((1, 2, 3, 4, 5))
    assert peers.uav(5) == ("127.0.0.1", 14605) and peers.ground == ("127.0.0.1", 14900)
    assert peers.gcs == ("127.0.0.1", 14550)
    with pytest.raises(ValueError, match=r"no address for sysid 9 \(known: \[1, 2, 3, 4, 5\]\)"):
        peers.uav(9)


def test_instances_move_every_port() -> None:
    assert instance_base_port(DEFAULT_BASE_PORT, 2) == 16600 and default_gcs(2)[1] == 14552
    with pytest.raises(ValueError, match=r"--instance 50: expected 0\.\.49"):
        check_instance(50)


def test_a_base_port_whose_plan_leaves_udp_is_refused() -> None:
    validate_base_port(DEFAULT_BASE_PORT, (1, 2, 3, 4, 5))
    with pytest.raises(
        ValueError, match=r"--base-port 65400: the port layout needs ports 65400..65701"
    ):
        validate_base_port(65400, (1, 2, 3, 4, 5))
