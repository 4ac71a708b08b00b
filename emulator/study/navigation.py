"""The navigation study: configuration by configuration, against the Cramér-Rao bound.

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
height-aided least squares (:func:`emulator.fix.height.height_aided`, also
for two-way ranges with and without a baro) and the extended Kalman filter
(:mod:`emulator.fix.ekf`), stepped at every epoch with one scalar update
per range, the baro and the inertial velocity. The bound of a snapshot is
its measurement set's CRLB at the true geometry (:mod:`emulator.fix.bounds`);
the filter is compared with its own covariance (NEES) and with the snapshot
bound of the same measurements (how much the filter gains).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig, InertialConfig
from emulator.devices.fault_plan import ClockStep, Fault
from emulator.devices.inertial import gauss_markov
from emulator.devices.navigation import ERROR_MODELS, ErrorModel, draw_errors
from emulator.devices.streams import navigation_study_rng
from emulator.fix import solve_fix
from emulator.fix.api import Estimator
from emulator.fix.bounds import Configuration, Ranging, enu_sigma
from emulator.fix.builtin import EkfEstimator, Measurements, Settings, Snapshot, WlsBaro
from emulator.fix.ekf import EkfConfig
from emulator.fix.height import centre_start, start_at_height
from emulator.fix.integrity import DEFAULT_FALSE_ALARM, MIN_DOF_EXCLUSION, raim
from emulator.fix.registry import build
from emulator.truth.geodesy import enu_rotation
from emulator.truth.trajectory import FlightTruth
from protocol.ranging import RangingMode

__all__ = [
    "CONFIGURATIONS",
    "STUDY_INERTIAL",
    "Draws",
    "NavConfig",
    "NavRow",
    "Recovery",
    "Setup",
    "draw",
    "estimate",
    "integrity_rates",
    "markdown",
    "recovery",
    "run_all",
    "run_study",
    "steps",
    "targets",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
Formation = Literal["paper", "leader-centred"]

#: The inertial sensor the study's filter uses: an air-data aided unit of a
#: few cm/s (MEMS tactical grade); the scenario's default is exact.
STUDY_INERTIAL = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)
#: A range's weight never exceeds that of this sigma, m (k = 0).
SIGMA_FLOOR_M = 0.01
#: The snapshot-versus-bound comparison keeps epochs whose horizontal bound is below this, m.
BOUND_LIMIT_M = 10.0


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
        u = gauss_markov(rng, (3, t_n), c.bias_sigma_mps, c.bias_tau_s, dt).T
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


def _starts(anchors: F64, rho: F64, baro: F64, *, one_way: bool) -> list[F64]:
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


@dataclass(frozen=True)
class NavRow:
    """One configuration at one k and error model, over all draws and epochs."""

    configuration: str
    k: float
    model: str
    draws: int
    epochs: int
    mean_3d_m: float
    rms_3d_m: float
    p95_3d_m: float
    mean_h_m: float
    rms_h_m: float
    p95_h_m: float
    #: the horizontal bound (RMS over epochs) of the measurement set, snapshot CRLB
    bound_h_m: float
    #: RMS over bound where the bound is below BOUND_LIMIT_M (NaN where it never is)
    rms_over_bound: float
    epochs_under_limit: float
    #: the estimator's own horizontal sigma (RMS over epochs), and its mean NEES (3 dof)
    sigma_h_m: float
    nees: float
    #: fraction of epochs whose draw-averaged NEES lies in its 95% chi-square band
    nees_in_band: float
    #: the filter's normalised innovations squared per degree of freedom (1 when
    #: consistent; NaN for a snapshot, which has no innovations)
    nis_per_dof: float = math.nan

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _enu(truth: FlightTruth) -> F64:
    return enu_rotation(truth.position[:, 0])  # (T, 3, 3) rows east, north, up


def _nees(err: F64, cov: F64) -> F64:
    """e' P^-1 e per epoch; NaN where P is not finite or not positive definite."""
    good = np.all(np.isfinite(cov), axis=(-2, -1))
    safe = np.where(good[..., None, None], cov, np.eye(3))
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        w, v = np.linalg.eigh(safe)
        proj = np.einsum("...ji,...j->...i", v, err)
        out = np.sum(proj**2 / w, axis=-1)
    return np.asarray(np.where(good & np.all(w > 0.0, axis=-1), out, np.nan))


