"""The beacon's covariance: six values, and back."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.covariance import pack_covariance, unpack_covariance


def test_a_covariance_packs_and_unpacks_to_itself() -> None:
    a = np.array([[4.0, 0.5, -0.25], [0.5, 9.0, 1.5], [-0.25, 1.5, 16.0]])
    packed = pack_covariance(a)
    assert packed == (4.0, 0.5, -0.25, 9.0, 1.5, 16.0)
    np.testing.assert_array_equal(unpack_covariance(packed, 99.0), a)


def test_no_values_is_the_stated_accuracy_isotropic() -> None:
    np.testing.assert_array_equal(unpack_covariance(None, 0.5), 0.25 * np.eye(3))


def test_a_wrong_shape_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="covariance: expected shape"):
        pack_covariance(np.eye(2))
    with pytest.raises(ValueError, match="expected 6 values"):
        unpack_covariance((1.0, 2.0), 1.0)  # type: ignore[arg-type]
