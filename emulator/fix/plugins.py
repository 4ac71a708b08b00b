"""Plug-in estimators: a class from outside the package, of either kind, checked and
wrapped in a :class:`~emulator.fix.spec.Spec` like a built-in (docs/PLUGINS.md).

A leader's plug-in has ``fix(frame)`` and may declare ``needs``; it is built
as ``cls(**options)``. A cooperative one has ``step(epoch)``, is built as
``cls(motion, start=..., **options)``, may say it is ``batched`` and may offer
``member(motion, start, start_sigma_m)``, the member's own estimator that
``[navigation] cooperative`` flies.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Mapping

from emulator.coop.ci import FilterStart
from emulator.coop.network import CooperativeEstimator
from emulator.fix.api import Estimator, Needs
from emulator.fix.config import Settings
from emulator.fix.spec import KIND_WORD, Kind, MethodError, Spec
from emulator.models.inertial import InertialConfig

__all__ = ["PLUGIN_NAME", "load_plugin"]

#: ``package.module:Class``
PLUGIN_NAME = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")


def _load_class(spec: str, target: str, kind: Kind) -> type:
    word = KIND_WORD[kind]
    module_name, _, name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise MethodError(f"{word} {spec!r}: cannot import {module_name}: {exc}") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise MethodError(f"{word} {spec!r}: {module_name} has no {name}")
    if not inspect.isclass(cls):  # os:system, sys:exit: never called
        what = type(cls).__name__
        raise MethodError(f"{word} {spec!r}: {name} is a {what}, not an estimator class")
    method = "fix" if kind == "leader" else "step"
    if not callable(getattr(cls, method, None)):
        raise MethodError(f"{word} {spec!r}: {name} has no {method}(...) method")
    return cls


def load_plugin(spec: str, target: str, kind: Kind) -> Spec:
    """The plug-in ``target`` (``package.module:Class``) named ``spec``, as a Spec."""
    cls = _load_class(spec, target, kind)
    doc = (cls.__doc__ or "").strip().splitlines()
    summary = doc[0] if doc else ""
    name = cls.__name__
    if kind == "cooperative":
        return _coop_plugin(spec, cls, summary)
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

    return Spec(spec, "leader", summary, make, needs, builtin=False)


def _coop_plugin(spec: str, cls: type, summary: str) -> Spec:
    """A cooperative plug-in: ``cls(motion, start=..., **options)`` (docs/PLUGINS.md)."""
    name = cls.__name__

    def make(
        motion: InertialConfig, start: FilterStart | None, options: Mapping[str, object]
    ) -> CooperativeEstimator:
        try:
            estimator = cls(motion, start=start, **options)
        except TypeError as exc:
            raise MethodError(
                f"cooperative method {spec!r}: its options do not build {name}: {exc}"
            ) from None
        if not isinstance(estimator, CooperativeEstimator):
            raise MethodError(f"cooperative method {spec!r}: {name}(...) has no step(epoch)")
        return estimator

    member = getattr(cls, "member", None)
    if member is not None and not callable(member):
        raise MethodError(f"cooperative method {spec!r}: {name}.member is not callable")
    batched = getattr(cls, "batched", False)
    if not isinstance(batched, bool):
        raise MethodError(f"cooperative method {spec!r}: {name}.batched is not a bool")
    return Spec(spec, "cooperative", summary, make, batched=batched, member=member,
                builtin=False)  # fmt: skip
