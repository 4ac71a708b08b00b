"""emulator/coop/steps.py: the cooperative filters' prediction, the model's step."""

from __future__ import annotations

import numpy as np

from emulator.coop.steps import predict, start_state
from emulator.models.inertial import MODELLED


def test_the_prediction_is_the_old_explicit_step_to_the_bit() -> None:
    """The filters' prediction before the model held it: F built by hand, Q on the diagonal."""
    rng = np.random.default_rng(2)
    a = rng.standard_normal((2, 6, 6))
    p = a @ np.swapaxes(a, -1, -2)
    x, d, dt = rng.standard_normal((2, 6)), rng.standard_normal((2, 3)), 0.1
    x1, p1 = predict(x, p, d, dt, MODELLED)
    decay = MODELLED.decay(dt)
    f = np.zeros(p.shape)
    for k in range(3):
        f[..., k, k], f[..., k, 3 + k], f[..., 3 + k, 3 + k] = 1.0, -dt, decay
    from emulator.truth.portable import matmul

    want = matmul(matmul(f, p), np.swapaxes(f, -1, -2))
    for k in range(3):
        want[..., k, k] += MODELLED.displacement_var(dt)
        want[..., 3 + k, 3 + k] += MODELLED.bias_drive_var(dt)
    want = 0.5 * (want + np.swapaxes(want, -1, -2))
    np.testing.assert_array_equal(p1, want)
    np.testing.assert_array_equal(x1[..., :3], x[..., :3] + d - dt * x[..., 3:])
    np.testing.assert_array_equal(x1[..., 3:], decay * x[..., 3:])


def test_a_start_holds_its_sigma_and_the_models_bias() -> None:
    x, p = start_state(np.zeros((4, 3)), np.full(4, 0.5), MODELLED)
    assert x.shape == (4, 6) and not x.any()
    np.testing.assert_array_equal(np.diagonal(p, axis1=-2, axis2=-1)[0], [0.25] * 3 + [4e-4] * 3)
