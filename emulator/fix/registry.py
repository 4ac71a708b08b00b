"""Every estimator by name, of both kinds: the built-ins, and plug-ins through the same door.

Two kinds share one registry and one way in (aioquic's congestion/ is the
model: each algorithm one file, one registration line here):

- ``leader``: the leader's fix. ``[fix] method`` (or ``--method``, a
  campaign's grid, a replay) names one of :data:`BUILTIN`, a plug-in class
  ``package.module:Class`` or an entry point of :data:`ENTRY_POINT_GROUP`;
  :func:`check` says whether a scenario can run it and :func:`build` makes
  the object the leader, replay and the study drive (:mod:`emulator.fix.api`).
- ``cooperative``: the whole formation's positions from the ranges between
  its UAVs (:mod:`emulator.coop.network`): one of :data:`COOPERATIVE`, a
  ``package.module:Class`` or an entry point of :data:`COOPERATIVE_GROUP`;
  :func:`build_cooperative` makes it for the study and the bench, and
  ``[navigation] cooperative`` flies the member's own estimator of one that
  has it (:func:`member_estimator`).

:func:`resolve` finds either kind; a name it does not know gets the one
error text, worded once, wherever the name came from (docs/PLUGINS.md).
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

from emulator.coop.ci import DistributedFilter, FilterStart, MemberFilter
from emulator.coop.dead_reckoning import DeadReckoning
from emulator.coop.network import CooperativeEstimator, MemberEstimator
from emulator.fix.api import Estimator
from emulator.fix.config import Settings
from emulator.fix.filter.ekf_estimator import EkfEstimator
from emulator.fix.plugins import PLUGIN_NAME, load_plugin
from emulator.fix.snapshot.estimators import Snapshot
from emulator.fix.snapshot.solve import SnapshotMethod
from emulator.fix.snapshot.wls_baro import WlsBaro
from emulator.fix.spec import KIND_WORD, CoopFactory, Factory, Kind, MethodError, Spec
from emulator.models.inertial import MODELLED, InertialConfig

__all__ = [
    "BUILTIN",
    "COOPERATIVE",
    "COOPERATIVE_GROUP",
    "DEFAULT_METHOD",
    "ENTRY_POINT_GROUP",
    "NO_COOPERATION",
    "SENSORS",
    "Kind",
    "MethodError",
    "Spec",
    "build",
    "build_cooperative",
    "check",
    "check_member",
    "describe",
    "member_estimator",
    "member_methods",
    "names",
    "resolve",
    "snapshot_methods",
    "syntax_error",
]

#: The default everywhere: on the paper's geometry least squares slides along the
#: valley of the merged roots (docs/NAVIGATION.md, "Why closed_form and not wls").
DEFAULT_METHOD = "closed_form"
#: Installed packages may offer leader's estimators under this entry-point group ...
ENTRY_POINT_GROUP = "telemetric_sitl.estimators"
#: ... and cooperative ones under this one.
COOPERATIVE_GROUP = "telemetric_sitl.cooperative"
#: ``[navigation] cooperative``: no cooperation, a denied member dead-reckons.
NO_COOPERATION = "none"
_GROUP: dict[Kind, str] = {"leader": ENTRY_POINT_GROUP, "cooperative": COOPERATIVE_GROUP}
#: The leader's sensors a scenario fits today (both always: emulator.devices).
SENSORS = ("baro", "inertial")


def _no_options(name: str, options: Mapping[str, object]) -> None:
    if options:
        keys = ", ".join(sorted(options))
        raise MethodError(f"[fix.options] {keys}: the built-in method {name!r} takes no options")


def _snapshot(name: SnapshotMethod) -> Factory:
    def make(settings: Settings, options: Mapping[str, object]) -> Estimator:
        _no_options(name, options)
        return Snapshot(name)

    return make


def _wls_baro(settings: Settings, options: Mapping[str, object]) -> Estimator:
    _no_options("wls_baro", options)
    return WlsBaro(settings)


def _ekf(settings: Settings, options: Mapping[str, object]) -> Estimator:
    _no_options("ekf", options)
    return EkfEstimator(settings)


_BUILTINS = (
    Spec("paper", "leader", "the paper's closed form (eq. 7-33), Earth-radius root test",
         _snapshot("paper"), Snapshot.needs),
    Spec("closed_form", "leader", "the closed form, centred, root by prior or geometry",
         _snapshot("closed_form"), Snapshot.needs),
    Spec("wls", "leader", "weighted least squares of the ranges (Gauss-Newton)",
         _snapshot("wls"), Snapshot.needs),
    Spec("wls_baro", "leader", "height-aided least squares with the baro, residual test",
         _wls_baro, WlsBaro.needs),
    Spec("ekf", "leader", "extended Kalman filter: ranges, baro, inertial velocity",
         _ekf, EkfEstimator.needs),
)  # fmt: skip


# -- the cooperative methods: every UAV's position from every pair's range ------------


def _options(
    name: str, options: Mapping[str, object], allowed: dict[str, type]
) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in options.items():
        kind = allowed.get(key)
        if kind is None:
            keys = ", ".join(sorted(allowed)) or "none"
            raise MethodError(f"{name}: unknown option {key!r} (it takes: {keys})")
        v = value
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind):
            raise MethodError(f"{name}: option {key!r} expects a {kind.__name__}, got {value!r}")
        out[key] = v
    return out


def _coop_ci(intersection: bool) -> CoopFactory:
    name = "coop_ci" if intersection else "coop_naive"

    def make(
        motion: InertialConfig, start: FilterStart | None, options: Mapping[str, object]
    ) -> CooperativeEstimator:
        _options(name, options, {})
        return DistributedFilter(motion, intersection=intersection, start=start)

    return make


def _coop_smoother(
    motion: InertialConfig, start: FilterStart | None, options: Mapping[str, object]
) -> CooperativeEstimator:
    from emulator.coop.smoother import FactorGraphSmoother  # GTSAM: only when asked for

    opts = _options(
        "coop_smoother",
        options,
        {"window_s": float, "relinearize_threshold": float, "covariance_every": int},
    )
    try:
        return FactorGraphSmoother(motion, start=start, **opts)  # type: ignore[arg-type]
    except ValueError as exc:
        raise MethodError(f"coop_smoother: {exc}") from None


_COOPERATIVE = (
    Spec("coop_smoother", "cooperative",
         "centralised: a sliding-window factor graph (GTSAM iSAM2)", _coop_smoother),
    Spec("coop_ci", "cooperative", "distributed: each UAV's filter, covariance intersection",
         _coop_ci(True), batched=True, member=MemberFilter),
    Spec("coop_naive", "cooperative",
         "distributed, neighbours taken as independent (overconfident)", _coop_ci(False),
         batched=True),
)  # fmt: skip

_REGISTRY: dict[Kind, Mapping[str, Spec]] = {
    "leader": MappingProxyType({s.name: s for s in _BUILTINS}),
    "cooperative": MappingProxyType({s.name: s for s in _COOPERATIVE}),
}
#: The leader's built-in methods by name, in the order the docs list them.
REGISTRY: Mapping[str, Spec] = _REGISTRY["leader"]
BUILTIN: tuple[str, ...] = tuple(REGISTRY)
#: The cooperative built-ins by name.
COOPERATIVE: Mapping[str, Spec] = _REGISTRY["cooperative"]


# -- one way in for both kinds -----------------------------------------------------------


def names(kind: Kind = "leader") -> tuple[str, ...]:
    """The built-ins of ``kind``, then the installed entry points' names."""
    eps = importlib.metadata.entry_points(group=_GROUP[kind])
    builtin = _REGISTRY[kind]
    return (*builtin, *sorted(ep.name for ep in eps if ep.name not in builtin))


