"""Every shipped scenario gives the same digest under every BLAS kernel and SIMD level.

Each setting runs in its own process (the kernel is chosen when numpy loads):
OpenBLAS's Prescott (SSE3), Haswell (AVX2 + FMA) and Zen kernels, numpy with
its AVX2/FMA3 loops turned off, and glibc's libm without its FMA builds (what
a CPU without FMA runs). 30 s of each scenario, in memory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from emulator.modes.verify import load_references
from emulator.plan.scenario import shipped_scenarios

DURATION_S = 30
#: numpy 2.4 names its x86-64 levels; older numpy takes the features themselves
NUMPY_NO_AVX2 = (
    "X86_V3" if tuple(int(p) for p in np.__version__.split(".")[:2]) >= (2, 4) else "AVX2 FMA3"
)
SETTINGS = {
    "Prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "Haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "Zen": {"OPENBLAS_CORETYPE": "Zen"},
    "no AVX2/FMA3": {"NPY_DISABLE_CPU_FEATURES": NUMPY_NO_AVX2},
    # glibc 2.33 and newer name the features; older ones take the _Usable names
    "libm without FMA": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX2_Usable,-FMA_Usable"},
}


def _digests(env: dict[str, str]) -> dict[str, str]:
    cmd = [sys.executable, "-m", "emulator.cli", "verify", "--duration", str(DURATION_S)]
    done = subprocess.run(
        cmd, env={**os.environ, **env}, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, f"{env}: {done.stderr[-2000:]}"
    out: dict[str, str] = json.loads(done.stdout)
    return out


@pytest.mark.slow
def test_every_scenario_has_one_digest_under_every_kernel() -> None:
    from concurrent.futures import ThreadPoolExecutor

    # the settings' runs are processes of their own: two at a time, one a core
    with ThreadPoolExecutor(max_workers=2) as pool:
        digests = list(pool.map(_digests, SETTINGS.values()))
    seen = dict(zip(SETTINGS, digests, strict=True))
    first = seen["Haswell"]
    assert sorted(first) == shipped_scenarios()
    for name, got in seen.items():
        differ = {s: (first[s][:16], got[s][:16]) for s in first if got[s] != first[s]}
        assert not differ, f"{name} gives other digests than Haswell: {differ}"


@pytest.mark.slow
def test_this_machine_matches_the_shipped_references() -> None:
    """`tsitl verify --quick`: the 60 s references of the file, flown here."""
    done = subprocess.run(
        [sys.executable, "-m", "emulator.cli", "verify", "--quick"],
        capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    lines = [x for x in done.stdout.splitlines() if x.startswith(("MATCH", "DIFFER"))]
    assert len(lines) == sum(1 for r in load_references() if r.quick), done.stdout
    assert done.returncode == 0, done.stdout
    assert all(x.startswith("MATCH") for x in lines), done.stdout


def test_the_blas_recorded_is_numpys_with_scipy_loaded_too() -> None:
    """scipy brings its own OpenBLAS, listed first once scipy.linalg is loaded: a run
    records numpy's all the same (its ground may run in a process without scipy)."""
    import scipy.linalg  # noqa: F401 - loads scipy's BLAS beside numpy's

    from emulator.runtime.run.environment import blas

    built = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    if "version" not in built:
        pytest.skip(f"numpy's build names no BLAS version: {built}")
    assert blas().split()[1] == built["version"]
