"""protocol/ranging.py: what each ranging mode asks of the leader and the members."""

from __future__ import annotations

import pytest

from protocol.ranging import RangingMode


def test_each_mode_says_what_each_role_does() -> None:
    one, two, both = RangingMode.ONE_WAY, RangingMode.TWO_WAY, RangingMode.BOTH
    assert [m.leader_beacons for m in (one, two, both)] == [False, True, True]
    assert [m.member_replies for m in (one, two, both)] == [False, True, True]
    assert [m.measures_bias for m in (one, two, both)] == [True, False, True]
    assert [m.min_ranges for m in (one, two, both)] == [4, 3, 3]


def test_parse_names_the_choices() -> None:
    assert RangingMode.parse("both") is RangingMode.BOTH
    with pytest.raises(ValueError, match="expected one of one_way, two_way, both, got 'three'"):
        RangingMode.parse("three")
