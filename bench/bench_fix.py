"""Benchmark of the telemetric fix: fixes per second on one core, against scipy.

Run with ``make bench`` (or ``.venv/bin/python bench/bench_fix.py``). Prints
the measured figures; asserts nothing. Targets (issue 3): at least 1,000,000
closed-form fixes per second per core for n = 4, and at least 1000 times the
per-fix scipy.optimize.least_squares baseline.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from emulator import FormationFlight, dop, load_scenario, solve_fix  # noqa: E402

CENTRE = np.array([3979461.0, 1418527.0, 4764761.0])


def best_of(fn: Callable[[], object], repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def geometry(n_fix: int, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    anchors = CENTRE + rng.uniform(-2e4, 2e4, size=(2 * n_fix, n, 3))
    leader = CENTRE + rng.uniform(-2e4, 2e4, size=(2 * n_fix, 3))
    keep = dop(anchors, leader).gdop < 30.0
    anchors, leader = anchors[keep][:n_fix], leader[keep][:n_fix]
    rho = np.linalg.norm(anchors - leader[:, None], axis=-1) + 1234.5
    rho += rng.normal(0.0, 0.5, rho.shape)
    return anchors, rho, leader


def scipy_one(anchors: np.ndarray, rho: np.ndarray) -> np.ndarray:
    def fun(y: np.ndarray) -> np.ndarray:
        return np.linalg.norm(y[:3] - anchors, axis=-1) + y[3] - rho

    def jac(y: np.ndarray) -> np.ndarray:
        d = y[:3] - anchors
        return np.hstack([d / np.linalg.norm(d, axis=-1, keepdims=True), np.ones((len(rho), 1))])

    y0 = np.append(anchors.mean(axis=0) + 100.0, 0.0)
    return np.asarray(least_squares(fun, y0, jac=jac, x_scale="jac").x)


def main() -> int:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or '?'}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; pinned to one core")
    n_fix = 1_000_000
    a4, r4, p4 = geometry(n_fix, 4)
    prior = p4 + 50.0
    t_cf = best_of(lambda: solve_fix(a4, r4, prior=prior, method="closed_form"))
    n_wls = 200_000
    t_wls = best_of(lambda: solve_fix(a4[:n_wls], r4[:n_wls], prior=prior[:n_wls], method="wls"), 3)
    a6, r6, _ = geometry(200_000, 6, seed=1)
    t_cf6 = best_of(lambda: solve_fix(a6, r6, method="closed_form"), 3)
    t_wls6 = best_of(lambda: solve_fix(a6, r6, method="wls"), 3)
    n_sp = 300
    t0 = time.perf_counter()
    for i in range(n_sp):
        scipy_one(a4[i], r4[i])
    t_sp = (time.perf_counter() - t0) / n_sp
    # the paper's formation, whole flight at 10 Hz, exact data
    flight = FormationFlight(load_scenario())
    truth = flight.states(flight.times(10.0))
    lead, mem = truth.position[:, 0], truth.position[:, 1:]
    rho_p = np.linalg.norm(mem - lead[:, None], axis=-1)
    reps = int(np.ceil(n_fix / len(lead)))
    big_a = np.tile(mem, (reps, 1, 1))[:n_fix]
    big_r = np.tile(rho_p, (reps, 1))[:n_fix]
    t_paper_geom = best_of(lambda: solve_fix(big_a, big_r, method="closed_form"))

    # the leader's call: one epoch of the paper's flight at a time, with its prior;
    # (4, 3) takes the one-epoch path, (1, 4, 3) the batch path with a batch of one
    n_one = 5_000
    step = max(1, len(lead) // n_one)
    one = [(mem[i], rho_p[i] + 300.0, lead[i] + 3.0) for i in range(0, step * n_one, step)]
    sig = np.full(4, 0.5)

    def singles(batched: bool) -> None:
        for a, r, p in one:
            if batched:
                solve_fix(a[None], r[None], prior=p[None], method="closed_form", sigma_m=sig)
            else:
                solve_fix(a, r, prior=p, method="closed_form", sigma_m=sig)

    t_one = best_of(lambda: singles(False)) / len(one)
    t_one_batch = best_of(lambda: singles(True)) / len(one)

    rate_cf = n_fix / t_cf
    rows = [
        ("closed_form n=4 (random geometry, prior)", rate_cf, n_fix),
        ("closed_form n=4 (paper formation)", n_fix / t_paper_geom, n_fix),
        ("wls n=4 (random geometry, prior)", n_wls / t_wls, n_wls),
        ("closed_form n=6", 200_000 / t_cf6, 200_000),
        ("wls n=6", 200_000 / t_wls6, 200_000),
        ("scipy least_squares n=4, one at a time", 1.0 / t_sp, n_sp),
    ]
    print(f"{'solver':<44}{'fixes/s':>14}{'x scipy':>10}{'batch':>10}")
    for name, rate, batch in rows:
        print(f"{name:<44}{rate:>14,.0f}{rate * t_sp:>10,.0f}{batch:>10,}")
    print(f"target >= 1,000,000 closed-form fixes/s: {'met' if rate_cf >= 1e6 else 'NOT met'}")
    print(
        f"target >= 1,500,000 closed-form fixes/s (issue 12): {rate_cf:,.0f}, "
        f"{'met' if rate_cf >= 1.5e6 else 'NOT met'}"
    )
    gain = t_one_batch / t_one
    print(
        f"one epoch (the leader's call, paper flight, prior, sigma): {t_one * 1e6:.1f} us; "
        f"as a batch of one {t_one_batch * 1e6:.1f} us"
    )
    print(
        f"target one-epoch path >= 10x the batch of one: {gain:.1f}x, "
        f"{'met' if gain >= 10 else 'NOT met'}"
    )
    ratio = rate_cf * t_sp
    verdict = "met" if ratio >= 1000 else "NOT met"
    print(f"target >= 1000x scipy (closed_form n=4): {ratio:,.0f}x, {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
