"""Which compiler for the compiled core: the same hot module through mypyc and Cython.

The module is emulator/kernels/single.py, the leader's one-epoch closed-form
fix in Python floats (run once a frame). Each compiler builds a copy of it,
unchanged, with the system's C compiler and flags that forbid contraction
into FMA and fast-math (``-O2 -ffp-contract=off -fno-fast-math``); the bench
then times ``fix4_one`` over the same epochs in the interpreted module and in
both builds, and checks that every build gives the interpreted bits.

    python bench/bench_compile.py [--epochs N]

It needs mypy (the test extra: mypyc comes with it) and Cython (not a
dependency of the project: ``pip install cython`` to try it); a compiler that
is missing is reported, not faked.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT / "emulator" / "kernels" / "single.py"
#: what every build is compiled with: no FMA contraction, no fast-math
CFLAGS = "-O2 -ffp-contract=off -fno-fast-math"

SETUP_MYPYC = """
from setuptools import setup
from mypyc.build import mypycify
setup(name="{name}", ext_modules=mypycify(["{name}.py"], opt_level="2"))
"""
SETUP_CYTHON = """
from setuptools import setup
from Cython.Build import cythonize
setup(name="{name}", ext_modules=cythonize(["{name}.py"], language_level=3, quiet=True))
"""


def _build(kind: str, work: Path) -> tuple[ModuleType | None, float, str]:
    """Build the copy of the module with ``kind``; the module, the build's seconds, and why
    not where it could not be built."""
    name = f"single_{kind}"
    shutil.copy(SOURCE, work / f"{name}.py")
    (work / f"setup_{kind}.py").write_text((SETUP_MYPYC if kind == "mypyc" else SETUP_CYTHON)
                                           .format(name=name))  # fmt: skip
    env = {**os.environ, "CFLAGS": CFLAGS, "MYPYPATH": str(ROOT)}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, f"setup_{kind}.py", "build_ext", "--inplace"],
        cwd=work, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return None, seconds, " / ".join(tail)
    built = next(work.glob(f"{name}.*.so"), None)
    if built is None:
        return None, seconds, "no extension module was written"
    spec = importlib.util.spec_from_file_location(name, built)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, seconds, ""


def _epochs(n: int) -> list[tuple[list[list[float]], list[float]]]:
    """Four members around a leader, ranges with a clock bias and noise: n epochs."""
    rng = np.random.default_rng(4)
    leader = np.array([3_979_000.0, 1_418_000.0, 4_765_000.0])
    out = []
    for _ in range(n):
        anchors = leader + rng.normal(0.0, 600.0, (4, 3))
        rho = np.linalg.norm(anchors - leader, axis=1) + 1234.5 + rng.normal(0.0, 0.5, 4)
        out.append((anchors.tolist(), rho.tolist()))
    return out


def _time(
    module: ModuleType, epochs: list[tuple[list[list[float]], list[float]]]
) -> tuple[float, list[object]]:
    fix = module.fix4_one
    answers = [fix(a, r, None, -1e-6, 1.0) for a, r in epochs[:1000]]  # warm, and the bits
    t0 = time.perf_counter()
    for a, r in epochs:
        fix(a, r, None, -1e-6, 1.0)
    return (time.perf_counter() - t0) / len(epochs), answers


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=20_000, help="epochs timed (default 20000)")
    args = ap.parse_args(argv)
    from emulator.kernels import single

    epochs = _epochs(args.epochs)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(
        f"module: {SOURCE.relative_to(ROOT)}, fix4_one over {args.epochs} epochs; CFLAGS {CFLAGS}"
    )
    base, want = _time(single, epochs)
    print(f"{'interpreted':<12} {base * 1e6:8.2f} us a fix   1.00x   (the reference bits)")
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("mypyc", "cython"):
            work = Path(tmp) / kind
            work.mkdir()
            module, build_s, why = _build(kind, work)
            if module is None:
                print(f"{kind:<12} not built ({build_s:.1f} s): {why}")
                continue
            per, got = _time(module, epochs)
            same = all(tuple(g) == tuple(w) for g, w in zip(got, want, strict=True))
            print(f"{kind:<12} {per * 1e6:8.2f} us a fix {base / per:6.2f}x   "
                  f"bits {'the same' if same else 'DIFFER'}; built in {build_s:.1f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