def syntax_error(method: str, kind: Kind = "leader") -> str | None:
    """Why ``method`` cannot name an estimator of ``kind`` at all (None: it may), without
    importing it."""
    if method in _REGISTRY[kind] or PLUGIN_NAME.fullmatch(method) is not None:
        return None
    if method in names(kind):
        return None
    return f"expected one of {', '.join(names(kind))} or package.module:Class, got {method!r}"


def resolve(method: str, kind: Kind = "leader") -> Spec:
    """The estimator of ``kind`` named ``method``: a built-in, a ``package.module:Class``,
    an entry point."""
    builtin = _REGISTRY[kind]
    if method in builtin:
        return builtin[method]
    if PLUGIN_NAME.fullmatch(method) is not None:
        return load_plugin(method, method, kind)
    for ep in importlib.metadata.entry_points(group=_GROUP[kind]):
        if ep.name == method:
            return load_plugin(method, ep.value, kind)
    raise MethodError(f"{KIND_WORD[kind]}: {syntax_error(method, kind)}")


def check(method: str, mode: Any, sensors: Sequence[str] = SENSORS) -> Spec:
    """The leader's method, when a scenario ranging in ``mode`` with ``sensors`` can run
    it; else a MethodError that names the method and what is missing (the one wording)."""
    spec = resolve(method)
    why = spec.needs.missing(mode, sensors)
    if why is not None:
        raise MethodError(f"method {method!r} cannot run here: {why}")
    return spec


