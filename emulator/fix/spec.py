"""What the registry holds of an estimator (emulator.fix.registry): its kind, its name and
summary, how it is built, and the one error every way of naming it gets."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from emulator.coop.ci import FilterStart
from emulator.coop.network import CooperativeEstimator, MemberEstimator
from emulator.fix.api import Estimator, Needs
from emulator.fix.config import Settings
from emulator.models.inertial import InertialConfig

__all__ = [
    "KIND_WORD",
    "CoopFactory",
    "Factory",
    "Kind",
    "MemberFactory",
    "MethodError",
    "Spec",
]

#: The two kinds of estimator.
Kind = Literal["leader", "cooperative"]
KIND_WORD: dict[Kind, str] = {"leader": "method", "cooperative": "cooperative method"}

#: A leader's method is built from the built-ins' settings and ``[fix.options]`` ...
Factory = Callable[[Settings, Mapping[str, object]], Estimator]
#: ... a cooperative one from the inertial model, its start and its options ...
CoopFactory = Callable[
    [InertialConfig, FilterStart | None, Mapping[str, object]], CooperativeEstimator
]
#: ... and a member's own estimator from the model, its start (3,) and its 1-sigma, m.
MemberFactory = Callable[[InertialConfig, Any, float], MemberEstimator]


class MethodError(ValueError):
    """A method that does not exist, cannot be loaded, or cannot run in this scenario."""


@dataclass(frozen=True)
class Spec:
    """One estimator: its name and kind, what it needs, how it is built.

    ``factory`` is a :data:`Factory` (leader) or a :data:`CoopFactory`
    (cooperative); a cooperative one may also have ``member``, the member's own
    estimator that flies it, and be ``batched`` (one object steps a batch of
    formations at once: the study's seeds).
    """

    name: str
    kind: Kind
    summary: str
    factory: Callable[..., Any]
    needs: Needs = field(default_factory=Needs)
    batched: bool = False
    member: MemberFactory | None = None
    builtin: bool = True
