"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html): keys, key files and the check.

Signature = first 6 bytes of SHA-256(secret_key(32) + header + payload + CRC + link_id + timestamp(48 bit)),
timestamp in units of 10 us since 2015-01-01 00:00 UTC. Acceptance rules of the spec (section "Accepting
Signed Packets"): the signature matches, and the timestamp is greater than the last one seen on the same
stream (link_id, sysid, compid); a stream seen for the first time must not be more than one minute behind our
local timestamp. The spec's timestamp rules are kept as follows:

- the local timestamp is stored at least once a minute (:class:`TimestampStore`, with the last timestamp of
  each stream) and restored at start-up as max(clock, stored), so a reboot with an unset clock does not open
  a window for replays of packets recorded earlier;
- a packet more than ``future_s`` ahead of our own clock (the wall clock, or the restored timestamp running
  on) is refused (``future``): one authenticated packet at 2**48-1 could otherwise lock its stream and wrap
  our own transmit timestamp. With no clock and nothing restored, the first authenticated packet sets it;
- keys belong to stations: a :class:`Keyring` maps a system id to its key, so a key identifies a station
  and one station's key cannot sign for another's sysid. A single key (the ``*`` entry) is shared by all
  stations: then any key holder can claim any sysid (see the threat model in the README).

Passphrase keys are SHA-256(passphrase), as QGroundControl and MAVProxy (``signing setup PASSPHRASE``)
derive them.

Why not pymavlink's own ``MAVLink.check_signature``: it stores the stream timestamp *before* it compares the
signature, so one forged packet with a timestamp near 2**48 makes every later genuine packet of that stream
look like a replay, locking the real operator out. :class:`SignatureVerifier` checks the signature first
and only then advances the stream; it replaces ``check_signature`` on each parser instance.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

KEY_LEN = 32
EPOCH_2015_S = 1420070400.0
TICKS_PER_S = 100_000
ONE_MINUTE_TICKS = 60 * TICKS_PER_S
PLAUSIBLE_CLOCK_TICKS = int((1704067200.0 - EPOCH_2015_S) * TICKS_PER_S)   # 2024-01-01: an older clock is unset
TIMESTAMP_MAX = 2**48 - 1
ANY_STATION = "*"
PASSPHRASE_PREFIX = "passphrase:"


class SigningKeyError(ValueError):
    """The signing key file is missing, unreadable, readable by others, or not a key."""


def mavlink_timestamp_now() -> int:
    """Signing timestamp of the wall clock: 10 us ticks since 2015-01-01 UTC (0 if the clock is before)."""
    return max(0, int((time.time() - EPOCH_2015_S) * TICKS_PER_S))


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the passphrase (UTF-8): the key QGroundControl and MAVProxy make of the same passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def _parse_key(text: str, where: str) -> bytes:
    text = text.strip()
    if text.startswith(PASSPHRASE_PREFIX):
        phrase = text[len(PASSPHRASE_PREFIX):].strip()
        if not phrase:
            raise SigningKeyError(f"{where}: empty passphrase")
        return key_from_passphrase(phrase)
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise SigningKeyError(f"{where}: a key is 64 hex digits or 'passphrase:TEXT'")


def check_key_file_mode(path: Path) -> None:
    """Refuse a key file that group or others may read or write (it is a password)."""
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError as e:
        raise SigningKeyError(f"cannot read signing key {path}: {e.strerror}; create one with "
                              f"'groundstation keygen {path}'") from e
    if mode & 0o077:
        raise SigningKeyError(f"signing key {path} is accessible by group/others (mode {mode:04o}); "
                              f"run 'chmod 600 {path}'")


@dataclass
class Keyring:
    """Signing keys by station system id; ``ANY_STATION`` ("*") is the key of every station not listed."""

    keys: dict[int | str, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for sysid, key in self.keys.items():
            if len(key) != KEY_LEN:
                raise SigningKeyError(f"the signing key of station {sysid} has {len(key)} bytes, not {KEY_LEN}")
            if sysid != ANY_STATION and not (isinstance(sysid, int) and 1 <= sysid <= 255):
                raise SigningKeyError(f"station id {sysid!r}: use a system id 1..255 or '*'")

    @classmethod
    def shared(cls, key: bytes) -> Keyring:
        return cls({ANY_STATION: key})

    def key_for(self, sysid: int) -> bytes | None:
        return self.keys.get(sysid, self.keys.get(ANY_STATION))

    @property
    def per_station(self) -> bool:
        return any(k != ANY_STATION for k in self.keys)

    def first(self) -> bytes:
        return next(iter(self.keys.values()))


def read_key_file(path: str | Path) -> bytes:
    """One key: 32 raw bytes, 64 hex digits or ``passphrase:TEXT``; the file must be mode 0600 (or stricter)."""
    path = Path(path)
    check_key_file_mode(path)
    data = path.read_bytes()
    if len(data) == KEY_LEN:
        return data
    try:
        return _parse_key(data.decode("utf-8"), str(path))
    except (UnicodeDecodeError, SigningKeyError):
        raise SigningKeyError(f"signing key {path} must hold 32 raw bytes, 64 hex digits or 'passphrase:TEXT', "
                              f"not {len(data)} bytes") from None


def read_keys(path: str | Path) -> Keyring:
    """A single-key file (see :func:`read_key_file`: shared by all stations) or a keyring file, one station a
    line: ``SYSID KEY`` where KEY is 64 hex digits or ``passphrase:TEXT``, SYSID 1..255 or ``*``; ``#``
    starts a comment."""
    path = Path(path)
    check_key_file_mode(path)
    data = path.read_bytes()
    if len(data) == KEY_LEN:
        return Keyring.shared(data)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key {path}: neither 32 raw bytes nor text") from None
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if len(lines) == 1 and " " not in lines[0].split(":", 1)[0]:
        return Keyring.shared(_parse_key(lines[0], str(path)))
    keys: dict[int | str, bytes] = {}
    for n, line in enumerate(lines, 1):
        sysid_text, _, key_text = line.partition(" ")
        where = f"{path} line {n}"
        if sysid_text == ANY_STATION:
            sysid: int | str = ANY_STATION
        else:
            try:
                sysid = int(sysid_text)
            except ValueError:
                raise SigningKeyError(f"{where}: expected 'SYSID KEY', got {line[:20]!r}") from None
        if sysid in keys:
            raise SigningKeyError(f"{where}: station {sysid} has two keys")
        keys[sysid] = _parse_key(key_text, where)
    if not keys:
        raise SigningKeyError(f"signing key file {path} holds no key")
    return Keyring(keys)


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


class TimestampStore:
    """The local signing timestamp and each stream's last timestamp, in a small JSON file written atomically.

    The endpoint saves it every ``interval_s`` (at most a minute, the spec's requirement) and on stop; a
    missing or corrupt file restores nothing (the clock alone)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self.last_error = ""

    def load(self) -> tuple[int, dict[tuple[int, int, int], int]]:
        if self.path is None or not self.path.exists():
            return 0, {}
        try:
            data = json.loads(self.path.read_text())
            ts = int(data["timestamp"])
            streams = {tuple(int(x) for x in k.split(",")): int(v) for k, v in data.get("streams", {}).items()}
            return min(ts, TIMESTAMP_MAX), {k: v for k, v in streams.items() if len(k) == 3}
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            self.last_error = f"signing timestamp file {self.path} unreadable ({e}); using the clock"
            return 0, {}

    def save(self, timestamp: int, streams: dict[tuple[int, int, int], int]) -> None:
        if self.path is None:
            return
        data = {"timestamp": int(timestamp), "streams": {",".join(map(str, k)): v for k, v in streams.items()}}
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(data))
            os.replace(tmp, self.path)
        except OSError as e:
            self.last_error = f"cannot write signing timestamp file {self.path}: {e.strerror}"


class SignatureVerifier:
    """Replacement for ``MAVLink.check_signature`` shared by all parsers of one endpoint.

    ``last_result`` after a call: "ok", "bad_signature" (no key for the sysid, or a wrong one), "replayed",
    "stale_stream" (a new stream more than a minute behind our clock) or "future" (more than ``future_s``
    ahead of the local timestamp)."""

    STREAMS_MAX = 4096

    def __init__(self, keys: bytes | Keyring, future_s: float = 300.0, restored_timestamp: int = 0,
                 streams: dict[tuple[int, int, int], int] | None = None) -> None:
        self.keyring = keys if isinstance(keys, Keyring) else Keyring.shared(keys)
        if not isinstance(keys, Keyring) and len(keys) != KEY_LEN:
            raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(keys)}")
        self.key = self.keyring.first()          # what a parser is given as its secret (any key: we check)
        self.future_ticks = int(future_s * TICKS_PER_S)
        self.stream_timestamps: dict[tuple[int, int, int], int] = dict(streams or {})
        restored = min(int(restored_timestamp), TIMESTAMP_MAX)
        self.local_timestamp = max(mavlink_timestamp_now(), restored)
        # the future bound's reference: our clock, or the restored timestamp running on (never raised by
        # what we receive, so a key holder cannot walk it forward packet by packet)
        self._base_ticks, self._base_mono = restored, time.monotonic()
        self.last_result: str | None = None
        self.last_stream: tuple[int, int, int] | None = None

    def reference_timestamp(self) -> int:
        """Our own idea of now: max(wall clock, restored timestamp + time since start)."""
        run = int((time.monotonic() - self._base_mono) * TICKS_PER_S)
        return max(mavlink_timestamp_now(), self._base_ticks + run)

    def check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        self.last_stream = None
        key = self.keyring.key_for(src_system)
        if key is None:
            self.last_result = "bad_signature"
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self.last_result = "bad_signature"
            return False
        reference = self.reference_timestamp()
        if reference < PLAUSIBLE_CLOCK_TICKS:
            # no clock and nothing restored: the first authenticated station sets the time (trust on first use)
            self._base_ticks, self._base_mono = timestamp, time.monotonic()
            reference = timestamp
        if timestamp > reference + self.future_ticks:
            self.last_result = "future"
            return False
        self.local_timestamp = max(self.local_timestamp, reference)
        stream = (link_id, src_system, src_component)
        last = self.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            self.last_result = "replayed"
            return False
        if last is None and timestamp + ONE_MINUTE_TICKS < self.local_timestamp:
            self.last_result = "stale_stream"
            return False
        if last is None and len(self.stream_timestamps) >= self.STREAMS_MAX:
            oldest = min(self.stream_timestamps, key=self.stream_timestamps.get)
            del self.stream_timestamps[oldest]
        self.stream_timestamps[stream] = timestamp
        self.local_timestamp = max(self.local_timestamp, timestamp)
        self.last_result = "ok"
        self.last_stream = stream
        return True


def attach(mav: object, verifier: SignatureVerifier) -> None:
    """Make a pymavlink ``MAVLink`` parser require signatures checked by ``verifier`` (unsigned: refused)."""
    mav.signing.secret_key = verifier.key
    mav.signing.allow_unsigned_callback = None
    mav.check_signature = verifier.check


def enable_outgoing(mav: object, key: bytes, link_id: int, timestamp: int = 0) -> None:
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = max(mav.signing.timestamp, mavlink_timestamp_now(), timestamp)


def random_link_id() -> int:
    """A link id for one ground-station instance (1..255), so that two stations never share a signing stream."""
    return secrets.randbelow(255) + 1
