"""The fix's arithmetic kernels: pure functions of arrays, bit-portable.

The closed form of the paper's eq. (7)-(33) for any number of members
(:mod:`~emulator.kernels.solvers`, with least squares and the line-of-sight
matrix), its exactly determined n = 4 case in structure-of-arrays form
(:mod:`~emulator.kernels.closed_form4`) and the same for one epoch in plain
floats (:mod:`~emulator.kernels.single`). emulator.fix.snapshot.solve chooses
among them and their roots.
"""
