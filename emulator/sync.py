"""The start handshake of a run: every process says it is ready, then one epoch for all.

Each process touches ``SYNC/NAME.ready`` once it is set up (imports, truth
model, dialect) and waits for ``SYNC/epoch``; the releaser waits for all of
them and writes one epoch shortly in the future. `tsitl up` releases on one
host; in docker compose the `sync` service runs ``python -m emulator.sync
SYNC N``. No frame is lost to a slow start on a loaded machine.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["release", "reset"]

LEAD_S = 0.5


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
        time.sleep(0.02)
    epoch = time.time() + LEAD_S
    tmp = sync / "epoch.tmp"
    tmp.write_text(repr(epoch))
    tmp.rename(sync / "epoch")
    return epoch


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or not args[1].isdigit():
        print("usage: python -m emulator.sync SYNC_DIR COUNT", file=sys.stderr)
        return 2
    sync = Path(args[0])
    reset(sync)
    epoch = release(sync, int(args[1]))
    print(f"released {args[1]} processes, epoch {epoch:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
