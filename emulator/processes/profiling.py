"""Profiling a process of a run: ``--profile-dir DIR`` writes DIR/<role>.prof.

Each process (``uav1`` .. ``uavN``, ``ground``) runs under :mod:`cProfile`
when the run's options name a directory, and dumps its statistics there at
exit; :func:`top_functions` reads one back. cProfile roughly doubles the
cost of Python calls, so profile at a speedup the machine keeps up with
(``bench/bench_flight.py --profile DIR`` does, and prints every role's top
functions).
"""

from __future__ import annotations

import cProfile
import pstats
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = ["FunctionCost", "profiled", "top_functions"]


@contextmanager
def profiled(directory: Path | None, role: str) -> Iterator[None]:
    """Run the body under cProfile and write ``directory/role.prof`` (nothing if None)."""
    if directory is None:
        yield
        return
    profile = cProfile.Profile()
    profile.enable()
    try:
        yield
    finally:
        profile.disable()
        directory.mkdir(parents=True, exist_ok=True)
        profile.dump_stats(directory / f"{role}.prof")


@dataclass(frozen=True)
class FunctionCost:
    """One function of a profile: where it is, its own time, its time with callees."""

    where: str
    calls: int
    own_s: float
    cumulative_s: float


def top_functions(path: Path, n: int = 12) -> tuple[float, list[FunctionCost]]:
    """The profile's total time and its ``n`` functions of most own time."""
    stats = pstats.Stats(str(path))
    rows = []
    for (filename, line, name), (_, calls, own, cum, _) in stats.stats.items():  # type: ignore[attr-defined]
        short = "/".join(Path(filename).parts[-2:]) if filename != "~" else ""
        rows.append(FunctionCost(f"{short}:{line}({name})", int(calls), float(own), float(cum)))
    rows.sort(key=lambda r: r.own_s, reverse=True)
    return float(stats.total_tt), rows[:n]  # type: ignore[attr-defined]