def score(d: Draws, config: NavConfig, setup: Setup, est: Estimate, model: str) -> NavRow:
    """The row of one configuration's estimate (every draw of ``d`` has the same k)."""
    truth = d.truth
    rot = _enu(truth)
    err = est.position - truth.position[None, :, 0]
    e = np.einsum("tij,btj->bti", rot, err)
    n3 = np.linalg.norm(e, axis=-1)
    nh = np.linalg.norm(e[..., :2], axis=-1)
    k = float(d.k[0])
    bound = enu_sigma(
        truth.position[:, 1:],
        truth.position[:, 0],
        config.bound(setup.baro_sigma_m),
        max(k, SIGMA_FLOOR_M),
    )
    bh = np.sqrt(bound[:, 0] ** 2 + bound[:, 1] ** 2)  # (T,)
    under = bh < BOUND_LIMIT_M
    ratio = math.nan
    if np.any(under):
        ratio = float(np.sqrt(np.mean(nh[:, under] ** 2)) / np.sqrt(np.mean(bh[under] ** 2)))
    cov_enu = np.einsum("tij,btjk,tlk->btil", rot, est.covariance, rot)
    with np.errstate(invalid="ignore"):
        sig_h = np.sqrt(cov_enu[..., 0, 0] + cov_enu[..., 1, 1])
    nees = _nees(err, est.covariance)
    b_n = err.shape[0]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * b_n) / b_n
    avg = np.mean(nees, axis=0)
    return NavRow(
        configuration=config.name,
        k=k,
        model=model,
        draws=b_n,
        epochs=err.shape[1],
        mean_3d_m=float(n3.mean()),
        rms_3d_m=float(np.sqrt(np.mean(n3**2))),
        p95_3d_m=float(np.quantile(n3, 0.95)),
        mean_h_m=float(nh.mean()),
        rms_h_m=float(np.sqrt(np.mean(nh**2))),
        p95_h_m=float(np.quantile(nh, 0.95)),
        bound_h_m=float(np.sqrt(np.mean(bh**2))),
        rms_over_bound=ratio,
        epochs_under_limit=float(np.mean(under)),
        sigma_h_m=float(np.sqrt(np.nanmean(sig_h**2))),
        nees=float(np.nanmean(nees)),
        nees_in_band=float(np.mean((avg >= lo) & (avg <= hi))),
        nis_per_dof=(
            math.nan
            if est.nis is None or est.nis_dof is None
            else float(np.nansum(est.nis) / np.sum(est.nis_dof))
        ),
    )


def run_study(
    truths: dict[Formation, FlightTruth],
    ks: Sequence[float],
    models: Sequence[ErrorModel],
    setup: Setup,
    configs: Sequence[NavConfig] = CONFIGURATIONS,
    progress: Callable[[int], None] | None = None,
) -> list[NavRow]:
    """Every configuration at every k and error model. ``progress`` after each one."""
    for k in ks:
        if not (math.isfinite(k) and k >= 0.0):
            raise ValueError(f"k must be a finite number >= 0, got {k}")
    rows: list[NavRow] = []
    cache: dict[tuple[Formation, int, str], Draws] = {}
    for config in configs:
        truth = truths[config.formation]
        for ik, k in enumerate(ks):
            for model in models:
                key = (config.formation, ik, model)
                if key not in cache:
                    cache[key] = draw(truth, setup, k, model, ik)
                d = cache[key]
                row = score(d, config, setup, estimate(d, config, setup), model)
                rows.append(row)
                log.info("%s k=%g %s: rms_h %.3g m", config.name, k, model, row.rms_h_m)
                if progress is not None:
                    progress(1)
    return rows


# -- integrity -------------------------------------------------------------------------


