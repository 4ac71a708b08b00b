"""The navigation study: configuration by configuration, against the Cramér-Rao bound.

This module holds the measurement sets and their estimators (the flown ones,
from emulator.fix.registry); :mod:`emulator.study.navigation_score` scores them
against the bound, :mod:`emulator.study.navigation_checks` runs integrity and
recovery, :mod:`emulator.study.navigation_report` the targets and the tables.

The paper's error study (:mod:`emulator.study.sweep`) asks how the paper's
snapshot fix degrades with the members' navigation error k. This one asks
what works: for each measurement set and estimator (:data:`CONFIGURATIONS`)
over the whole flight, at several k, both error models and many seeds, the
error of the fix and its ratio to the bound of that measurement set.

Measurements of one draw (all from the seed, the same for every
configuration: common random numbers):

- reported member positions: truth + k N(0, 1) per ECEF axis (``fixed``: one
  draw per member for the flight; ``white``: one per epoch);
- one-way pseudo-ranges: the true distance + the leader's clock bias (the
  scenario's leader clock); two-way ranges: the true distance. The range's
  error is then the members' error along the line of sight, sigma k;
- a baro height: truth + sigma_baro N(0, 1);
- an inertial velocity: truth + Gauss-Markov bias + white noise
  (:class:`~emulator.plan.scenario.InertialConfig`, :data:`STUDY_INERTIAL`).

Estimators: the snapshot closed form (the default of the paper's system),
height-aided least squares (:func:`emulator.fix.snapshot.height.height_aided`, also
for two-way ranges with and without a baro) and the extended Kalman filter
(:mod:`emulator.fix.filter.ekf`), stepped at every epoch with one scalar update
per range, the baro and the inertial velocity. The bound of a snapshot is
its measurement set's CRLB at the true geometry (:mod:`emulator.fix.snapshot.bounds`);
the filter is compared with its own covariance (NEES) and with the snapshot
bound of the same measurements (how much the filter gains).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.fault_plan import Fault
from emulator.devices.navigation import ERROR_MODELS, ErrorModel, draw_errors
from emulator.devices.streams import navigation_study_rng
from emulator.fix import solve_fix
from emulator.fix.api import Estimator
from emulator.fix.config import Settings
from emulator.fix.filter.ekf import EkfConfig
from emulator.fix.filter.ekf_estimator import EkfEstimator
from emulator.fix.measurements import Measurements
from emulator.fix.registry import build
from emulator.fix.snapshot.bounds import Configuration, Ranging
from emulator.fix.snapshot.estimators import Snapshot
from emulator.fix.snapshot.height import centre_start, start_at_height
from emulator.fix.snapshot.integrity import DEFAULT_FALSE_ALARM
from emulator.fix.snapshot.wls_baro import WlsBaro
from emulator.models.inertial import InertialConfig
from emulator.truth.trajectory import FlightTruth
from protocol.ranging import RangingMode

__all__ = [
    "CONFIGURATIONS",
    "SIGMA_FLOOR_M",
    "STUDY_INERTIAL",
    "Draws",
    "Estimate",
    "Formation",
    "NavConfig",
    "Setup",
    "draw",
    "estimate",
    "measurements",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
Formation = Literal["paper", "leader-centred"]

#: The inertial sensor the study's filter uses: an air-data aided unit of a
#: few cm/s (MEMS tactical grade); the scenario's default is exact.
STUDY_INERTIAL = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)
#: A range's weight never exceeds that of this sigma, m (k = 0).
SIGMA_FLOOR_M = 0.01


@dataclass(frozen=True)
class NavConfig:
    """One row group of the study: a measurement set, an estimator, a formation."""

    name: str
    ranging: Ranging
    baro: bool
    estimator: Literal["snapshot", "ekf"]
    formation: Formation = "paper"

    def bound(self, baro_sigma_m: float) -> Configuration:
        return Configuration(self.ranging, baro_sigma_m if self.baro else None)

    @property
    def mode(self) -> RangingMode:
        return RangingMode(self.ranging)

    @property
    def method(self) -> str:
        """The flown method (emulator.fix.registry) this configuration's rows measure."""
        if self.estimator == "ekf":
            return "ekf"
        return "wls_baro" if self.baro or self.ranging == "two_way" else "closed_form"

    def estimator_for(self, setup: Setup) -> Estimator:
        """The method's estimator object, as the leader builds it (from the registry).

        Two-way without a baro has no flown counterpart (the leader's two-way
        methods use the baro): the same height-aided solver with the height's
        weight 0, its residual test off (the baro's row carries no redundancy).
        """
        integrity = self.baro or self.ranging == "one_way"
        settings = Settings(integrity, setup.false_alarm, setup.ekf())
        _, estimator = build(self.method, self.mode, settings)
        return estimator


