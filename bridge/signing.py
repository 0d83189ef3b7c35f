"""MAVLink 2 message signing between the companion and the autopilot.

The secret is a 32-byte key in a file that only its owner may read (mode 600): either 64 hex
digits, or a passphrase, from which the key is SHA-256 of the passphrase (MAVProxy's
``signing setup`` convention, so the same passphrase works there). Each end signs what it sends
with its link id and a time stamp (10 µs units since 1 January 2015, as MAVLink 2 defines it)
that only grows; pymavlink's parser, given the key, rejects unsigned frames, frames with a bad
signature, and replays (a time stamp not newer than the last one seen on that link, system and
component). The links count them as "bad or missing signature".
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path

EPOCH_2015 = 1_420_070_400  # s: the MAVLink 2 signing epoch, 1 January 2015 UTC


@dataclass(frozen=True)
class Signing:
    key: bytes  # 32 bytes
    link_id: int = 0  # 0..255, one per link direction/end


def load_key(path: str | Path) -> bytes:
    """The 32-byte key from ``path``; refuses a file that others can read."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise ValueError(f"{p}: no such signing key file") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(
            f"{p}: signing key readable by others (mode {stat.S_IMODE(mode):03o}); "
            f"allowed: readable by its owner only (chmod 600 {p})"
        )
    try:
        text = p.read_text(encoding="utf-8").strip()
    except UnicodeDecodeError:
        raise ValueError(f"{p}: not a text key file (64 hex digits or a passphrase)") from None
    if not text:
        raise ValueError(f"{p}: empty signing key file")
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def signing_from_args(key_file: str | None, link_id: int) -> Signing | None:
    if key_file is None:
        return None
    if not 0 <= link_id <= 255:
        raise ValueError(f"--signing-link-id {link_id}: allowed 0 to 255")
    return Signing(load_key(key_file), link_id)


def apply(mav, signing: Signing, sign_outgoing: bool = True) -> None:
    """Turn signing on for a pymavlink ``MAVLink`` object (a sender, a parser, or both)."""
    s = mav.signing
    s.secret_key = signing.key
    s.link_id = signing.link_id
    s.sign_outgoing = sign_outgoing
    s.allow_unsigned_callback = None  # nothing unsigned is accepted
    s.timestamp = max(s.timestamp, int((time.time() - EPOCH_2015) * 100_000))


def write_key(path: str | Path, passphrase: str) -> Path:
    """Create a key file readable by its owner only (for tests and set-up scripts)."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(passphrase + "\n")
    return p