@dataclass(frozen=True)
class IntegrityRates:
    """A snapshot configuration's residual test over fault-free and faulty draws."""

    configuration: str
    k: float
    fault: str
    dof: int
    false_alarm_configured: float
    false_alarm_rate: float
    detection_rate: float
    #: of the detected epochs, those that excluded the faulty member (NaN: no exclusion possible)
    correct_exclusion_rate: float

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _raim(
    d: Draws, config: NavConfig, setup: Setup, rho: F64, anchors: F64
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.bool_], int]:
    t_n, n = anchors.shape[1:3]
    a = anchors.reshape(-1, n, 3)
    r = rho.reshape(-1, n)
    sigma = np.repeat(d.sigma, t_n)[:, None] * np.ones(n)
    one_way = config.ranging == "one_way"
    baro = d.baro_m.reshape(-1)
    start, *more = _starts(a, r, baro, one_way=one_way)
    res = raim(
        a,
        r,
        baro,
        sigma_range_m=sigma,
        sigma_height_m=setup.baro_sigma_m if config.baro else math.inf,
        start=start,
        with_bias=one_way,
        false_alarm=setup.false_alarm,
        more_starts=more,
    )
    return res.alarm, res.excluded, res.unresolved, res.dof


def integrity_rates(
    d: Draws, config: NavConfig, setup: Setup, sigmas: float = 10.0
) -> list[IntegrityRates]:
    """False alarms on ``d``; then a ``sigmas``-sigma fault on one member per draw.

    Two faults, each on member ``draw mod n`` for the whole flight: a meaconer
    (a range bias of sigmas * k) and a false position (the reported position
    moved by sigmas * k along the leader-member line, away from the leader).
    """
    one_way = config.ranging == "one_way"
    rho = d.one_way() if one_way else np.array(d.two_way())
    b_n, t_n, n = d.anchors.shape[:3]
    alarm, _, _, dof = _raim(d, config, setup, rho, d.anchors)
    k = float(d.k[0])
    out = []
    faulty = np.arange(b_n) % n
    for fault in ("meaconer", "false position"):
        r = rho.copy()
        a = d.anchors.copy()
        size = sigmas * max(k, SIGMA_FLOOR_M)
        for b in range(b_n):
            j = faulty[b]
            if fault == "meaconer":
                r[b, :, j] += size
            else:
                los = a[b, :, j] - d.truth.position[:, 0]
                a[b, :, j] += size * los / np.linalg.norm(los, axis=-1, keepdims=True)
        f_alarm, f_excl, _, _ = _raim(d, config, setup, r, a)
        f_alarm = f_alarm.reshape(b_n, t_n)
        f_excl = f_excl.reshape(b_n, t_n)
        detected = f_alarm.sum()
        correct = (f_excl == faulty[:, None]) & f_alarm
        out.append(
            IntegrityRates(
                configuration=config.name,
                k=k,
                fault=fault,
                dof=dof,
                false_alarm_configured=setup.false_alarm,
                false_alarm_rate=float(np.mean(alarm)),
                detection_rate=float(np.mean(f_alarm)),
                correct_exclusion_rate=(
                    float(correct.sum() / detected)
                    if dof >= MIN_DOF_EXCLUSION and detected
                    else math.nan
                ),
            )
        )
    return out


# -- recovery ------------------------------------------------------------------------


@dataclass(frozen=True)
class Recovery:
    """How long the filter takes to come back after an event.

    Paired with the same draws without the event (common random numbers):
    the excess error is the draw-RMS of the distance between the two runs'
    positions; the filter is back once it stays below 10% of its steady
    error (the event-free run's draw-RMS 3D error over the window).
    """

    configuration: str
    event: str
    at_s: float
    steady_m: float
    peak_excess_m: float
    recovered_after_s: float  # from the event's end; NaN: not within the run

    def to_dict(self) -> dict[str, float | str]:
        return asdict(self)


#: Back when the excess error stays below this fraction of the steady error.
RECOVERED_FRACTION = 0.1


def _recovered_after(t: F64, excess: F64, limit: float, end_s: float) -> float:
    """Seconds after ``end_s`` from which ``excess`` stays below ``limit``."""
    bad = (t >= end_s) & (excess > limit)
    if not np.any(bad):
        return 0.0
    i = int(np.nonzero(bad)[0][-1])
    if i == len(t) - 1:
        return math.nan
    return float(t[i + 1]) - end_s


