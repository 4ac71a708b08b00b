"""emulator/fix/snapshot/inputs.py: a snapshot fix's inputs checked, laid out, and its
residuals the same numbers on either layout."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.fix.snapshot.inputs import COINCIDENT_M, validate


def test_the_structure_of_arrays_distances_are_the_same_numbers() -> None:
    """The residuals from the (n, 3, M) form: the same operations, bit for bit."""
    from emulator.fix.snapshot.inputs import distances, distances_soa, soa

    rng = np.random.default_rng(11)
    for shape in ((7,), (3, 5), ()):
        a = rng.normal(0.0, 1e3, (*shape, 5, 3)) + 4e6
        p = rng.normal(0.0, 1e3, (*shape, 3)) + 4e6
        want = distances(p, a)
        got = distances_soa(p, soa(a)).reshape(want.shape)
        assert np.array_equal(got, want)


def test_validate_names_the_first_bad_value() -> None:
    a = np.array([[0.0, 0.0, 0.0], [600.0, 0.0, 0.0], [0.0, 600.0, 0.0], [0.0, 0.0, 600.0]])
    r = np.full(4, 500.0)
    with pytest.raises(ValueError, match=r"anchors must have shape \(\.\.\., n, 3\)"):
        validate(a[:, :2], r, None, 1.0)
    with pytest.raises(ValueError, match="at least 4 anchors"):
        validate(a[:3], r[:3], None, 1.0)
    bad = r.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match=r"pseudoranges contain NaN or inf, first at index \(2,\)"):
        validate(a, bad, None, 1.0)
    with pytest.raises(ValueError, match="sigma_m must be positive"):
        validate(a, r, None, 0.0)
    close = a.copy()
    close[3] = close[1] + 0.5 * COINCIDENT_M
    with pytest.raises(ValueError, match="anchors 1 and 3 coincide"):
        validate(close, r, None, 1.0)


def test_validate_lays_the_anchors_out_epoch_last() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(0.0, 500.0, (6, 4, 3))
    *_, a_t = validate(a, np.full((6, 4), 800.0), None, 1.0)
    assert a_t.shape == (4, 3, 6) and a_t.flags.c_contiguous
    np.testing.assert_array_equal(a_t[:, :, 5], a[5])
