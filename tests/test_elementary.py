"""The bit-portable elementary functions: within a few units in the last place of the C
library's, and the float and array versions give the same bits."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from emulator.truth import elementary as E  # noqa: N812 - short, as np

RNG = np.random.default_rng(18)
ANGLES = np.concatenate(
    [RNG.uniform(-7.0, 7.0, 50_000), RNG.uniform(-1e5, 1e5, 5_000), RNG.uniform(-1e-6, 1e-6, 2_000)]
)
POSITIVE = 10.0 ** RNG.uniform(-300.0, 300.0, 50_000)


def ulps(ours: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(ours - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))))


@pytest.mark.parametrize(
    ("name", "ours", "ref", "args", "limit"),
    [
        ("sin", E.sin, math.sin, (ANGLES,), 2),
        ("cos", E.cos, math.cos, (ANGLES,), 2),
        ("exp", E.exp, math.exp, (RNG.uniform(-700.0, 700.0, 50_000),), 1),
        ("log", E.log, math.log, (POSITIVE,), 2),
        ("log10", E.log10, math.log10, (POSITIVE,), 2),
        (
            "atan2",
            E.atan2,
            math.atan2,
            (RNG.normal(size=50_000) * 1e3, RNG.normal(size=50_000) * 1e-2),
            5,
        ),
    ],
)
def test_within_a_few_ulp_of_the_c_library(
    name: str,
    ours: Callable[..., np.ndarray],
    ref: Callable[..., float],
    args: tuple,
    limit: int,  # type: ignore[type-arg]
) -> None:
    expected = np.array([ref(*v) for v in zip(*args, strict=True)])
    assert ulps(ours(*args), expected) <= limit, name


@pytest.mark.parametrize(
    ("array", "scalar", "args"),
    [
        (E.sin, E.sin_f, (ANGLES[:20_000],)),
        (E.cos, E.cos_f, (ANGLES[:20_000],)),
        (E.exp, E.exp_f, (RNG.uniform(-50.0, 50.0, 20_000),)),
        (E.log, E.log_f, (POSITIVE[:20_000],)),
        (E.atan2, E.atan2_f, (RNG.normal(size=20_000), RNG.normal(size=20_000))),
    ],
)
def test_the_float_and_the_array_versions_give_the_same_bits(
    array: Callable[..., np.ndarray],
    scalar: Callable[..., float],
    args: tuple,  # type: ignore[type-arg]
) -> None:
    got = array(*args)
    assert all(scalar(*v) == g for v, g in zip(zip(*args, strict=True), got, strict=True))


def test_special_values() -> None:
    assert E.atan2_f(0.0, 0.0) == 0.0 and E.atan2_f(1.0, 0.0) == math.pi / 2
    assert E.atan2_f(0.0, -1.0) == math.pi and E.atan2_f(-0.0, -1.0) == -math.pi
    assert math.isnan(E.atan2_f(math.nan, 1.0)) and math.isnan(E.sin_f(math.nan))
    np.testing.assert_array_equal(E.exp(np.array([-1e9, 1e9, 0.0])), [0.0, np.inf, 1.0])
    np.testing.assert_array_equal(E.log(np.array([0.0, np.inf, 1.0])), [-np.inf, np.inf, 0.0])
    assert np.isnan(E.log(np.array([-1.0]))[0]) and math.isnan(E.log_f(-1.0))
    s, c = E.sincos(np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]))
    np.testing.assert_allclose(s, [0.0, 1.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(c, [1.0, 0.0, -1.0, 0.0], atol=1e-15)
    assert E.pow10_f(2.0) == pytest.approx(100.0, rel=1e-14)


def test_an_angle_too_large_to_reduce_is_refused() -> None:
    with pytest.raises(ValueError, match="sin/cos take"):
        E.sin(np.array([1.0, 2e5]))
    with pytest.raises(ValueError, match="sin/cos take"):
        E.sin_f(-3e5)