CONFIGURATIONS = (
    NavConfig("one-way snapshot", "one_way", False, "snapshot"),
    NavConfig("one-way + baro", "one_way", True, "snapshot"),
    NavConfig("two-way snapshot", "two_way", False, "snapshot"),
    NavConfig("two-way + baro", "two_way", True, "snapshot"),
    NavConfig("EKF one-way + baro + inertial", "one_way", True, "ekf"),
    NavConfig("EKF two-way + baro + inertial", "two_way", True, "ekf"),
    NavConfig("leader-centred one-way + baro", "one_way", True, "snapshot", "leader-centred"),
    NavConfig("leader-centred two-way + baro", "two_way", True, "snapshot", "leader-centred"),
)


@dataclass(frozen=True)
class Setup:
    """What every configuration of the study shares."""

    seeds: int = 20
    seed: int = 1
    baro_sigma_m: float = 1.0
    inertial: InertialConfig = STUDY_INERTIAL
    clock: ClockConfig = field(default_factory=ClockConfig)
    false_alarm: float = DEFAULT_FALSE_ALARM
    #: leader clock faults (clock_step, ...) for the recovery runs
    clock_faults: tuple[Fault, ...] = ()

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ValueError(f"seeds: expected at least 1, got {self.seeds}")
        if not self.baro_sigma_m > 0.0:
            raise ValueError(f"baro_sigma_m: expected > 0, got {self.baro_sigma_m}")

    def ekf(self) -> EkfConfig:
        return EkfConfig.for_sensors(self.clock, self.inertial)


@dataclass(frozen=True)
class Draws:
    """The measurements of B draws over T epochs of one formation."""

    truth: FlightTruth
    k: F64  # (B,) the range error each draw's members state
    anchors: F64  # (B, T, n, 3) reported member positions
    distance: F64  # (T, n) true leader-member distances
    bias_m: F64  # (B, T) the leader's clock bias
    baro_m: F64  # (B, T)
    velocity: F64  # (B, T, 3) inertial velocity

    @property
    def sigma(self) -> F64:
        """(B,) the range sigma the estimators weight with."""
        return np.maximum(self.k, SIGMA_FLOOR_M)

    def one_way(self) -> F64:
        return self.distance[None] + self.bias_m[..., None]

    def two_way(self) -> F64:
        return np.broadcast_to(self.distance[None], self.anchors.shape[:-1])


def _bias(setup: Setup, seed: int, t: F64) -> F64:
    clock = ClockModel(setup.clock, seed, setup.clock_faults, (float(t[0]), float(t[-1]) + 1.0))
    return np.array([clock.bias_m(float(x)) for x in t])


def draw(truth: FlightTruth, setup: Setup, k: float, model: ErrorModel, k_index: int = 0) -> Draws:
    """``setup.seeds`` draws of one k and error model over ``truth``."""
    leader, members = truth.position[:, 0], truth.position[:, 1:]
    t_n, n = members.shape[:2]
    dt = float(truth.t_s[1] - truth.t_s[0]) if t_n > 1 else 1.0
    m_index = ERROR_MODELS.index(model)
    anchors, bias, baro, vel = [], [], [], []
    clock_ideal = setup.clock.allan == (0.0, 0.0) and not setup.clock_faults
    base_bias = _bias(setup, setup.seed, truth.t_s) if clock_ideal else None
    for s in range(setup.seeds):
        rng = navigation_study_rng(setup.seed, k_index, m_index, s)
        anchors.append(members + draw_errors(rng, k, model, t_n, n))
        baro.append(truth.geodetic[:, 0, 2] + setup.baro_sigma_m * rng.standard_normal(t_n))
        c = setup.inertial
        u = c.draw_bias(rng, (3, t_n), dt).T
        noise = c.velocity_sigma_mps * rng.standard_normal((t_n, 3))
        vel.append(truth.velocity[:, 0] + u + noise)
        bias.append(base_bias if base_bias is not None else _bias(setup, setup.seed + s, truth.t_s))
    return Draws(
        truth=truth,
        k=np.full(setup.seeds, float(k)),
        anchors=np.stack(anchors),
        distance=np.linalg.norm(members - leader[:, None], axis=-1),
        bias_m=np.stack(bias),
        baro_m=np.stack(baro),
        velocity=np.stack(vel),
    )


