"""protocol/timebase.py: exact instants and the run timebase."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.timebase import Instant, Timebase


@given(
    st.integers(0, 2 * 10**15),
    st.floats(0.0, 0.999999),
    st.floats(-1e-3, 1e-3, allow_nan=False),
)
def test_instant_arithmetic_is_exact_for_small_steps(ps: int, frac: float, dt: float) -> None:
    a = Instant(ps, frac)
    b = a.plus(dt)
    assert 0.0 <= b.frac < 1.0
    assert b.minus(a) == pytest.approx(dt, rel=1e-15, abs=1e-24)


def test_timebase() -> None:
    tb = Timebase(1000.0, 20.0)
    assert tb.sim(1001.0) == 20.0
    assert tb.wall(40.0) == 1002.0
    with pytest.raises(ValueError, match="speedup must be positive"):
        Timebase(0.0, 0.0)