def build(
    method: str,
    mode: Any,
    settings: Settings | None = None,
    options: Mapping[str, object] | None = None,
) -> tuple[Spec, Estimator]:
    """The checked method's spec and a new estimator object, built from ``options``."""
    spec = check(method, mode)
    estimator: Estimator = spec.factory(settings or Settings(), options or {})
    return spec, estimator


def build_cooperative(
    method: str,
    motion: InertialConfig | None = None,
    start: FilterStart | None = None,
    options: Mapping[str, object] | None = None,
) -> tuple[Spec, CooperativeEstimator]:
    """The cooperative method named ``method`` and a new estimator of it."""
    spec = resolve(method, "cooperative")
    estimator: CooperativeEstimator = spec.factory(motion or MODELLED, start, options or {})
    return spec, estimator


def check_member(method: str) -> Spec | None:
    """The cooperative method ``[navigation] cooperative`` names, when a member can fly it
    (None: ``"none"``); else the MethodError that says why not."""
    if method == NO_COOPERATION:
        return None
    spec = resolve(method, "cooperative")
    if spec.member is None:
        raise MethodError(
            f"cooperative method {method!r} has no member's own estimator to fly "
            f"(a member flies one of: {', '.join(member_methods())})"
        )
    return spec


def snapshot_methods() -> tuple[str, ...]:
    """The leader's built-ins that fix a frame from its ranges alone (what the k study
    runs): those that need what :class:`~emulator.fix.snapshot.estimators.Snapshot` does."""
    return tuple(s.name for s in _BUILTINS if s.needs == Snapshot.needs)


def member_methods() -> tuple[str, ...]:
    """What ``[navigation] cooperative`` takes of the built-ins: "none" and every
    cooperative method with a member's own estimator."""
    return (NO_COOPERATION, *(s.name for s in _COOPERATIVE if s.member is not None))


def member_estimator(
    method: str, motion: InertialConfig, start: Any, start_sigma_m: float
) -> MemberEstimator:
    """A member's own estimator for ``[navigation] cooperative = method``, started at
    ``start`` (3,) ECEF m with ``start_sigma_m`` per axis: dead reckoning for ``"none"``."""
    spec = check_member(method)
    if spec is None or spec.member is None:
        return DeadReckoning(motion, start, start_sigma_m)
    return spec.member(motion, start, start_sigma_m)


def describe(kind: Kind = "leader") -> list[tuple[str, str, str]]:
    """(name, ranging modes or "-", summary) of every estimator of ``kind``, for docs and
    ``--help``."""
    out = []
    for name in names(kind):
        spec = resolve(name, kind)
        modes = ", ".join(m.value for m in sorted(spec.needs.modes, key=lambda m: m.value))
        out.append((name, modes if kind == "leader" else "-", spec.summary))
    return out
