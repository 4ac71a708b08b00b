"""The inertial sensor's error model, one definition for every UAV and every reader.

A velocity reading is truth + bias + white noise per ECEF axis; the bias is
a first-order Gauss-Markov process of standard deviation ``bias_sigma_mps``
and correlation time ``bias_tau_s`` (the slowly wandering velocity error of
an inertial unit aided by air data). Over an interval ``dt`` the model is
the discrete step of the pair ``[p, u]`` per axis (Maybeck, Stochastic
Models, Estimation and Control, vol. 1, sec. 4.9; Bar-Shalom, Li &
Kirubarajan, sec. 6.2):

    u(t + dt) = a u(t) + w_u,  a = exp(-dt / tau),  var w_u = sigma_u^2 (1 - a^2)
    d = p(t + dt) - p(t) + dt u + dt sigma_v w,     var   = (sigma_v dt)^2

The emulated device (emulator.devices.inertial) draws from it, the
estimators' prediction (:meth:`InertialConfig.transition`, the EKF's bias
states, the cooperative filters and smoother) and the motion bound read it.
All zero (the scenario's default) is exact dead reckoning.

Units: metres, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import NDArray

from emulator.truth.config import non_negative, positive
from emulator.truth.elementary import exp, exp_f

__all__ = ["MODELLED", "VELOCITY_FLOOR_MPS", "InertialConfig"]

F64 = NDArray[np.float64]

#: An estimator's model of a velocity reading never goes below this 1-sigma, m/s: an
#: exact sensor (the default) would otherwise make its covariance singular.
VELOCITY_FLOOR_MPS = 1e-3


@dataclass(frozen=True)
class InertialConfig:
    """The inertial velocity's errors: white noise and a Gauss-Markov bias, per ECEF axis."""

    #: white noise of a velocity reading, 1-sigma per axis, m/s
    velocity_sigma_mps: float = 0.0
    #: bias instability, 1-sigma per axis, m/s
    bias_sigma_mps: float = 0.0
    #: the bias's correlation time, s
    bias_tau_s: float = 300.0

    def __post_init__(self) -> None:
        non_negative(self, "velocity_sigma_mps", "bias_sigma_mps")
        positive(self, "bias_tau_s")

    @property
    def exact(self) -> bool:
        """No error at all: the readings are truth."""
        return self.velocity_sigma_mps == 0.0 and self.bias_sigma_mps == 0.0

    def floored(self) -> InertialConfig:
        """The model an estimator uses: the white noise at least :data:`VELOCITY_FLOOR_MPS`."""
        sigma = max(self.velocity_sigma_mps, VELOCITY_FLOOR_MPS)
        return InertialConfig(sigma, self.bias_sigma_mps, self.bias_tau_s)

    @overload
    def decay(self, dt_s: float) -> float: ...
    @overload
    def decay(self, dt_s: F64) -> F64: ...
    def decay(self, dt_s: float | F64) -> float | F64:
        """The bias's correlation over ``dt_s`` (scalar or (B,)): a = exp(-dt / tau)."""
        if isinstance(dt_s, float):
            return exp_f(-dt_s / self.bias_tau_s)
        return exp(-dt_s / self.bias_tau_s)

    @overload
    def bias_drive_var(self, dt_s: float) -> float: ...
    @overload
    def bias_drive_var(self, dt_s: F64) -> F64: ...
    def bias_drive_var(self, dt_s: float | F64) -> float | F64:
        """Variance per axis driving the bias over ``dt_s``: sigma_u^2 (1 - a^2), (m/s)^2."""
        a = self.decay(dt_s)
        return self.bias_sigma_mps * self.bias_sigma_mps * (1.0 - a * a)

    def displacement_var(self, dt_s: float) -> float:
        """Variance per axis of an inertial displacement over ``dt_s``: (sigma_v dt)^2, m^2."""
        return (self.velocity_sigma_mps * dt_s) ** 2

    def transition(self, dt_s: float) -> tuple[F64, F64]:
        """One UAV's ``[p (3), u (3)]`` error step over ``dt_s``: F (6, 6) and Q (6, 6).

        The position is corrected by the displacement less the bias's share,
        ``p += d - dt u`` (so F[p, u] = -dt), and the bias decays.
        """
        a = self.decay(dt_s)
        f = np.eye(6)
        q = np.zeros((6, 6))
        q_p, q_u = self.displacement_var(dt_s), self.bias_drive_var(dt_s)
        for k in range(3):
            f[k, 3 + k] = -dt_s
            f[3 + k, 3 + k] = a
            q[k, k] = q_p
            q[3 + k, 3 + k] = q_u
        return f, q

    def draw_bias(self, rng: np.random.Generator, shape: tuple[int, ...], dt_s: float) -> F64:
        """Bias sequences along axis 1 of ``shape`` at steps of ``dt_s`` (stationary from
        the start): u[0] ~ N(0, sigma_u^2), u[t + 1] = a u[t] + w_u (the module's step).

        Draws ``shape`` normals from ``rng`` whatever the model (an exact one gives zeros),
        so that the streams after it do not depend on the configuration.
        """
        w = rng.standard_normal(shape)
        sigma = self.bias_sigma_mps
        if sigma == 0.0:
            return np.zeros(shape)
        a = self.decay(dt_s)
        x0 = sigma * w[:, :1]
        drive = sigma * math.sqrt(1.0 - a * a) * w[:, 1:]
        from scipy import signal  # only with a bias: its import is 0.3 s of start-up

        rest = signal.lfilter([1.0], [1.0, -a], drive, axis=1, zi=a * x0)[0]
        return np.concatenate([x0, rest], axis=1)


#: The inertial unit the estimators assume when none is configured, and the study's:
#: 5 cm/s of white noise and a 2 cm/s bias over five minutes.
MODELLED = InertialConfig(velocity_sigma_mps=0.05, bias_sigma_mps=0.02, bias_tau_s=300.0)
