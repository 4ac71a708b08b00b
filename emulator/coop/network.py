"""Cooperative positioning of the whole formation: what it measures, what it answers.

Every UAV hears every other's beacon, so each TDMA frame gives a range
between every pair, N(N-1)/2 of them: in two_way mode the double-sided
two-way range (emulator.node.twr), free of every clock's offset. Besides,
each UAV has its GNSS fix (unless a ``gnss_jammer`` denies it), its baro
height and its inertial displacement since the last epoch. A
:class:`NetworkEpoch` holds one epoch of all of that and nothing of truth;
a :class:`CooperativeEstimator` answers a :class:`NetworkFix`: every UAV's
position and its marginal covariance.

The measurement model, shared by the estimators and the bound
(emulator.study.cooperative draws it):

- range ``r_ij = |p_i - p_j| + e``, ``e ~ N(0, sigma_ij^2)``;
- GNSS ``g_i = p_i + k N(0, I)`` (emulator.devices.gnss);
- baro ``h_i = height(p_i) + N(0, sigma_b^2)`` above the WGS-84 ellipsoid;
- inertial ``d_i = p_i(t) - p_i(t - dt) + dt u_i + dt sigma_v N(0, I)``, with
  ``u_i`` the velocity bias, a first-order Gauss-Markov process of
  ``bias_sigma_mps`` and ``bias_tau_s`` (emulator.models.inertial, the same
  sensor as the leader's).

:func:`snapshot_information` is the Fisher information of one epoch's
positions (3N x 3N); its inverse's diagonal blocks are the cooperative
(network) Cramér-Rao bound of each UAV (Patwari et al., "Locating the
nodes", IEEE Signal Processing Magazine 22(4), 2005, sec. "Cramér-Rao
bounds"). Without any GNSS it is singular: ranges and heights leave the
horizontal translation and the rotation about the vertical free.

Units: metres, seconds; positions ECEF.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import enu_rotation
from emulator.truth.portable import norm

__all__ = [
    "CooperativeEstimator",
    "HeardRange",
    "MemberEstimator",
    "MemberStep",
    "NetworkEpoch",
    "NetworkFix",
    "all_pairs",
    "snapshot_information",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B8 = NDArray[np.bool_]


def all_pairs(n: int) -> I64:
    """Every pair (i, j), i < j, of ``n`` UAVs: (n (n - 1) / 2, 2), row by row."""
    i, j = np.triu_indices(n, k=1)
    return np.stack([i, j], axis=1).astype(np.int64)


@dataclass(frozen=True)
class NetworkEpoch:
    """What the formation measured at one epoch (nothing of truth).

    Arrays may carry leading batch axes (independent formations, the study's
    seeds) before their own; ``pairs`` has none.

    ``pairs`` (P, 2) indexes ``sysids``; a range of NaN was not measured (lost).
    A GNSS row of NaN: that UAV's GNSS is denied. ``displacement_m`` is each
    UAV's inertial displacement since the previous epoch (NaN at the first).
    """

    t_s: float
    dt_s: float
    sysids: tuple[int, ...]
    pairs: I64
    range_m: F64
    range_sigma_m: F64
    gnss_ecef_m: F64
    gnss_sigma_m: F64
    baro_m: F64
    baro_sigma_m: float
    displacement_m: F64

    def __post_init__(self) -> None:
        n, p = len(self.sysids), len(self.pairs)
        shapes = {
            "pairs": (self.pairs.shape, (p, 2)),
            "range_m": (self.range_m.shape, (p,)),
            "range_sigma_m": (self.range_sigma_m.shape, (p,)),
            "gnss_ecef_m": (self.gnss_ecef_m.shape, (n, 3)),
            "gnss_sigma_m": (self.gnss_sigma_m.shape, (n,)),
            "baro_m": (self.baro_m.shape, (n,)),
            "displacement_m": (self.displacement_m.shape, (n, 3)),
        }
        for name, (got, want) in shapes.items():
            if got[len(got) - len(want) :] != want or (name == "pairs" and got != want):
                raise ValueError(f"NetworkEpoch.{name}: expected shape {want}, got {got}")

    @property
    def n(self) -> int:
        return len(self.sysids)

    @property
    def denied(self) -> B8:
        """(N,) which UAVs have no GNSS fix at this epoch."""
        return np.asarray(~np.isfinite(self.gnss_ecef_m).all(axis=1))


@dataclass(frozen=True)
class NetworkFix:
    """Every UAV's position (N, 3) ECEF m and marginal covariance (N, 3, 3) m^2.

    ``covariance_age``: how many epochs ago the covariance was computed (an
    estimator may compute it less often than it steps; 0: at this epoch).
    """

    position_ecef_m: F64
    covariance: F64
    covariance_age: int = 0


@runtime_checkable
class CooperativeEstimator(Protocol):
    """A cooperative estimator of the whole formation: stepped once an epoch, in order."""

    def step(self, epoch: NetworkEpoch) -> NetworkFix: ...


#: One range a member heard: (range m, its variance m^2, the neighbour's broadcast
#: position (3,) ECEF m brought to this epoch, its covariance (3, 3) m^2).
HeardRange = tuple[float, float, F64, F64]


@dataclass(frozen=True)
class MemberStep:
    """What a member measured since its last step (nothing of truth): the interval
    ``dt_s`` and its inertial displacement (3,) m over it, its GNSS fix (3,) ECEF m
    (None: denied) with its 1-sigma per axis, its baro height above the ellipsoid
    (NaN: none) with its 1-sigma, and the ranges to its neighbours."""

    dt_s: float
    displacement_m: F64
    gnss_ecef_m: F64 | None
    gnss_sigma_m: float
    baro_m: float
    baro_sigma_m: float
    ranges: tuple[HeardRange, ...] = ()


@runtime_checkable
class MemberEstimator(Protocol):
    """One member's own estimator, run by its flight software (emulator.node.member_software)
    once a frame in its slot, fed what this UAV measured since its last step."""

    #: whether it uses the ranges (a member running it sends its fix as TELEMETRIC_FIX)
    cooperative: bool

    def needs_motion(self, denied: bool) -> bool:
        """Whether this step needs the inertial displacement (it may cost a table)."""
        ...

    def step(self, measured: MemberStep) -> tuple[F64, F64]:
        """Predict over the step, take what was measured: its position (3,) and
        covariance (3, 3)."""
        ...


def _add_block(j: F64, i: int, k: int, block: F64) -> None:
    j[..., 3 * i : 3 * i + 3, 3 * k : 3 * k + 3] += block


def snapshot_information(
    position: F64,
    pairs: I64,
    range_sigma_m: F64,
    gnss_sigma_m: F64,
    baro_sigma_m: float | None,
) -> F64:
    """Fisher information (..., 3N, 3N) of the positions ``position`` (..., N, 3).

    ``range_sigma_m`` (..., P) (inf or NaN: no range), ``gnss_sigma_m`` (..., N)
    (inf or NaN: denied), ``baro_sigma_m`` every UAV's baro (None: none).
    """
    p = np.asarray(position, dtype=float)
    n = p.shape[-2]
    lead = p.shape[:-2]
    j = np.zeros((*lead, 3 * n, 3 * n))
    sig_r = np.asarray(range_sigma_m, dtype=float)
    w_r = np.where(np.isfinite(sig_r), 1.0 / np.where(np.isfinite(sig_r), sig_r, 1.0) ** 2, 0.0)
    for q, (a, b) in enumerate(np.asarray(pairs)):
        d = p[..., a, :] - p[..., b, :]
        u = d / norm(d)[..., None]
        block = w_r[..., q, None, None] * (u[..., :, None] * u[..., None, :])
        _add_block(j, a, a, block)
        _add_block(j, b, b, block)
        _add_block(j, a, b, -block)
        _add_block(j, b, a, -block)
    sig_g = np.asarray(gnss_sigma_m, dtype=float)
    w_g = np.where(np.isfinite(sig_g), 1.0 / np.where(np.isfinite(sig_g), sig_g, 1.0) ** 2, 0.0)
    eye = np.eye(3)
    for i in range(n):
        _add_block(j, i, i, w_g[..., i, None, None] * eye)
    if baro_sigma_m is not None:
        w_b = 1.0 / baro_sigma_m**2
        for i in range(n):
            up = enu_rotation(p[..., i, :])[..., 2, :]
            _add_block(j, i, i, w_b * (up[..., :, None] * up[..., None, :]))
    return j
