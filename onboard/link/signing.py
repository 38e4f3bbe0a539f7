"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html): key files and the check.

Signature = first 6 bytes of SHA-256(secret_key(32) + header + payload + CRC + link_id + timestamp(48 bit)),
timestamp in units of 10 us since 2015-01-01 00:00 UTC. Acceptance rules of the spec (section "Accepting
Signed Packets"): the signature matches, and the timestamp is greater than the last one seen on the same
stream (link_id, sysid, compid); a stream seen for the first time must not be more than one minute behind our
local timestamp.

Why not pymavlink's own ``MAVLink.check_signature``: it stores the stream timestamp *before* it compares the
signature, so one forged packet with a timestamp near 2**48 makes every later genuine packet of that stream
look like a replay, locking the real operator out. :class:`SignatureVerifier` checks the signature first
and only then advances the stream; it replaces ``check_signature`` on each parser instance.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import time
from pathlib import Path

KEY_LEN = 32
EPOCH_2015_S = 1420070400.0
ONE_MINUTE_TICKS = 60 * 100_000


class SigningKeyError(ValueError):
    """The signing key file is missing, unreadable or not 32 bytes (raw) / 64 hex characters."""


def mavlink_timestamp_now() -> int:
    """Signing timestamp of the wall clock: 10 us ticks since 2015-01-01 UTC."""
    return int((time.time() - EPOCH_2015_S) * 100_000)


def read_key_file(path: str | Path) -> bytes:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SigningKeyError(f"cannot read signing key {path}: {e.strerror}; create one with "
                              f"'groundstation keygen {path}'") from e
    if len(data) == KEY_LEN:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(f"signing key {path} must hold 32 raw bytes or 64 hex digits, not {len(data)}")


def write_key_file(path: str | Path, key: bytes | None = None, overwrite: bool = False) -> bytes:
    """Write a fresh random (or the given) 32-byte key, readable only by the owner (mode 0600)."""
    key = secrets.token_bytes(KEY_LEN) if key is None else key
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | (0 if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError as e:
        raise SigningKeyError(f"{path} exists; pass --force to overwrite it") from e
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    os.chmod(path, 0o600)
    return key


class SignatureVerifier:
    """Replacement for ``MAVLink.check_signature`` shared by all parsers of one endpoint.

    ``last_result`` after a call: "ok", "bad_signature", "replayed" or "stale_stream" (a new stream more than
    a minute behind our clock)."""

    def __init__(self, key: bytes) -> None:
        if len(key) != KEY_LEN:
            raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
        self.key = key
        self.stream_timestamps: dict[tuple[int, int, int], int] = {}
        self.local_timestamp = mavlink_timestamp_now()
        self.last_result: str | None = None

    def check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self.last_result = "bad_signature"
            return False
        self.local_timestamp = max(self.local_timestamp, mavlink_timestamp_now())
        stream = (link_id, src_system, src_component)
        last = self.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            self.last_result = "replayed"
            return False
        if last is None and timestamp + ONE_MINUTE_TICKS < self.local_timestamp:
            self.last_result = "stale_stream"
            return False
        self.stream_timestamps[stream] = timestamp
        self.local_timestamp = max(self.local_timestamp, timestamp)
        self.last_result = "ok"
        return True


def attach(mav: object, verifier: SignatureVerifier) -> None:
    """Make a pymavlink ``MAVLink`` parser require signatures checked by ``verifier`` (unsigned: refused)."""
    mav.signing.secret_key = verifier.key
    mav.signing.allow_unsigned_callback = None
    mav.check_signature = verifier.check


def enable_outgoing(mav: object, key: bytes, link_id: int) -> None:
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = max(mav.signing.timestamp, mavlink_timestamp_now())
