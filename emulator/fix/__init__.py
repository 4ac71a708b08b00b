"""The estimators, by kind, and the one registry that names them.

- :mod:`emulator.fix.snapshot`: one frame's fix (the paper's closed form,
  least squares, the baro-aided fix), its DOP, bounds and residual test;
- :mod:`emulator.fix.filter`: the leader's tracking filter (EKF);
- :mod:`emulator.coop`: the formation's cooperative estimators and the
  members' own;
- :mod:`emulator.fix.registry`: every method by name, built-in or plug-in, of
  either kind; :mod:`emulator.fix.api` what a leader's method implements.

Public API::

    from emulator.fix import solve_fix, dop, crb

Units: metres, ECEF.
"""

from emulator.fix.registry import BUILTIN, DEFAULT_METHOD
from emulator.fix.snapshot.dop import Dop, crb, dop
from emulator.fix.snapshot.solve import SNAPSHOT_METHODS, Fix, SnapshotMethod, solve_fix
from protocol.status import FixStatus

__all__ = [
    "BUILTIN",
    "DEFAULT_METHOD",
    "SNAPSHOT_METHODS",
    "Dop",
    "Fix",
    "FixStatus",
    "SnapshotMethod",
    "crb",
    "dop",
    "solve_fix",
]
