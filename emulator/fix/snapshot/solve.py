"""The telemetric fix: the leader's position and clock bias, with diagnostics.

:func:`solve_fix` is the public entry point. It validates its input, runs a
kernel from :mod:`emulator.kernels.solvers`, chooses one of the two roots, and
returns a :class:`Fix` with the dilution of precision (DOP) and the
Cramér-Rao covariance available per epoch.

Units: metres; positions ECEF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.snapshot.dop import Dop, crb, dop
from emulator.fix.snapshot.inputs import COINCIDENT_M, XYZ, distances, residual_stats, validate
from emulator.kernels.closed_form4 import fix4
from emulator.kernels.single import check_one, fix4_one, residuals_one
from emulator.kernels.solvers import (
    EARTH_RADIUS_PAPER_M,
    closed_form_roots,
    gauss_newton,
    paper_roots,
    polish,
)
from emulator.truth.geodesy import sigma_hv
from emulator.truth.portable import norm
from protocol.status import MIN_RANGES, FixStatus, usable

__all__ = ["SNAPSHOT_METHODS", "Fix", "SnapshotMethod", "solve_fix"]

#: The snapshot kernels of :func:`solve_fix` (ranges only; the registry's methods
#: paper, closed_form and wls are these, emulator.fix.registry).
SnapshotMethod = Literal["paper", "closed_form", "wls"]
SNAPSHOT_METHODS: tuple[SnapshotMethod, ...] = ("paper", "closed_form", "wls")

F64 = NDArray[np.float64]

#: A root whose ranges minus bias go below this is not a physical solution.
NEGATIVE_RANGE_M = -1e-6
#: Two physical roots whose distances to the deciding reference (the prior,
#: or the anchors' local horizontal) differ by less than this are ambiguous.
AMBIGUITY_M = 1.0


@dataclass(frozen=True)
class Fix:
    """One fix per epoch.

    Attributes
    ----------
    position : (..., 3) ECEF m
    bias : (...) m, the clock bias b = c * dt (paper eq. (9))
    status : (...) int, :class:`FixStatus` flags
    residual_rms_m : (...) RMS of the pseudo-range residuals, m
    chi2 : (...) weighted sum of squared residuals (sigma-normalised)
    alt_position, alt_bias : the root not chosen, (..., 3) and (...)
    root_separation_m : (...) distance between the two roots' positions
    iterations : (...) Gauss-Newton iterations (0 for the direct methods)
    method : the solver used
    """

    position: F64
    bias: F64
    status: NDArray[np.int64]
    residual_rms_m: F64
    chi2: F64
    alt_position: F64
    alt_bias: F64
    root_separation_m: F64
    iterations: NDArray[np.int64]
    #: the solver: a Method, or the flight software's estimator that made the fix
    method: str
    anchors: F64
    sigma_m: F64
    #: an estimator's own covariance (..., 4, 4), when it has one beyond the ranges'
    given_covariance: F64 | None = None
    #: (...) the members whose ranges the fix used, when fewer than ``anchors`` (an
    #: exclusion); None: all of them
    used: NDArray[np.int64] | None = None

    @property
    def members_used(self) -> NDArray[np.int64]:
        """(...) the members whose ranges the fix used."""
        if self.used is not None:
            return np.asarray(self.used, dtype=np.int64)
        return np.full(np.shape(self.bias), self.anchors.shape[-2], dtype=np.int64)

    @property
    def ambiguous(self) -> NDArray[np.bool_]:
        return np.asarray((self.status & FixStatus.AMBIGUOUS) != 0)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Epochs with a usable fix (ambiguity and clamped roots are warnings)."""
        return usable(self.status)

    @cached_property
    def dop(self) -> Dop:
        return dop(self.anchors, self.position)

    @cached_property
    def covariance(self) -> F64:
        """Covariance (..., 4, 4) of (x, y, z, b) in ECEF m^2.

        The estimator's own when it gave one (a baro-aided or plug-in fix), else
        the Cramér-Rao bound of the ranges (:func:`crb`).
        """
        if self.given_covariance is not None:
            return self.given_covariance
        return crb(self.anchors, self.position, self.sigma_m)

    def sigma_hv_m(self) -> tuple[F64, F64]:
        """Horizontal and vertical 1-sigma (...) m from :attr:`covariance`, at the fix.

        With the bound of equal range sigmas, the covariance is sigma^2 Q, Q the DOP
        matrix: then sigma HDOP and sigma VDOP, without a second inverse.
        """
        s = self.sigma_m
        if self.given_covariance is None and s.size and bool(np.all(s == s.flat[0])):
            d = self.dop
            return s.flat[0] * np.asarray(d.hdop), s.flat[0] * np.asarray(d.vdop)
        return sigma_hv(self.covariance, self.position)


