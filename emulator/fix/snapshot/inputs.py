"""A snapshot fix's inputs checked and laid out, and its residuals.

:func:`validate` takes what :func:`~emulator.fix.snapshot.solve.solve_fix` is
given (anchors (..., n, 3) and pseudo-ranges (..., n) ECEF m, a prior, the
ranges' sigmas), names the first bad value, and lays the anchors out in the
structure-of-arrays form (n, 3, M) the kernels read (:func:`soa`); the
distances and residual statistics are computed element for element in the
same operations on either layout, so the per-frame and batch paths give the
same bits.

Units: metres; positions ECEF.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.kernels.closed_form4 import CHUNK
from protocol.status import MIN_RANGES

__all__ = [
    "COINCIDENT_M",
    "XYZ",
    "check_apart",
    "distances",
    "distances_soa",
    "residual_stats",
    "soa",
    "validate",
]

F64 = NDArray[np.float64]

#: anchors are (..., n, 3): at least two axes, the last of length 3
_ANCHOR_NDIM = 2
XYZ = 3
#: Two anchors closer than this are the same point: no fix can use both.
COINCIDENT_M = 1e-3


def distances(p: F64, a: F64) -> F64:
    """|p - a_i| (..., n) for p (..., 3) and a (..., n, 3), without small-axis reductions."""
    dx = a[..., 0] - p[..., 0, None]
    dy = a[..., 1] - p[..., 1, None]
    dz = a[..., 2] - p[..., 2, None]
    return np.asarray(np.sqrt(dx * dx + dy * dy + dz * dz))


def distances_soa(p: F64, a_t: F64) -> F64:
    """:func:`distances` (M, n) of p (..., 3) from anchors in the (n, 3, M) form: the
    same operations, element for element, on contiguous rows."""
    p_t = np.ascontiguousarray(p.reshape(-1, 3).T)  # a (3, M) copy: rows read in order
    dx = a_t[:, 0] - p_t[0]
    dy = a_t[:, 1] - p_t[1]
    dz = a_t[:, 2] - p_t[2]
    return np.asarray(np.sqrt(dx * dx + dy * dy + dz * dz).T)


def residual_stats(r: F64, chosen: F64, a_t: F64, s: F64) -> tuple[F64, F64]:
    """RMS residual and chi-square of each epoch: ``rho - |p - a_i| - b`` over the anchors,
    in chunks of epochs (the same operations, element for element, as on the whole
    batch; a million epochs' temporaries no longer fault in fresh pages)."""
    n = r.shape[-1]
    r2, c2, s2 = r.reshape(-1, n), chosen.reshape(-1, 4), s.reshape(-1, n)
    rms, chi2 = np.empty(len(r2)), np.empty(len(r2))
    for lo in range(0, len(r2), CHUNK):
        hi = min(lo + CHUNK, len(r2))
        res = r2[lo:hi] - distances_soa(c2[lo:hi, :3], a_t[..., lo:hi]) - c2[lo:hi, 3, None]
        rms[lo:hi] = np.sqrt(np.mean(res**2, axis=-1))
        chi2[lo:hi] = np.sum((res / s2[lo:hi]) ** 2, axis=-1)
    return rms.reshape(r.shape[:-1]), chi2.reshape(r.shape[:-1])


def validate(
    anchors: ArrayLike, pseudoranges: ArrayLike, prior: ArrayLike | None, sigma_m: ArrayLike
) -> tuple[F64, F64, F64 | None, F64, F64]:
    """The inputs as arrays, checked, and the anchors in the (n, 3, M) form of :func:`soa`."""
    a = np.asarray(anchors, dtype=float)
    r = np.asarray(pseudoranges, dtype=float)
    if a.ndim < _ANCHOR_NDIM or a.shape[-1] != XYZ:
        raise ValueError(f"anchors must have shape (..., n, 3), got {a.shape}")
    n = a.shape[-2]
    if n < MIN_RANGES:
        raise ValueError(f"a fix needs at least {MIN_RANGES} anchors (position and bias), got {n}")
    if r.shape != a.shape[:-1]:
        raise ValueError(
            f"pseudoranges must have shape {a.shape[:-1]} to match anchors {a.shape}, got {r.shape}"
        )
    for name, arr in (("anchors", a), ("pseudoranges", r)):
        if not np.all(np.isfinite(arr)):
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
            raise ValueError(f"{name} contain NaN or inf, first at index {idx}")
    p: F64 | None = None
    if prior is not None:
        p = np.asarray(prior, dtype=float)
        if p.shape != (*a.shape[:-2], 3):
            raise ValueError(f"prior must have shape {(*a.shape[:-2], 3)}, got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("prior contains NaN or inf")
    s = np.broadcast_to(np.asarray(sigma_m, dtype=float), r.shape)
    if not np.all(s > 0.0):
        raise ValueError(f"sigma_m must be positive, got min {float(s.min())}")
    a_t = soa(a)
    check_apart(a_t, a.shape[:-2])
    return a, r, p, s, a_t


def soa(a: F64) -> F64:
    """Anchors (..., n, 3) as one contiguous (n, 3, M) array over the M epochs: the
    structure-of-arrays form the n = 4 solver works in, and the fast one for the
    per-anchor checks and residuals (no strided access, no small-axis reductions)."""
    n = a.shape[-2]
    return np.ascontiguousarray(np.moveaxis(a.reshape(-1, n, 3), 0, -1))


def check_apart(a_t: F64, batch: tuple[int, ...]) -> None:
    """ValueError naming the first pair of anchors (and epoch) closer than COINCIDENT_M."""
    n = a_t.shape[0]
    for i in range(n - 1):
        dx = a_t[i + 1 :, 0] - a_t[i, 0]
        dy = a_t[i + 1 :, 1] - a_t[i, 1]
        dz = a_t[i + 1 :, 2] - a_t[i, 2]
        close = dx * dx + dy * dy + dz * dz < COINCIDENT_M * COINCIDENT_M  # (n - i - 1, M)
        if np.any(close):
            m = int(np.argmax(close.any(axis=0)))  # the first epoch, then the first anchor
            j = i + 1 + int(np.argmax(close[:, m]))
            epoch = tuple(int(k) for k in np.unravel_index(m, batch)) if batch else ()
            at = f" in epoch {epoch}" if epoch else ""
            raise ValueError(f"anchors {i} and {j} coincide{at} (closer than {COINCIDENT_M} m)")
