"""Every fix method by name: the built-ins, and plug-ins through the same door.

``[fix] method`` (or ``--method``, a campaign's grid, a replay) names one of
:data:`BUILTIN` or a plug-in, ``package.module:Class`` or the name of an entry
point in the group :data:`ENTRY_POINT_GROUP`. :func:`resolve` finds it,
:func:`check` says whether a scenario can run it (one error, worded once,
wherever the name came from) and :func:`build` makes the object the leader,
replay and the study drive (:mod:`emulator.fix.api`).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from emulator.fix.api import Estimator, Needs
from emulator.fix.builtin import EkfEstimator, Settings, Snapshot, WlsBaro
from emulator.fix.coop_filter import DistributedFilter, FilterStart
from emulator.fix.network import CooperativeEstimator, MotionModel
from emulator.fix.solve import SnapshotMethod

__all__ = [
    "BUILTIN",
    "COOPERATIVE",
    "DEFAULT_METHOD",
    "ENTRY_POINT_GROUP",
    "SENSORS",
    "CoopSpec",
    "MethodError",
    "Spec",
    "build",
    "build_cooperative",
    "check",
    "describe",
    "names",
    "resolve",
    "syntax_error",
]

#: The default everywhere: on the paper's geometry least squares slides along the
#: valley of the merged roots (docs/NAVIGATION.md, "Why closed_form and not wls").
DEFAULT_METHOD = "closed_form"
#: Installed packages may offer estimators under this entry-point group.
ENTRY_POINT_GROUP = "telemetric_sitl.estimators"
#: The leader's sensors a scenario fits today (both always: emulator.devices).
SENSORS = ("baro", "inertial")

_SPEC = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")

Factory = Callable[[Settings, Mapping[str, object]], Estimator]


class MethodError(ValueError):
    """A method that does not exist, cannot be loaded, or cannot run in this scenario."""


@dataclass(frozen=True)
class Spec:
    """One method: its name, what it needs, how it is built."""

    name: str
    needs: Needs
    summary: str
    factory: Factory
    builtin: bool = True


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
    Spec("paper", Snapshot.needs, "the paper's closed form (eq. 7-33), Earth-radius root test",
         _snapshot("paper")),
    Spec("closed_form", Snapshot.needs, "the closed form, centred, root by prior or geometry",
         _snapshot("closed_form")),
    Spec("wls", Snapshot.needs, "weighted least squares of the ranges (Gauss-Newton)",
         _snapshot("wls")),
    Spec("wls_baro", WlsBaro.needs, "height-aided least squares with the baro, residual test",
         _wls_baro),
    Spec("ekf", EkfEstimator.needs, "extended Kalman filter: ranges, baro, inertial velocity",
         _ekf),
)  # fmt: skip
REGISTRY: Mapping[str, Spec] = MappingProxyType({s.name: s for s in _BUILTINS})
#: The built-in methods' names, in the order the docs list them.
BUILTIN: tuple[str, ...] = tuple(REGISTRY)


def names() -> tuple[str, ...]:
    """The built-ins, then the installed entry points' names."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return (*BUILTIN, *sorted(ep.name for ep in eps if ep.name not in REGISTRY))


def syntax_error(method: str) -> str | None:
    """Why ``method`` cannot name a method at all (None: it may), without importing it."""
    if method in REGISTRY or _SPEC.fullmatch(method) is not None:
        return None
    if method in names():
        return None
    return f"expected one of {', '.join(names())} or package.module:Class, got {method!r}"


