"""Two-way ranging over the TDMA frame: asymmetric double-sided TWR (Neirynck et al. 2016).

Every frame the leader sends its beacon in slot 0 and each member replies in
its own slot, reporting when its clock read the leader's beacon. Two
frames give the three messages of an asymmetric double-sided exchange with
member i: the leader's beacon of frame f (sent t1, leader clock), the
member's beacon of frame f (the leader's beacon read at t2 and the reply
sent at t3, member clock; received t4, leader clock) and the leader's beacon
of frame f + 1 (sent t5; read t6 by the member, reported in frame f + 1):

    T_round1 = t4 - t1, T_reply1 = t3 - t2   (leader, member clock)
    T_round2 = t6 - t3, T_reply2 = t5 - t4   (member, leader clock)
    ToF = (T_round1 T_round2 - T_reply1 T_reply2) / (T_round1 + T_round2 + T_reply1 + T_reply2)

Clock offsets cancel exactly; a frequency error e of either clock leaves an
error of order e * ToF (1 ppm: 3e-12 s, a millimetre), not e * T_reply as
single-sided ranging would (1 ppm over 80 ms: 12 m).
"""

from __future__ import annotations

from emulator.node.radio import RangeMeasurement
from protocol.timebase import Instant
from protocol.units import C_MPS

__all__ = ["ds_twr_range_m"]


def ds_twr_range_m(
    t1: Instant, this: RangeMeasurement, t5: Instant, following: RangeMeasurement
) -> float | None:
    """The range (m) to ``this`` member from its beacons of frames f and f + 1, or None.

    ``t1``, ``t5``: the leader's own beacons of frames f and f + 1 (its clock).
    """
    if this.t_rx_leader is None or following.t_rx_leader is None:
        return None
    t2, t3, t4, t6 = this.t_rx_leader, Instant(this.t_tx_ps), this.t_rx, following.t_rx_leader
    round1, reply1 = t4.minus(t1), t3.minus(t2)
    round2, reply2 = t6.minus(t3), t5.minus(t4)
    tof = (round1 * round2 - reply1 * reply2) / (round1 + round2 + reply1 + reply2)
    return C_MPS * tof
