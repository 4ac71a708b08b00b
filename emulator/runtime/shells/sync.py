"""The start handshake of a run: every process says it is ready, then one epoch for all.

Each process writes ``SYNC/NAME.ready`` once it is set up (imports, truth
model, dialect): the run parameters it will fly with (its fingerprint) and
when it became ready. It refreshes the file every second while it waits,
so a file nobody refreshes is a process that is gone. The releaser waits
until ``count`` fresh ready files are there, in whatever order the
processes and the releaser started, compares their fingerprints, and
writes one epoch shortly in the future naming each ready file it
released; a process takes only an epoch that names its own ready file, so
an epoch left from an earlier run is never taken. If the fingerprints
differ (a member started with another --speedup), the releaser writes an
abort naming the difference instead, and every waiting process stops with
it. `tsitl up` releases on one host; in docker compose the `sync` service
runs ``python -m emulator.runtime.shells.sync SYNC N``.
"""

from __future__ import annotations

import asyncio
import json
import os
import secrets
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["HandshakeError", "release", "reset", "run_token", "synchronise"]

#: The epoch is this far in the future when published (wall s).
LEAD_S = 0.5
#: A waiting process refreshes its ready file this often (wall s) ...
HEARTBEAT_S = 1.0
#: ... and a ready file older than this is a process that is gone.
FRESH_S = 5.0
POLL_S = 0.02
EPOCH, ABORT = "epoch", "abort"
#: bytes of the run's token, in the epoch file (mode 0600): the lockstep messages'
#: nonce and key (protocol/lockstep.py ``Auth.for_run``)
TOKEN_BYTES = 16


