"""The telemetric fix: snapshot solvers, DOP and the Cramér-Rao bound.

Public API::

    from emulator.fix import solve_fix, dop, crb

:func:`solve_fix` (in :mod:`emulator.fix.solve`) validates, runs a kernel
(:mod:`emulator.fix.solvers`, :mod:`emulator.fix.closed_form4`) and chooses a
root; :mod:`emulator.fix.dop` has the geometry. Units: metres, ECEF.
"""

from emulator.fix.dop import Dop, crb, dop
from emulator.fix.solve import Fix, solve_fix
from emulator.truth.scenario import DEFAULT_METHOD, METHODS, Method
from protocol.status import FixStatus

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "Dop",
    "Fix",
    "FixStatus",
    "Method",
    "crb",
    "dop",
    "solve_fix",
]
