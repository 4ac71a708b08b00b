"""Physical constants and time units shared by every layer (one definition each)."""

from __future__ import annotations

__all__ = ["C_MPS", "PS_PER_S"]

#: Speed of light in vacuum, m/s (exact, SI).
C_MPS = 299_792_458.0

#: Picoseconds per second: timestamps on the wire are integer picoseconds.
PS_PER_S = 10**12