def _choose(
    y: F64,
    finite: NDArray[np.bool_],
    anchors: F64,
    rho: F64,
    prior: F64 | None,
    rule: Literal["closed_form", "paper"],
) -> tuple[F64, F64, NDArray[np.int64]]:
    """Pick one of the two roots y (..., 2, 4); returns chosen, other, status.

    For "paper" (n = 4): the Earth-radius test. For "closed_form" this serves
    n > 4 only; n = 4 chooses inside :func:`emulator.kernels.closed_form4.fix4`.
    """
    p, b = y[..., :3], y[..., 3]
    ranges = rho[..., None, :] - b[..., None]  # (..., 2, n)
    physical = finite & (np.min(ranges, axis=-1) >= NEGATIVE_RANGE_M)
    n = anchors.shape[-2]
    both = physical[..., 0] & physical[..., 1]
    ambiguous = np.zeros(b.shape[:-1], dtype=bool)
    if rule == "paper":
        # eq. (33): the root whose norm is nearest the Earth's radius
        key = np.abs(norm(p) - EARTH_RADIUS_PAPER_M)
        key = np.where(finite, key, np.inf)
    else:
        assert n > MIN_RANGES, "n = 4 closed-form roots are chosen in fix4"
        # over-determined: the smaller residual decides; a prior breaks ties
        dist = distances(p, anchors[..., None, :, :])
        resid = np.sqrt(np.mean((ranges - dist) ** 2, axis=-1))
        key = np.where(physical, resid, np.inf)
        tie = both & (np.abs(resid[..., 0] - resid[..., 1]) <= 1e-9 * (1.0 + resid.max()))
        if prior is not None:
            near = norm(p - prior[..., None, :])
            key = np.where(tie[..., None] & physical, near, key)
        else:
            ambiguous = tie
    pick = np.argmin(key, axis=-1)
    chosen = np.take_along_axis(y, pick[..., None, None], axis=-2)[..., 0, :]
    other = np.take_along_axis(y, (1 - pick)[..., None, None], axis=-2)[..., 0, :]
    status = np.zeros(b.shape[:-1], dtype=np.int64)
    status |= np.where(ambiguous, int(FixStatus.AMBIGUOUS), 0)
    none = ~np.any(physical if rule != "paper" else finite, axis=-1)
    status |= np.where(none, int(FixStatus.DEGENERATE), 0)
    return chosen, other, status


def solve_fix(
    anchors: ArrayLike,
    pseudoranges: ArrayLike,
    *,
    prior: ArrayLike | None = None,
    method: SnapshotMethod = "closed_form",
    sigma_m: ArrayLike = 1.0,
    centre: bool = False,
) -> Fix:
    """Solve the leader's position and clock bias from n >= 4 pseudo-ranges.

    Parameters
    ----------
    anchors : (..., n, 3) ECEF m
        The members' reported positions.
    pseudoranges : (..., n) m
        ``rho_i = |p - anchor_i| + bias`` (paper eq. (10)-(11)).
    prior : (..., 3) ECEF m, optional
        A position near the expected answer (the previous fix carried forward,
        or a point at the known height); it chooses between the two roots.
    method : "paper", "closed_form" or "wls"
        "paper" is the paper's section 2.3 (only the first four anchors, the
        Earth-radius root test; the prior is not used); "closed_form" the exact
        algebraic solution of :func:`emulator.kernels.solvers.closed_form_roots`;
        "wls" Gauss-Newton weighted least squares started from it.
    sigma_m : scalar or (..., n) m
        Range noise standard deviation: the weights of "wls", the chi-square
        normalisation and the Cramér-Rao covariance.
    centre : bool
        For "paper" only: centre the coordinates on the anchors' mean first.

    Raises
    ------
    ValueError
        Fewer than four anchors, NaN or inf, mismatched shapes, coincident
        anchors, a non-positive sigma, an unknown method. A degenerate epoch
        inside a batch is flagged in ``status`` instead.
    """
    if method not in SNAPSHOT_METHODS:
        names = ", ".join(SNAPSHOT_METHODS)
        raise ValueError(f"method must be one of {names}, got {method!r}")
    if method == "closed_form":
        a = np.asarray(anchors, dtype=float)
        if a.shape == (MIN_RANGES, XYZ):  # one epoch of four: the scalar path
            return _solve_one4(a, pseudoranges, prior, sigma_m)
    a, r, p_prior, s, a_t = validate(anchors, pseudoranges, prior, sigma_m)
    if method == "paper":
        y, finite, complex_roots = paper_roots(a, r, centre=centre)
        chosen, other, status = _choose(y, finite, a[..., :4, :], r[..., :4], None, "paper")
    elif a.shape[-2] == MIN_RANGES:
        batch = a.shape[:-2]
        chosen, other, ambiguous, physical, complex_roots = fix4(
            a_t,
            r.reshape(-1, 4),
            None if p_prior is None else p_prior.reshape(-1, 3),
            NEGATIVE_RANGE_M,
            AMBIGUITY_M,
        )
        chosen, other = chosen.reshape(*batch, 4), other.reshape(*batch, 4)
        physical, complex_roots = physical.reshape(*batch, 2), complex_roots.reshape(batch)
        status = np.where(ambiguous.reshape(batch), int(FixStatus.AMBIGUOUS), 0)
        status |= np.where(physical.any(axis=-1), 0, int(FixStatus.DEGENERATE))
    else:
        y, finite, complex_roots = closed_form_roots(a, r)
        chosen, other, status = _choose(y, finite, a, r, p_prior, "closed_form")
        chosen = polish(a, r, chosen)
    status |= np.where(complex_roots, int(FixStatus.COMPLEX_ROOTS), 0)
    iterations = np.zeros(status.shape, dtype=np.int64)
    if method == "wls":
        chosen, converged, iterations = gauss_newton(a, r, chosen, 1.0 / s**2)
        status |= np.where(converged, 0, int(FixStatus.NOT_CONVERGED))
    bad = ~np.all(np.isfinite(chosen), axis=-1)
    status |= np.where(bad, int(FixStatus.DEGENERATE), 0)
    pos, bias = chosen[..., :3], chosen[..., 3]
    residual_rms, chi2 = residual_stats(r, chosen, a_t, s)
    return Fix(
        position=pos,
        bias=bias,
        status=status,
        residual_rms_m=residual_rms,
        chi2=chi2,
        alt_position=other[..., :3],
        alt_bias=other[..., 3],
        root_separation_m=norm(chosen[..., :3] - other[..., :3]),
        iterations=iterations,
        method=method,
        anchors=a,
        sigma_m=s,
    )