def recovery(
    truth: FlightTruth, config: NavConfig, setup: Setup, k: float, event: str, at_s: float
) -> Recovery:
    """The filter through a 1 us clock step (``clock_step``) or a 10 s outage (``outage``)."""
    t = truth.t_s
    n = truth.position.shape[1] - 1
    present = None
    end_s = at_s
    clean_draws = draw(truth, setup, k, "white")
    hit = setup
    if event == "clock_step":
        hit = replace(setup, clock_faults=(ClockStep(start_s=at_s, step_s=1e-6),))
    elif event == "outage":
        end_s = at_s + 10.0
        present = np.ones((len(t), n), dtype=bool)
        present[(t >= at_s) & (t < end_s), 0] = False
    else:
        raise ValueError(f"event: expected clock_step or outage, got {event!r}")
    clean = estimate(clean_draws, config, setup)
    hit_draws = draw(truth, hit, k, "white") if hit is not setup else clean_draws
    ev = estimate(hit_draws, config, hit, present)
    err = np.linalg.norm(clean.position - truth.position[None, :, 0], axis=-1)
    steady = float(np.sqrt(np.mean(err[:, t >= at_s - 30.0] ** 2)))
    excess = np.sqrt(np.mean(np.sum((ev.position - clean.position) ** 2, axis=-1), axis=0))
    after = t >= at_s
    return Recovery(
        configuration=config.name,
        event=event,
        at_s=at_s,
        steady_m=steady,
        peak_excess_m=float(np.max(excess[after])),
        recovered_after_s=_recovered_after(t, excess, RECOVERED_FRACTION * steady, end_s),
    )


# -- the targets ----------------------------------------------------------------


#: The issue's targets (NAVIGATION.md): snapshot RMS within this of its bound
BOUND_TOLERANCE = 0.10
#: at k = 0.5 the best configuration with a baro: horizontal RMS and 3D mean, m
K_PAPER, TARGET_H_RMS_M, TARGET_MEAN_M = 0.5, 0.5, 0.87
#: at k = 3: its 3D mean, m (the paper's claimed 0.87 m and 5.22 m)
K_PAPER_HIGH, TARGET_MEAN_HIGH_M = 3.0, 5.22
NEES_IN_BAND = 0.95
RECOVERY_S = 5.0
DETECTION, FALSE_ALARM_FACTOR, EXCLUSION = 0.99, 2.0, 0.95


@dataclass(frozen=True)
class Target:
    """One target of the study, its measured figure and whether it is met."""

    name: str
    measured: str
    met: bool

    def to_dict(self) -> dict[str, str | bool]:
        return asdict(self)


