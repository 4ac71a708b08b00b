"""Run directories: one run per directory, and a record of what made it.

Without ``--run-dir``, a run gets a fresh directory ``runs/YYYYmmdd-HHMMSS-NNN``
and ``runs/latest`` points at it (a symlink, replaced atomically). A
directory named with ``--run-dir`` that already holds a run (its store,
summary, logs or options) is refused unless ``--overwrite``, which removes
exactly those files and nothing else. Runs never mix.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from pathlib import Path

__all__ = ["RUNS_ROOT", "RUN_FILES", "RunDirError", "claim", "find_run", "fresh_run_dir"]

log = logging.getLogger(__name__)

#: Where fresh run directories go (relative to the working directory).
RUNS_ROOT = Path("runs")
LATEST = "latest"
#: What a run writes into its directory (globs): what --overwrite removes.
RUN_FILES = (
    "metrics.sqlite",
    "metrics.sqlite-wal",
    "metrics.sqlite-shm",
    "summary.json",
    "error.png",
    "tracks.png",
    "consistency.png",
    "run.toml",
    "logs",
    "sync",
    # what `tsitl demo` adds: the truth tracks, the flight's run and the k study
    "truth.csv",
    "flight",
    "sweep.json",
    "sweep",
)
#: What shows that a run's results are there (the ground refuses only these:
#: `tsitl up` writes logs and options before it starts the ground).
RESULT_FILES = ("metrics.sqlite", "summary.json")


class RunDirError(ValueError):
    """A run directory that would mix two runs."""


def fresh_run_dir(root: Path = RUNS_ROOT, *, now_s: float | None = None) -> Path:
    """A new, empty directory under ``root``, with ``root/latest`` pointing at it."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if now_s is None else now_s))
    root.mkdir(parents=True, exist_ok=True)
    for n in range(1000):
        path = root / f"{stamp}-{n:03d}"
        try:
            path.mkdir()
        except FileExistsError:
            continue
        _point_latest(root, path.name)
        return path
    raise RunDirError(f"{root}: no free run directory name for {stamp}")


def _point_latest(root: Path, name: str) -> None:
    link = root / LATEST
    if link.exists() and not link.is_symlink():
        log.warning("%s is not a symlink; not replacing it", link)
        return
    tmp = root / f".{LATEST}.{os.getpid()}"
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(name)
    os.replace(tmp, link)


def _found(run_dir: Path, names: tuple[str, ...]) -> list[str]:
    return sorted(n for n in names if (run_dir / n).exists())


def claim(
    run_dir: Path | None,
    *,
    overwrite: bool,
    results_only: bool = False,
    root: Path = RUNS_ROOT,
) -> Path:
    """The directory this run writes into, created; refuses one that holds a run.

    ``results_only``: only a store or summary counts as a run (the ground, whose
    logs and options `tsitl up` has just written). ``run_dir`` None: a fresh one.
    """
    if run_dir is None:
        return fresh_run_dir(root)
    found = _found(run_dir, RESULT_FILES if results_only else RUN_FILES)
    if found and not overwrite:
        raise RunDirError(
            f"--run-dir {run_dir}: holds a run already ({', '.join(found)}); "
            "name a new directory, leave --run-dir out for a fresh one, or pass --overwrite"
        )
    if found:
        for name in _found(run_dir, RUN_FILES):
            path = run_dir / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        log.info("--overwrite: removed the earlier run's files in %s", run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def find_run(path: Path) -> Path:
    """The run directory at ``path``: itself, or the demo's flight inside it (``flight/``).

    A ValueError names what is there when neither holds a store.
    """
    if (path / "metrics.sqlite").exists():
        return path
    for inner in ("flight",):
        if (path / inner / "metrics.sqlite").exists():
            log.info("%s: the run is in %s", path, path / inner)
            return path / inner
    if not path.exists():
        raise ValueError(f"{path}: no such run directory")
    raise ValueError(f"{path}: no metrics.sqlite here or in {path / 'flight'}: not a run directory")