def _solve_one4(
    a: F64, pseudoranges: ArrayLike, prior: ArrayLike | None, sigma_m: ArrayLike
) -> Fix:
    """:func:`solve_fix` of one epoch of four anchors, closed form, in Python floats
    (:mod:`emulator.kernels.single`): the batch path's answer without its per-array cost."""
    r = np.asarray(pseudoranges, dtype=float)
    if r.shape != (MIN_RANGES,):
        raise ValueError(
            f"pseudoranges must have shape (4,) to match anchors (4, 3), got {r.shape}"
        )
    p: list[float] | None = None
    if prior is not None:
        pa = np.asarray(prior, dtype=float)
        if pa.shape != (XYZ,):
            raise ValueError(f"prior must have shape (3,), got {pa.shape}")
        p = pa.tolist()
    s = np.asarray(sigma_m, dtype=float)
    if s.shape not in ((), (MIN_RANGES,)):
        s = np.broadcast_to(s, r.shape)  # raises, naming both shapes
    sig = [float(s)] * MIN_RANGES if s.ndim == 0 else s.tolist()
    if not min(sig) > 0.0:
        raise ValueError(f"sigma_m must be positive, got min {min(sig)}")
    al, rl = a.tolist(), r.tolist()
    check_one(al, rl, p, COINCIDENT_M)
    one = fix4_one(al, rl, p, NEGATIVE_RANGE_M, AMBIGUITY_M)
    status = int(FixStatus.AMBIGUOUS) if one.ambiguous else 0
    if not (one.physical[0] or one.physical[1]):
        status |= int(FixStatus.DEGENERATE)
    if one.complex_roots:
        status |= int(FixStatus.COMPLEX_ROOTS)
    y, o = one.chosen, one.other
    if not all(math.isfinite(v) for v in y):
        status |= int(FixStatus.DEGENERATE)
    res = residuals_one(al, rl, y)
    sq = [e * e for e in res]
    chi = [e / si for e, si in zip(res, sig, strict=True)]
    return Fix(
        position=np.array(y[:3]),
        bias=np.asarray(y[3]),
        status=np.asarray(status, dtype=np.int64),
        residual_rms_m=np.asarray(math.sqrt((sq[0] + sq[1] + sq[2] + sq[3]) / 4.0)),
        chi2=np.asarray(sum(c * c for c in chi)),
        alt_position=np.array(o[:3]),
        alt_bias=np.asarray(o[3]),
        root_separation_m=np.asarray(math.dist(y[:3], o[:3])),
        iterations=np.asarray(0, dtype=np.int64),
        method="closed_form",
        anchors=a,
        sigma_m=np.array(sig) if s.ndim == 0 else s,
    )