def _plugin(spec: str, target: str) -> Spec:
    module_name, _, name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise MethodError(f"method {spec!r}: cannot import {module_name}: {exc}") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise MethodError(f"method {spec!r}: {module_name} has no {name}")
    if not inspect.isclass(cls):  # os:system, sys:exit: never called
        what = type(cls).__name__
        raise MethodError(f"method {spec!r}: {name} is a {what}, not an estimator class")
    if not callable(getattr(cls, "fix", None)):
        raise MethodError(f"method {spec!r}: {name} has no fix(frame) method")
    needs = getattr(cls, "needs", Needs())
    if not isinstance(needs, Needs):
        raise MethodError(f"method {spec!r}: {name}.needs is not an emulator.fix.api.Needs")

    def make(settings: Settings, options: Mapping[str, object]) -> Estimator:
        try:
            estimator = cls(**options)
        except TypeError as exc:
            raise MethodError(
                f"method {spec!r}: [fix.options] do not build {name}: {exc}"
            ) from None
        if not isinstance(estimator, Estimator):
            raise MethodError(f"method {spec!r}: {name}(...) has no fix(frame) method")
        return estimator

    doc = (cls.__doc__ or "").strip().splitlines()
    return Spec(spec, needs, doc[0] if doc else "", make, builtin=False)


def resolve(method: str) -> Spec:
    """The method named ``method``: a built-in, a ``package.module:Class``, an entry point."""
    if method in REGISTRY:
        return REGISTRY[method]
    if _SPEC.fullmatch(method) is not None:
        return _plugin(method, method)
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == method:
            return _plugin(method, ep.value)
    raise MethodError(f"method: {syntax_error(method)}")


def check(method: str, mode: Any, sensors: Sequence[str] = SENSORS) -> Spec:
    """The method, when a scenario ranging in ``mode`` with ``sensors`` can run it; else a
    MethodError that names the method and what is missing (the one wording)."""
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
    return spec, spec.factory(settings or Settings(), options or {})


def describe() -> list[tuple[str, str, str]]:
    """(name, ranging modes, summary) of every method, for docs and ``--help``."""
    out = []
    for name in names():
        spec = resolve(name)
        modes = ", ".join(m.value for m in sorted(spec.needs.modes, key=lambda m: m.value))
        out.append((name, modes, spec.summary))
    return out


# -- the cooperative methods: every UAV's position from every pair's range ------------


CoopFactory = Callable[
    [MotionModel, FilterStart | None, Mapping[str, object]], CooperativeEstimator
]


@dataclass(frozen=True)
class CoopSpec:
    """One cooperative method (emulator.fix.network): its name, how it is built, and
    whether one object steps a batch of formations at once (the study's seeds)."""

    name: str
    summary: str
    factory: CoopFactory
    batched: bool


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
        motion: MotionModel, start: FilterStart | None, options: Mapping[str, object]
    ) -> CooperativeEstimator:
        _options(name, options, {})
        return DistributedFilter(motion, intersection=intersection, start=start)

    return make


def _coop_smoother(
    motion: MotionModel, start: FilterStart | None, options: Mapping[str, object]
) -> CooperativeEstimator:
    from emulator.fix.coop_graph import FactorGraphSmoother  # GTSAM: only when asked for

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
    CoopSpec("coop_smoother", "centralised: a sliding-window factor graph (GTSAM iSAM2)",
             _coop_smoother, batched=False),
    CoopSpec("coop_ci", "distributed: each UAV's filter, covariance intersection",
             _coop_ci(True), batched=True),
    CoopSpec("coop_naive", "distributed, neighbours taken as independent (overconfident)",
             _coop_ci(False), batched=True),
)  # fmt: skip
#: Every cooperative method by name.
COOPERATIVE: Mapping[str, CoopSpec] = MappingProxyType({s.name: s for s in _COOPERATIVE})


def build_cooperative(
    method: str,
    motion: MotionModel | None = None,
    start: FilterStart | None = None,
    options: Mapping[str, object] | None = None,
) -> tuple[CoopSpec, CooperativeEstimator]:
    """The cooperative method named ``method`` and a new estimator of it."""
    spec = COOPERATIVE.get(method)
    if spec is None:
        raise MethodError(
            f"cooperative method: expected one of {', '.join(COOPERATIVE)}, got {method!r}"
        )
    return spec, spec.factory(motion or MotionModel(), start, options or {})
