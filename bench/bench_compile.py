"""Which compiler for the compiled core: the same hot module through mypyc and Cython.

The module is emulator/kernels/single.py, the leader's one-epoch closed-form
fix in Python floats (run once a frame). Each compiler builds a copy of it,
unchanged, with the system's C compiler and flags that forbid contraction
into FMA and fast-math (``-O2 -ffp-contract=off -fno-fast-math``); the bench
then times ``fix4_one`` over the same epochs in the interpreted module and in
both builds, and checks that every build gives the interpreted bits.

    python bench/bench_compile.py [--epochs N]
    python bench/bench_compile.py --path [--duration S]

``--path`` compiles the per-frame path (the codec, the nodes, their radios and
flight software, the kernel, the in-memory network: :data:`PATH_MODULES`)
with mypyc in a copy of the tree and flies ``tsitl simulate`` in both trees:
wall seconds and the digest of each.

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

#: the per-frame path that mypyc compiles as it stands (``--path``); the ground's join
#: is left out: its rows' int fields take SQLite's floats, which compiled code refuses
PATH_MODULES = (
    "protocol/timebase.py", "protocol/tdma.py", "protocol/events.py", "protocol/codec.py",
    "emulator/kernels/single.py", "emulator/node/base.py", "emulator/node/leader.py",
    "emulator/node/member.py", "emulator/node/radio.py", "emulator/node/flight_software.py",
    "emulator/node/member_radio.py", "emulator/node/member_software.py",
    "emulator/runtime/shells/memnet.py",
)  # fmt: skip
SETUP_PATH = """
import os
from setuptools import setup
from mypyc.build import mypycify
setup(name="tsitl-path", ext_modules=mypycify(os.environ["MODULES"].split(), opt_level="2"))
"""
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


def _simulate(tree: Path, run_dir: Path, duration: float | None) -> tuple[float, str]:
    """``tsitl simulate`` in ``tree`` (its modules first on the path) into ``run_dir`` (never
    inside a tree: the project's own is a git checkout): wall s and digest."""
    argv = [sys.executable, "-m", "emulator.cli", "simulate", "--processes", "1", "--overwrite",
            "--run-dir", str(run_dir)]  # fmt: skip
    if duration is not None:
        argv += ["--duration", f"{duration:g}"]
    t0 = time.perf_counter()
    out = subprocess.run(argv, cwd=tree, capture_output=True, text=True, check=True).stdout
    wall = time.perf_counter() - t0
    digest = next(ln.split()[1] for ln in out.splitlines() if ln.startswith("digest "))
    return wall, digest


def compiled_path(duration: float | None) -> int:
    """The per-frame path through mypyc: the same flight in both trees (``--path``)."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(tree)], check=True)
        (tree / "pyproject.toml").unlink()  # the build reads no project metadata
        (tree / "mypy.ini").write_text("[mypy]\nignore_missing_imports = True\n")
        (tree / "setup_path.py").write_text(SETUP_PATH)
        env = {**os.environ, "CFLAGS": CFLAGS, "MODULES": " ".join(PATH_MODULES)}
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "setup_path.py", "build_ext", "--inplace"], cwd=tree,
                       env=env, capture_output=True, check=True)  # fmt: skip
        print(f"mypyc: {len(PATH_MODULES)} modules built in {time.perf_counter() - t0:.0f} s"
              f" ({CFLAGS})")  # fmt: skip
        what = "the whole flight" if duration is None else f"{duration:g} s of flight"
        for name, where in (("interpreted", ROOT), ("mypyc", tree)):
            wall, digest = _simulate(where, Path(tmp) / f"run-{name}", duration)
            print(f"{name:<12} tsitl simulate, {what}: {wall:6.1f} s all in, digest {digest[:16]}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=20_000, help="epochs timed (default 20000)")
    ap.add_argument("--path", action="store_true", help="the per-frame path through mypyc")
    ap.add_argument("--duration", type=float, default=None, help="--path: sim s (default: all)")
    args = ap.parse_args(argv)
    if args.path:
        return compiled_path(args.duration)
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