@dataclass(frozen=True)
class Estimate:
    """Positions (B, T, 3) ECEF and their covariance (B, T, 3, 3) of one configuration."""

    position: F64
    covariance: F64
    nis: F64 | None = None  # (B, T) the filter's summed NIS per epoch
    nis_dof: F64 | None = None  # (B, T) its degrees of freedom


def height_starts(anchors: F64, rho: F64, baro: F64, *, one_way: bool) -> list[F64]:
    """Least squares starts for epochs (N, n): the closed form moved to the baro's height
    and the members' centre (one-way); the members' centre (two-way)."""
    centre = anchors.mean(axis=1)
    if not one_way:
        return [np.concatenate([centre, np.zeros((len(rho), 1))], axis=-1)]
    cf = solve_fix(anchors, rho, method="closed_form")
    return [
        start_at_height(cf.position, cf.bias, baro, centre),
        centre_start(anchors, rho, baro, with_bias=True),
    ]


def measurements(
    d: Draws, config: NavConfig, setup: Setup, epoch: int | None = None
) -> Measurements:
    """The draws' measurements as the estimators take them: every draw and epoch
    (B * T rows), or the B draws of one ``epoch``."""
    t_n, n = d.anchors.shape[1:3]
    one_way = config.ranging == "one_way"
    rho = d.one_way() if one_way else d.two_way()
    if epoch is None:
        anchors = d.anchors.reshape(-1, n, 3)
        ranges = rho.reshape(-1, n)
        sigma = np.repeat(d.sigma, t_n)[:, None] * np.ones(n)
        height = d.baro_m.reshape(-1)
    else:
        anchors, ranges = d.anchors[:, epoch], np.ascontiguousarray(rho[:, epoch])
        sigma = d.sigma[:, None] * np.ones(n)
        height = d.baro_m[:, epoch]
    baro_sigma = setup.baro_sigma_m if config.baro else math.inf
    return Measurements(config.mode, anchors, ranges, sigma, height, baro_sigma)


def _snapshot(d: Draws, config: NavConfig, setup: Setup) -> Estimate:
    """Every draw and epoch at once through the method's batch path (the leader's
    per-frame path is the same code on one epoch: tests/test_estimators.py)."""
    b_n, t_n = d.anchors.shape[:2]
    estimator = config.estimator_for(setup)
    assert isinstance(estimator, Snapshot | WlsBaro)
    fix = estimator.solve(measurements(d, config, setup))
    cov = fix.covariance[..., :3, :3]
    return Estimate(fix.position.reshape(b_n, t_n, 3), cov.reshape(b_n, t_n, 3, 3))


def _filter(
    d: Draws, config: NavConfig, setup: Setup, present: NDArray[np.bool_] | None = None
) -> Estimate:
    """The flown filter, B draws at once: started from the first epoch's wls_baro fix,
    then one step an epoch (every range, the baro and the inertial velocity at it)."""
    b_n, t_n, n = d.anchors.shape[:3]
    t = d.truth.t_s
    ekf = config.estimator_for(setup)
    assert isinstance(ekf, EkfEstimator)
    first = ekf.snapshot.solve(measurements(d, config, setup, 0))
    ekf.start(first, d.velocity[:, 0], float(t[0]), config.mode)
    assert ekf.filter is not None
    have = np.ones((t_n, n), dtype=bool) if present is None else present
    out_p = np.empty((b_n, t_n, 3))
    out_c = np.empty((b_n, t_n, 3, 3))
    nis = np.zeros((b_n, t_n))
    dof = np.zeros((b_n, t_n))
    out_p[:, 0] = ekf.filter.position
    out_c[:, 0] = ekf.filter.position_cov
    for i in range(1, t_n):
        m = measurements(d, config, setup, i)
        step = ekf.step(
            config.mode, m.anchors, m.ranges, m.sigma, np.full((b_n, n), t[i]), m.height_m,
            m.baro_sigma_m, d.velocity[:, i], present=have[i],
        )  # fmt: skip
        out_p[:, i] = step.position
        out_c[:, i] = step.covariance[:, :3, :3]
        nis[:, i], dof[:, i] = step.nis, step.dof
    return Estimate(out_p, out_c, nis, dof)


def estimate(
    d: Draws, config: NavConfig, setup: Setup, present: NDArray[np.bool_] | None = None
) -> Estimate:
    """Run one configuration's estimator on the draws. ``present`` (T, n): ranges heard."""
    if config.estimator == "ekf":
        return _filter(d, config, setup, present)
    return _snapshot(d, config, setup)
