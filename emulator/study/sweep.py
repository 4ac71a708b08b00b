"""The paper's error study (section 2.4 and 3, eq. (34)-(43), Figures 9-19).

Members report their positions with a navigation error k * N(0, 1) per
coordinate (eq. (34)-(41)); the leader measures the true distances to them
(plus a common clock bias); the fix is solved from the reported positions.
The range error each member's report implies is eq. (43):
``Delta d_i = D_i - d_i``, with D_i the true distance and d_i (eq. (42)) the
distance from the leader to the reported position.

Two error models:

- ``fixed`` (the paper's): one draw per coordinate per member, held over the
  whole flight. That is why the paper's distance errors scale with k
  (0.11-0.31 m at k = 0.5, 0.67-1.88 m at k = 3).
- ``white``: a new draw every epoch.

A draw is one realisation of the flight; results depend on the seed only.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.navigation import ErrorModel, draw_errors
from emulator.devices.streams import study_rng
from emulator.fix import SnapshotMethod as Method
from emulator.fix import solve_fix
from emulator.truth.geodesy import enu_basis
from emulator.truth.portable import matvec
from emulator.truth.trajectory import FlightTruth
from protocol.status import FixStatus, usable

__all__ = ["SweepRow", "SweepTrace", "fly_draw", "run_sweep"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: The leader's clock bias in the study, m (any constant: the fix estimates it).
STUDY_BIAS_M = 1000.0


@dataclass(frozen=True)
class SweepRow:
    """One row of the sweep's JSON: one k and one method."""

    k: float
    method: str
    model: str
    draws: int
    epochs: int
    error_mean_m: float
    error_var_m2: float
    error_rms_m: float
    error_p95_m: float
    error_median_m: float
    range_error_min_m: float
    range_error_max_m: float
    mean_x_m: float
    var_x_m2: float
    ambiguous_fraction: float
    complex_fraction: float
    #: the fraction of epochs whose fix is usable (its status flags none that unusable does)
    availability: float = 1.0

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


@dataclass(frozen=True)
class SweepTrace:
    """The first draw of one k and method over the flight, for the plots."""

    k: float
    method: str
    t_s: F64
    range_error_m: F64  # (T, n) eq. (43)
    error_enu_m: F64  # (T, 3) east, north, up of fix minus truth
    error_ecef_m: F64  # (T, 3)
    #: (T,) whether each epoch's fix is usable (its status flags nothing unusable)
    usable: NDArray[np.bool_] | None = None


def _enu_rows(truth: FlightTruth) -> F64:
    """East, north, up unit vectors (T, 3, 3) at the leader's true position."""
    lat = np.radians(truth.geodetic[:, 0, 0])
    lon = np.radians(truth.geodetic[:, 0, 1])
    return np.stack(enu_basis(lat, lon), axis=-2)


def fly_draw(
    truth: FlightTruth,
    k: float,
    method: Method,
    *,
    model: ErrorModel,
    rng: np.random.Generator,
) -> tuple[F64, F64, F64, NDArray[np.int64]]:
    """One draw of the study: returns the fix error (T, 3) ECEF m, the range
    errors (T, n) m (eq. (43)), the fix positions (T, 3) and the status (T,)."""
    leader = truth.position[:, 0]
    members = truth.position[:, 1:]
    epochs, n = members.shape[:2]
    reported = members + draw_errors(rng, k, model, epochs, n)
    true_dist = np.linalg.norm(members - leader[:, None], axis=-1)
    reported_dist = np.linalg.norm(reported - leader[:, None], axis=-1)  # eq. (42)
    range_error = true_dist - reported_dist  # eq. (43)
    fix = solve_fix(reported, true_dist + STUDY_BIAS_M, method=method)
    return fix.position - leader, range_error, fix.position, fix.status


def _flag_fraction(status: NDArray[np.int64], flag: FixStatus) -> float:
    return float(np.mean((status & int(flag)) != 0))


def _row(
    k: float, method: Method, model: ErrorModel, draws: list[tuple[F64, F64, NDArray[np.int64]]]
) -> SweepRow:
    """One k and method over all its draws of (error, range error, status)."""
    e = np.concatenate([d[0] for d in draws])
    st_all = np.concatenate([d[2] for d in draws])
    absr = [np.abs(d[1]) for d in draws]
    norm = np.linalg.norm(e, axis=-1)
    return SweepRow(
        k=float(k),
        method=method,
        model=model,
        draws=len(draws),
        epochs=len(draws[0][0]),
        error_mean_m=float(norm.mean()),
        error_var_m2=float(norm.var()),
        error_rms_m=float(np.sqrt(np.mean(norm**2))),
        error_p95_m=float(np.quantile(norm, 0.95)),
        error_median_m=float(np.median(norm)),
        range_error_min_m=float(np.mean([float(a.min()) for a in absr])),
        range_error_max_m=float(np.mean([float(a.max()) for a in absr])),
        mean_x_m=float(e[:, 0].mean()),
        var_x_m2=float(e[:, 0].var()),
        ambiguous_fraction=_flag_fraction(st_all, FixStatus.AMBIGUOUS),
        complex_fraction=_flag_fraction(st_all, FixStatus.COMPLEX_ROOTS),
        availability=float(np.mean(usable(st_all))),
    )


def run_sweep(
    truth: FlightTruth,
    ks: Sequence[float],
    methods: Sequence[Method],
    *,
    draws: int,
    model: ErrorModel,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[SweepRow], list[SweepTrace]]:
    """Monte Carlo over the flight for every k and method.

    Every method sees the same navigation errors: draw d of value k uses
    the generator seeded by (seed, index of k, d). ``progress`` is called
    with the number of draws done after each draw.
    """
    if draws < 1:
        raise ValueError(f"draws must be at least 1, got {draws}")
    for k in ks:
        if not (np.isfinite(k) and k >= 0.0):
            raise ValueError(f"k must be a finite number >= 0, got {k}")
    rows: list[SweepRow] = []
    traces: list[SweepTrace] = []
    enu = _enu_rows(truth)
    for ik, k in enumerate(ks):
        for method in methods:
            done = []
            for d in range(draws):
                rng = study_rng(seed, ik, d)
                err, range_error, _, st = fly_draw(truth, k, method, model=model, rng=rng)
                done.append((err, range_error, st))
                if d == 0:
                    error_enu = matvec(enu, err)
                    traces.append(
                        SweepTrace(k, method, truth.t_s, range_error, error_enu, err, usable(st))
                    )
                if progress is not None:
                    progress(1)
            rows.append(_row(k, method, model, done))
            log.info("k=%g %s: mean error %.3g m", k, method, rows[-1].error_mean_m)
    return rows, traces
