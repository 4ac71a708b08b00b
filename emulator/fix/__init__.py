"""The telemetric fix: snapshot solvers, DOP and the Cramér-Rao bound.

Public API::

    from emulator.fix import solve_fix, dop, crb

:func:`solve_fix` (in :mod:`emulator.fix.solve`) validates, runs a kernel
(:mod:`emulator.fix.solvers`, :mod:`emulator.fix.closed_form4`) and chooses a
root; :mod:`emulator.fix.dop` has the geometry. Units: metres, ECEF.
"""

from emulator.fix.dop import Dop, crb, dop
from emulator.fix.registry import BUILTIN, DEFAULT_METHOD
from emulator.fix.solve import SNAPSHOT_METHODS, Fix, SnapshotMethod, solve_fix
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