def targets(
    rows: Sequence[NavRow],
    integrity: Sequence[IntegrityRates],
    recoveries: Sequence[Recovery],
) -> list[Target]:
    """The targets of NAVIGATION.md, each with its measured figure."""
    out: list[Target] = []
    for r in rows:
        if not r.configuration.startswith("EKF") and math.isfinite(r.rms_over_bound):
            out.append(
                Target(
                    f"{r.configuration}, k {r.k:g} {r.model}: horizontal RMS within 10% of the "
                    f"CRLB where it is < {BOUND_LIMIT_M:g} m",
                    f"RMS / bound {r.rms_over_bound:.3f} over {100 * r.epochs_under_limit:.0f}% "
                    "of the epochs",
                    abs(r.rms_over_bound - 1.0) <= BOUND_TOLERANCE,
                )
            )
    for k, model_rows in _by_k(rows).items():
        if k not in (K_PAPER, K_PAPER_HIGH):
            continue
        for model, group in model_rows.items():
            baro = [r for r in group if "baro" in r.configuration]
            if not baro:
                continue
            best = min(baro, key=lambda r: r.mean_3d_m)
            if k == K_PAPER:
                out.append(
                    Target(
                        f"best with baro, k 0.5 {model}: horizontal RMS <= 0.5 m, "
                        "3D mean <= 0.87 m",
                        f"{best.configuration}: horizontal RMS {best.rms_h_m:.3f} m, "
                        f"3D mean {best.mean_3d_m:.3f} m",
                        best.rms_h_m <= TARGET_H_RMS_M and best.mean_3d_m <= TARGET_MEAN_M,
                    )
                )
            else:
                out.append(
                    Target(
                        f"best with baro, k 3 {model}: 3D mean <= 5.22 m",
                        f"{best.configuration}: 3D mean {best.mean_3d_m:.3f} m",
                        best.mean_3d_m <= TARGET_MEAN_HIGH_M,
                    )
                )
    for r in rows:
        if r.configuration.startswith("EKF"):
            out.append(
                Target(
                    f"{r.configuration}, k {r.k:g} {r.model}: NEES in its 95% band over the flight",
                    f"{100 * r.nees_in_band:.1f}% of epochs in band, "
                    f"mean NEES {r.nees:.2f} (3 dof)",
                    r.nees_in_band >= NEES_IN_BAND,
                )
            )
    for rec in recoveries:
        out.append(
            Target(
                f"{rec.configuration}: back to its steady error < 5 s after a {rec.event}",
                f"{rec.recovered_after_s:.1f} s "
                f"(steady {rec.steady_m:.3f} m, peak excess {rec.peak_excess_m:.3f} m)",
                math.isfinite(rec.recovered_after_s) and rec.recovered_after_s < RECOVERY_S,
            )
        )
    for i in integrity:
        out.append(
            Target(
                f"integrity {i.configuration}, k {i.k:g}, {i.fault}: detection >= 99%, false "
                "alarms <= 2x configured, correct exclusion >= 95%",
                f"detection {100 * i.detection_rate:.2f}%, false alarms "
                f"{i.false_alarm_rate:.2e} (configured {i.false_alarm_configured:.0e}), "
                f"exclusion {_pct(i.correct_exclusion_rate)} (dof {i.dof})",
                i.detection_rate >= DETECTION
                and i.false_alarm_rate <= FALSE_ALARM_FACTOR * i.false_alarm_configured
                and i.correct_exclusion_rate >= EXCLUSION,
            )
        )
    return out


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f}%"


def _by_k(rows: Sequence[NavRow]) -> dict[float, dict[str, list[NavRow]]]:
    out: dict[float, dict[str, list[NavRow]]] = {}
    for r in rows:
        out.setdefault(r.k, {}).setdefault(r.model, []).append(r)
    return out


#: The study's integrity runs: the snapshot configurations with a redundancy.
INTEGRITY_CONFIGS = (
    "one-way + baro",
    "two-way + baro",
    "leader-centred one-way + baro",
    "leader-centred two-way + baro",
)
#: Its epochs: one in ``INTEGRITY_EVERY`` of the study's (epochs are independent).
INTEGRITY_EVERY = 10
#: The recovery runs: the filters through a clock step and an outage, at these times, s.
RECOVERY_EVENTS = (("clock_step", 300.0), ("outage", 600.0))
#: the window of the flight each recovery run flies: before and after the event, s
RECOVERY_WINDOW_S = (120.0, 60.0)


def _window(truth: FlightTruth, t0: float, t1: float, every: int = 1) -> FlightTruth:
    m = np.nonzero((truth.t_s >= t0) & (truth.t_s <= t1))[0][::every]
    return replace(
        truth,
        t_s=truth.t_s[m],
        position=truth.position[m],
        velocity=truth.velocity[m],
        geodetic=truth.geodetic[m],
        segment=truth.segment[m],
    )


