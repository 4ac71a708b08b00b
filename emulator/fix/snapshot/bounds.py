"""Cramér-Rao bounds of the leader's position for the measurement sets it could have.

One-way pseudo-ranges (the paper's: rho_i = |p - a_i| + b, the clock bias b
unknown), two-way round-trip ranges (r_i = |p - a_i|, no bias), either with
a barometric height (h = up . p at the leader, sigma_baro). The Fisher
information is H^T W H with H the line-of-sight rows (and a 1 for the bias,
and the local up for the baro); its inverse is the bound for any unbiased
estimator under independent Gaussian errors (Kay, Fundamentals of
Statistical Signal Processing I, sec. 3.7; Misra & Enge, Global Positioning
System, sec. 6.1 for the geometry). The position block is rotated into the
leader's local east/north/up. With every sigma 1 the bound's square roots
are the DOPs.

Shapes: anchors (..., n, 3) ECEF m, position (..., 3) ECEF m; results (..., 3)
east, north, up 1-sigma in m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.snapshot.dop import safe_inv
from emulator.truth.geodesy import enu_rotation
from emulator.truth.portable import gram, norm, outer_sandwich

__all__ = ["CONFIGURATIONS", "Configuration", "Ranging", "enu_sigma"]

F64 = NDArray[np.float64]
Ranging = Literal["one_way", "two_way"]


@dataclass(frozen=True)
class Configuration:
    """A measurement set: the ranging mode and an optional baro height."""

    ranging: Ranging
    baro_sigma_m: float | None = None

    @property
    def name(self) -> str:
        baro = "" if self.baro_sigma_m is None else f" + baro {self.baro_sigma_m:g} m"
        return self.ranging.replace("_", "-") + baro


#: The four sets the geometry study compares (baro of 1 m, the issue's scale).
CONFIGURATIONS = (
    Configuration("one_way"),
    Configuration("one_way", 1.0),
    Configuration("two_way"),
    Configuration("two_way", 1.0),
)


def enu_sigma(
    anchors: ArrayLike,
    position: ArrayLike,
    config: Configuration,
    range_sigma_m: float = 1.0,
) -> F64:
    """1-sigma bound (..., 3) east, north, up, m, of ``config`` at ``position``.

    ``range_sigma_m`` is every range's error (1: the DOPs).
    """
    a = np.asarray(anchors, dtype=float)
    p = np.asarray(position, dtype=float)
    diff = p[..., None, :] - a
    los = diff / norm(diff)[..., None]  # (..., n, 3)
    rot = enu_rotation(p)  # rows east, north, up
    rows = [los]
    if config.ranging == "one_way":
        rows = [np.concatenate([los, np.ones((*los.shape[:-1], 1))], axis=-1)]
    weights = [np.full(los.shape[:-1], 1.0 / range_sigma_m**2)]
    if config.baro_sigma_m is not None:
        up = rot[..., 2, :]
        pad = np.zeros((*up.shape[:-1], rows[0].shape[-1] - 3))
        rows.append(np.concatenate([up, pad], axis=-1)[..., None, :])
        weights.append(np.full((*up.shape[:-1], 1), 1.0 / config.baro_sigma_m**2))
    h = np.concatenate(rows, axis=-2)
    w = np.concatenate(weights, axis=-1)
    cov = safe_inv(gram(h, w))[..., :3, :3]
    enu = outer_sandwich(rot, cov)
    with np.errstate(invalid="ignore"):
        return np.asarray(np.sqrt(np.diagonal(enu, axis1=-2, axis2=-1)))
