"""MAVLink 2 message signing: the key, its file, and the state a codec keeps.

The standard (MAVLink 2 "Message signing"): every frame carries a link id, a
48-bit timestamp in units of 10 us since 2015-01-01 00:00 UTC and the first
48 bits of SHA-256(secret key + header + payload + CRC + link id +
timestamp). pymavlink's generated codec signs and checks; this module only
holds what the codec needs. A receiver keeps, per stream (link id, sysid,
compid), the last timestamp it accepted and rejects a frame whose timestamp
is not newer: a replayed frame is rejected like a forged one.

Key file: 64 hexadecimal characters are the 32-byte key itself; anything
else is a passphrase, and the key is its SHA-256 (what MAVProxy's ``signing
setup PASSPHRASE`` does), so a GCS can be given the same key.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import string
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["KEY_BYTES", "Signing", "load_key", "new_key_file", "timestamp_10us", "wall_10us"]

KEY_BYTES = 32
MAX_LINK_ID = 255
#: 2015-01-01 00:00:00 UTC, the signing timestamps' epoch, Unix s
SIGNING_EPOCH_UNIX_S = 1_420_070_400
_HEX_KEY_CHARS = 2 * KEY_BYTES


def timestamp_10us(unix_s: float) -> int:
    """The signing timestamp of a wall-clock instant (Unix s)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def wall_10us() -> int:
    """The signing timestamp of now, by the wall clock (what ``Signing.clock_10us`` takes)."""
    return timestamp_10us(time.time())


@dataclass(frozen=True)
class Signing:
    """A run's signing: the shared key, this sender's link id, its first timestamp.

    ``clock_10us``: the wall clock in signing units (:func:`wall_10us`), which the
    timestamps then never fall behind. A process's peers take its stream after a
    restart only if its timestamps are within a minute of their own (the standard's
    rule for a new stream), so a run over sockets passes it; in memory it is None
    and a run's bytes depend on its seed only.
    """

    key: bytes
    link_id: int = 0
    #: where this sender's timestamps start (they grow by one a frame)
    timestamp_10us: int = 0
    clock_10us: Callable[[], int] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= MAX_LINK_ID:
            raise ValueError(f"link id must be 0..255, got {self.link_id}")


def load_key(path: str | Path) -> bytes:
    """The key in a key file: 64 hex characters, or a passphrase (its SHA-256)."""
    p = Path(path)
    try:
        text = p.read_text().strip()
    except OSError as exc:
        raise ValueError(f"signing key file {p}: {exc.strerror or exc}") from None
    if not text:
        raise ValueError(f"signing key file {p}: empty")
    if len(text) == _HEX_KEY_CHARS and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def new_key_file(path: str | Path) -> Path:
    """A new random passphrase (32 hex characters; the key is its SHA-256, as
    :func:`load_key` reads it and as MAVProxy's ``signing key PASSPHRASE`` makes it) in
    a new file readable by its owner only (mode 0600); FileExistsError if it exists."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_BYTES // 2) + "\n")
    return p
