"""Snapshot fixes: one frame's ranges (and the baro) alone, with their geometry and bounds.

:func:`~emulator.fix.snapshot.solve.solve_fix` validates, runs a kernel
(:mod:`~emulator.kernels.solvers`, :mod:`~emulator.kernels.closed_form4`)
and chooses a root; :mod:`~emulator.fix.snapshot.dop` has the geometry,
:mod:`~emulator.fix.snapshot.integrity` the residual test,
:mod:`~emulator.fix.snapshot.estimators` the registered methods.
"""
