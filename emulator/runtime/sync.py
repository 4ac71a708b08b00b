"""The start handshake of a run: every process says it is ready, then one epoch for all.

Each process touches ``SYNC/NAME.ready`` once it is set up (imports, truth
model, dialect) and waits for ``SYNC/epoch``; the releaser waits for all of
them and writes one epoch shortly in the future. `tsitl up` releases on one
host; in docker compose the `sync` service runs ``python -m
emulator.runtime.sync SYNC N``. No frame is lost to a slow start on a loaded
machine.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["release", "reset", "synchronise"]

#: The epoch is this far in the future when published (wall s).
LEAD_S = 0.5
#: An epoch file older than this is left from an earlier run (wall s).
STALE_S = 5.0
POLL_S = 0.02


async def synchronise(sync_dir: Path, name: str, timeout_s: float = 120.0) -> float:
    """Report ``name`` ready in ``sync_dir`` and wait for the run's epoch; returns it."""
    (sync_dir / f"{name}.ready").touch()
    epoch_file = sync_dir / "epoch"
    deadline = time.time() + timeout_s
    while True:
        if epoch_file.exists():
            epoch = float(epoch_file.read_text())
            if epoch > time.time() - STALE_S:  # not a stale one from an earlier run
                return epoch
        if time.time() > deadline:
            raise TimeoutError(f"no epoch in {epoch_file} after {timeout_s} s")
        await asyncio.sleep(POLL_S)


def reset(sync: Path) -> None:
    """Empty the handshake directory before a run."""
    sync.mkdir(parents=True, exist_ok=True)
    for old in sync.iterdir():
        if old.is_file():
            old.unlink()


def release(
    sync: Path,
    count: int,
    *,
    timeout_s: float = 120.0,
    failed: Callable[[], str | None] = lambda: None,
) -> float:
    """Wait for ``count`` ready files, then publish the epoch; returns it.

    ``failed`` is polled while waiting; a message from it aborts with RuntimeError.
    """
    started = time.time()
    while len(list(sync.glob("*.ready"))) < count:
        problem = failed()
        if problem is not None:
            raise RuntimeError(problem)
        if time.time() - started > timeout_s:
            raise TimeoutError(
                f"only {len(list(sync.glob('*.ready')))} of {count} ready after {timeout_s} s"
            )
        time.sleep(POLL_S)
    epoch = time.time() + LEAD_S
    tmp = sync / "epoch.tmp"
    tmp.write_text(repr(epoch))
    tmp.rename(sync / "epoch")
    return epoch


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != len(("SYNC_DIR", "COUNT")) or not args[1].isdigit():
        print("usage: python -m emulator.runtime.sync SYNC_DIR COUNT", file=sys.stderr)
        return 2
    sync = Path(args[0])
    reset(sync)
    epoch = release(sync, int(args[1]))
    print(f"released {args[1]} processes, epoch {epoch:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
