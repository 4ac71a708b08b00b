"""``wls_baro``: the height-aided snapshot fix as an estimator, tested by its residuals.

Least squares of the frame's ranges and the leader's baro height
(emulator.fix.snapshot.height), one-way (the bias solved) or two-way (no
bias; ``both``: reported from the clock line), held to the residual test with
one member's exclusion (emulator.fix.snapshot.integrity). Like every snapshot
method it has a vectorised :meth:`WlsBaro.solve` over epochs and a per-frame
:meth:`WlsBaro.fix` that is :meth:`solve` of one (tests/test_estimators.py).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import EstimatorFix, FrameInput, Needs
from emulator.fix.config import ALL_MODES, Settings
from emulator.fix.measurements import Measurements, answer, one_root_fix
from emulator.fix.snapshot.height import (
    HeightFix,
    best_of,
    centre_start,
    height_aided,
    start_at_height,
)
from emulator.fix.snapshot.integrity import raim
from emulator.fix.snapshot.solve import Fix, solve_fix
from emulator.truth.portable import norm
from protocol.ranging import RangingMode
from protocol.status import FixStatus

__all__ = ["WlsBaro"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class WlsBaro:
    """``wls_baro``: height-aided least squares (the ranges and the baro), tested."""

    needs = Needs(modes=ALL_MODES, baro=True)

    def __init__(self, settings: Settings | None = None) -> None:
        self.settings = settings or Settings()

    def _tested(
        self, m: Measurements, start: F64, *, with_bias: bool, more_starts: tuple[F64, ...] = ()
    ) -> tuple[HeightFix, I64, I64]:
        """The fix (of least cost from ``start`` and ``more_starts``), its FixStatus and the
        members it used: INTEGRITY when the residual test failed and no exclusion
        passed, EXCLUDED when one member was left out, NOT_CONVERGED, DEGENERATE for a
        position that is not finite."""
        n = m.ranges.shape[-1]
        dof = n + 1 - (4 if with_bias else 3)
        common = {
            "sigma_range_m": m.sigma,
            "sigma_height_m": m.baro_sigma_m,
            "start": start,
            "with_bias": with_bias,
        }
        s = self.settings
        if not s.integrity or dof < 1:
            fixes = [
                height_aided(m.anchors, m.ranges, m.height_m, **{**common, "start": st})  # type: ignore[arg-type]
                for st in (start, *more_starts)
            ]
            hf = fixes[0] if len(fixes) == 1 else best_of(fixes)
            flags = np.zeros(np.shape(hf.bias), dtype=np.int64)
            used = np.full(np.shape(hf.bias), n, dtype=np.int64)
        else:
            check = raim(
                m.anchors,
                m.ranges,
                m.height_m,
                sigma_range_m=m.sigma,
                sigma_height_m=m.baro_sigma_m,
                start=start,
                with_bias=with_bias,
                false_alarm=s.false_alarm,
                more_starts=more_starts,
            )
            hf = check.fix
            excluded = np.asarray(check.excluded)
            unresolved = np.asarray(check.unresolved)
            flags = np.where(
                unresolved,
                int(FixStatus.INTEGRITY),
                np.where(excluded >= 0, int(FixStatus.EXCLUDED), 0),
            ).astype(np.int64)
            used = (n - (excluded >= 0)).astype(np.int64)
            if unresolved.ndim == 0:  # one frame: say what happened
                if bool(unresolved):
                    log.warning(
                        "integrity: residual test failed (T %.1f > %.1f), no exclusion",
                        float(check.statistic),
                        check.threshold,
                    )
                elif int(excluded) >= 0:
                    log.info("integrity: member at index %d excluded", int(excluded))
        finite = np.all(np.isfinite(hf.position), axis=-1)
        status = (
            flags
            | np.where(hf.converged, 0, int(FixStatus.NOT_CONVERGED))
            | np.where(finite, 0, int(FixStatus.DEGENERATE))
        )
        return hf, np.asarray(status, dtype=np.int64), used

    def solve(self, m: Measurements) -> Fix:
        if m.mode is RangingMode.ONE_WAY:
            # from the closed form moved to the baro's height: the previous fix, carried
            # forward, lies tens of metres along this geometry's valley of near-equal
            # cost, which damped Gauss-Newton crawls along; the closed form does not
            cf = solve_fix(m.anchors, m.ranges, method="closed_form")
            fallback = m.anchors.mean(axis=-2) if m.prior is None else m.prior
            start = start_at_height(cf.position, cf.bias, m.height_m, fallback)
            # and from the members' centre at that height: on noisy ranges (k = 3) the
            # closed form can land in another valley, kilometres off, the centre not
            centre = centre_start(m.anchors, m.ranges, m.height_m, with_bias=True)
            hf, status, used = self._tested(m, start, with_bias=True, more_starts=(centre,))
            res = m.ranges - norm(m.anchors - hf.position[..., None, :]) - hf.bias[..., None]
            bias = hf.bias
        else:
            base = m.anchors.mean(axis=-2) if m.prior is None else m.prior
            start = np.concatenate([base, np.zeros((*base.shape[:-1], 1))], axis=-1)
            hf, status, used = self._tested(m, start, with_bias=False)
            res = m.ranges - norm(m.anchors - hf.position[..., None, :])
            shape = np.shape(hf.bias)
            bias = np.zeros(shape) if m.clock_bias_m is None else np.asarray(m.clock_bias_m)
        return one_root_fix(hf.position, bias, status, res, m, "wls_baro", hf.covariance, used)

    def fix(self, frame: FrameInput) -> EstimatorFix:
        return answer(self.solve(Measurements.of(frame)))