class HandshakeError(RuntimeError):
    """The processes of a run disagree on its parameters, or one failed to start."""


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    """``doc`` to ``path`` at once (a reader never sees half), readable by its owner only."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(doc, sort_keys=True))
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


async def synchronise(
    sync_dir: Path,
    name: str,
    fingerprint: dict[str, Any],
    timeout_s: float = 120.0,
    *,
    run_wall_s: float | None = None,
) -> float:
    """Report ``name`` ready with its run ``fingerprint``; wait for the epoch; return it.

    ``run_wall_s``: how long the run lasts in wall seconds. A process restarted
    into a run already under way (same fingerprint, epoch less than that long
    ago) takes its epoch and joins at the current frame.
    Raises :class:`HandshakeError` when the releaser aborts the run, TimeoutError
    when no epoch comes.
    """
    sync_dir.mkdir(parents=True, exist_ok=True)
    ready = sync_dir / f"{name}.ready"
    token = f"{os.getpid()}-{time.time_ns()}"
    _write_json(ready, {"name": name, "token": token, "fingerprint": fingerprint})
    deadline = time.time() + timeout_s
    beat = time.time()
    try:
        while True:
            for kind in (EPOCH, ABORT):
                doc = _read_json(sync_dir / kind)
                if doc is not None and doc.get("tokens", {}).get(name) == token:
                    if kind == ABORT:
                        raise HandshakeError(str(doc.get("message")))
                    return float(doc["epoch"])
            running = _read_json(sync_dir / EPOCH)
            if (
                run_wall_s is not None
                and running is not None
                and _joinable(running, fingerprint, run_wall_s)
            ):
                return float(running["epoch"])
            now = time.time()
            if now > deadline:
                raise TimeoutError(f"no epoch in {sync_dir / EPOCH} after {timeout_s} s")
            if now - beat > HEARTBEAT_S:
                os.utime(ready)
                beat = now
            await asyncio.sleep(POLL_S)
    finally:
        ready.unlink(missing_ok=True)


def _joinable(doc: dict[str, Any], fingerprint: dict[str, Any], run_wall_s: float) -> bool:
    """An epoch of this very run, under way now: a restarted process may join it."""
    same = json.dumps(doc.get("fingerprint"), sort_keys=True) == json.dumps(
        fingerprint, sort_keys=True
    )
    epoch = float(doc.get("epoch", 0.0))
    return same and epoch < time.time() < epoch + run_wall_s


def reset(sync: Path) -> None:
    """Empty the handshake directory before a run (the launcher's own directory)."""
    sync.mkdir(parents=True, exist_ok=True)
    for old in sync.iterdir():
        if old.is_file():
            old.unlink()


def _fresh(sync: Path) -> dict[str, dict[str, Any]]:
    """The ready files refreshed lately, by name."""
    out = {}
    now = time.time()
    for path in sync.glob("*.ready"):
        try:
            age = now - path.stat().st_mtime
        except FileNotFoundError:
            continue
        doc = _read_json(path)
        if doc is not None and age < FRESH_S:
            out[str(doc.get("name"))] = doc
    return out


def _disagreement(ready: dict[str, dict[str, Any]]) -> str | None:
    """None when every fingerprint is the same; else what differs, and where."""
    prints = {n: json.dumps(d.get("fingerprint"), sort_keys=True) for n, d in ready.items()}
    common, _ = Counter(prints.values()).most_common(1)[0]
    odd = sorted(n for n, p in prints.items() if p != common)
    if not odd:
        return None
    ref = json.loads(common)
    parts = []
    for n in odd:
        mine = ready[n].get("fingerprint") or {}
        diff = [
            f"{k} {mine.get(k)!r} (others {ref.get(k)!r})" for k in ref if mine.get(k) != ref[k]
        ]
        parts.append(f"{n}: " + ", ".join(diff))
    return "the processes disagree on the run: " + "; ".join(parts)


def release(
    sync: Path,
    count: int,
    *,
    timeout_s: float = 120.0,
    failed: Callable[[], str | None] = lambda: None,
) -> float:
    """Wait for ``count`` fresh ready files, compare them, publish the epoch; returns it.

    ``failed`` is polled while waiting; a message from it aborts with
    :class:`HandshakeError`, as does a disagreement of the fingerprints
    (the waiting processes get the same message).
    """
    sync.mkdir(parents=True, exist_ok=True)
    started = time.time()
    while len(ready := _fresh(sync)) < count:
        problem = failed()
        if problem is not None:
            raise HandshakeError(problem)
        if time.time() - started > timeout_s:
            raise TimeoutError(f"only {len(ready)} of {count} ready after {timeout_s} s")
        time.sleep(POLL_S)
    tokens = {n: d.get("token") for n, d in ready.items()}
    problem = _disagreement(ready)
    if problem is not None:
        _write_json(sync / ABORT, {"message": problem, "tokens": tokens})
        raise HandshakeError(problem)
    epoch = time.time() + LEAD_S
    fingerprint = next(iter(ready.values())).get("fingerprint")
    doc = {"epoch": epoch, "tokens": tokens, "fingerprint": fingerprint}
    _write_json(sync / EPOCH, {**doc, "run_token": secrets.token_hex(TOKEN_BYTES)})
    return epoch


def run_token(sync_dir: Path) -> bytes | None:
    """The token of the run released in ``sync_dir`` (after :func:`synchronise`), or None."""
    doc = _read_json(sync_dir / EPOCH)
    text = None if doc is None else doc.get("run_token")
    if not isinstance(text, str):
        return None
    try:
        token = bytes.fromhex(text)
    except ValueError:
        return None
    return token if len(token) == TOKEN_BYTES else None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != len(("SYNC_DIR", "COUNT")) or not args[1].isdigit():
        print("usage: python -m emulator.runtime.shells.sync SYNC_DIR COUNT", file=sys.stderr)
        return 2
    try:
        epoch = release(Path(args[0]), int(args[1]))
    except (HandshakeError, TimeoutError) as exc:
        print(f"sync: {exc}", file=sys.stderr)
        return 1
    print(f"released {args[1]} processes, epoch {epoch:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
