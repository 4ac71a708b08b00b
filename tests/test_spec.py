"""emulator/fix/spec.py: what the registry holds of an estimator, of either kind."""

from __future__ import annotations

import pytest

from emulator.fix.api import Needs
from emulator.fix.registry import COOPERATIVE, REGISTRY, resolve
from emulator.fix.spec import KIND_WORD, MethodError, Spec


def test_every_builtin_is_a_spec_of_its_kind() -> None:
    assert all(isinstance(s, Spec) and s.kind == "leader" for s in REGISTRY.values())
    assert all(s.kind == "cooperative" and s.builtin for s in COOPERATIVE.values())
    # only the distributed filter flies on a member; the smoother is centralised
    assert [s.name for s in COOPERATIVE.values() if s.member is not None] == ["coop_ci"]


def test_a_spec_needs_nothing_unless_it_says() -> None:
    s = Spec("x", "cooperative", "a test", lambda *_: None)
    assert s.needs == Needs() and not s.batched and s.member is None and s.builtin


def test_the_one_error_says_which_kind_it_looked_for() -> None:
    assert issubclass(MethodError, ValueError)
    for kind, word in KIND_WORD.items():
        with pytest.raises(MethodError, match=f"^{word}: expected one of"):
            resolve("no_such_method", kind)
