"""protocol/units.py: the constants every layer shares."""

from __future__ import annotations

from protocol.units import C_MPS, PS_PER_S


def test_the_speed_of_light_and_the_picosecond() -> None:
    assert C_MPS == 299_792_458.0  # exact by the SI definition of the metre
    assert PS_PER_S == 10**12 and isinstance(PS_PER_S, int)
    # one picosecond of timing is 0.3 mm of range: the wire's integer stamps suffice
    assert C_MPS / PS_PER_S == 0.000299792458