def run_all(
    truths: dict[Formation, FlightTruth],
    ks: Sequence[float],
    models: Sequence[ErrorModel],
    setup: Setup,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[NavRow], list[IntegrityRates], list[Recovery], list[Target]]:
    """The whole study: the table, integrity, recovery, and the targets measured on them.

    ``progress`` counts steps: one per table row, integrity run and recovery run
    (:func:`steps`).
    """
    rows = run_study(truths, ks, models, setup, progress=progress)
    by_name = {c.name: c for c in CONFIGURATIONS}
    integrity: list[IntegrityRates] = []
    for name in INTEGRITY_CONFIGS:
        config = by_name[name]
        t = truths[config.formation]
        sparse = _window(t, float(t.t_s[0]), float(t.t_s[-1]), INTEGRITY_EVERY)
        for ik, k in enumerate(ks):
            if k > 0.0:
                integrity += integrity_rates(draw(sparse, setup, k, "white", ik), config, setup)
            if progress is not None:
                progress(1)
    recoveries: list[Recovery] = []
    k_rec = K_PAPER if K_PAPER in ks else max(ks)
    for config in (c for c in CONFIGURATIONS if c.estimator == "ekf"):
        t = truths[config.formation]
        for event, at_s in RECOVERY_EVENTS:
            before, after = RECOVERY_WINDOW_S
            if t.t_s[0] <= at_s - before and at_s + after <= t.t_s[-1]:
                piece = _window(t, at_s - before, at_s + after)
                recoveries.append(recovery(piece, config, setup, k_rec, event, at_s))
            if progress is not None:
                progress(1)
    return rows, integrity, recoveries, targets(rows, integrity, recoveries)


def steps(ks: Sequence[float], models: Sequence[ErrorModel]) -> int:
    """The number of progress steps of :func:`run_all`."""
    n_ekf = sum(1 for c in CONFIGURATIONS if c.estimator == "ekf")
    return (
        len(CONFIGURATIONS) * len(ks) * len(models)
        + len(INTEGRITY_CONFIGS) * len(ks)
        + n_ekf * len(RECOVERY_EVENTS)
    )


# -- the study as Markdown (docs/NAVIGATION.md) --------------------------------------------


def _f(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.3g}"


def markdown(doc: dict[str, object]) -> str:
    """The study's JSON document as Markdown tables: the rows, integrity, recovery, targets."""
    rows = doc["rows"]
    assert isinstance(rows, list)
    out = [
        f"Command: `{doc['command']}` ({doc['seeds']} seeds, {doc['rate_hz']} epochs/s, "
        f"seed {doc['seed']}).",
        "",
        "| configuration | k | model | 3D mean | 3D RMS | 3D p95 | h mean | h RMS | h p95 "
        "| h bound | RMS/bound | sigma_h | NEES | NIS/dof |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['configuration']} | {r['k']:g} | {r['model']} | "
            + " | ".join(
                _f(float(r.get(key, math.nan)))
                for key in (
                    "mean_3d_m", "rms_3d_m", "p95_3d_m", "mean_h_m", "rms_h_m", "p95_h_m",
                    "bound_h_m", "rms_over_bound", "sigma_h_m", "nees", "nis_per_dof",
                )
            )
            + " |"
        )  # fmt: skip
    integrity = doc["integrity"]
    assert isinstance(integrity, list)
    out += [
        "",
        "| integrity: configuration | k | fault | dof | false alarms (configured) | detection "
        "| correct exclusion |",
        "|---|---|---|---|---|---|---|",
    ]
    for i in integrity:
        excl = float(i["correct_exclusion_rate"])
        out.append(
            f"| {i['configuration']} | {i['k']:g} | {i['fault']} | {i['dof']} | "
            f"{float(i['false_alarm_rate']):.2e} ({float(i['false_alarm_configured']):.0e}) | "
            f"{100 * float(i['detection_rate']):.2f}% | {_pct(excl)} |"
        )
    recoveries = doc["recovery"]
    assert isinstance(recoveries, list)
    out += [
        "",
        "| recovery: configuration | event | at, s | steady 3D RMS, m | peak excess, m "
        "| back after, s |",
        "|---|---|---|---|---|---|",
    ]
    for rec in recoveries:
        out.append(
            f"| {rec['configuration']} | {rec['event']} | {float(rec['at_s']):g} | "
            f"{float(rec['steady_m']):.3f} | {float(rec['peak_excess_m']):.3f} | "
            f"{_f(float(rec['recovered_after_s']))} |"
        )
    tgts = doc["targets"]
    assert isinstance(tgts, list)
    out += ["", "| target | measured | met |", "|---|---|---|"]
    for t in tgts:
        out.append(f"| {t['name']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |")
    return "\n".join(out) + "\n"
