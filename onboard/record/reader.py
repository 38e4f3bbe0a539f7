"""Read a recorder MCAP file, complete or cut off, into decoded messages per topic.

The file is walked record by record (MCAP spec, mcap.dev/spec: magic, then ``opcode u8, length u64, body``
records, data section then summary, then footer and magic). Records are parsed with the ``mcap`` package's
record classes; chunks are decompressed and their CRC checked. Reading stops at the first record that is
incomplete or corrupt, so a file cut off by ``kill -9`` or power loss yields everything up to its
last complete
chunk, and :class:`LogFile` says what was lost: whether the footer/summary is missing, how many bytes at the
end are unreadable, and (if the header of a torn chunk survived) the time span it covered.
"""

from __future__ import annotations

import io
import json
import mmap
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


class LogReadError(RuntimeError):
    """The file is not an MCAP file at all (or unreadable); the message says which."""


@dataclass
class LogFile:
    path: Path
    size_bytes: int
    messages: dict[str, list[tuple[int, dict[str, Any]]]]  # topic -> [(log_time_ns, message)], file order
    schema_names: dict[str, str]  # topic -> schema name
    complete: bool = False  # footer and closing magic present (closed properly)
    readable_bytes: int = 0  # bytes up to the end of the last complete record
    truncation: str = ""  # why reading stopped early, "" if it did not
    torn_chunk_span_ns: tuple[int, int] | None = None  # time span of an incomplete trailing chunk
    last_chunk_end_ns: int | None = None  # end time of the last complete chunk
    chunks: int = 0
    bad_messages: list[str] = field(default_factory=list)  # undecodable JSON, unknown channel

    @property
    def unreadable_bytes(self) -> int:
        return self.size_bytes - self.readable_bytes

    def times_ns(self) -> tuple[int, int] | None:
        ts = [m[0] for msgs in self.messages.values() for m in (msgs[0], msgs[-1])] if self.messages else []
        return (min(ts), max(ts)) if ts else None

    def topic(self, name: str) -> list[tuple[int, dict[str, Any]]]:
        return self.messages.get(name, [])

    def last(self, name: str) -> dict[str, Any] | None:
        msgs = self.messages.get(name)
        return msgs[-1][1] if msgs else None


def _chunk_header_span(body: bytes) -> tuple[int, int] | None:
    """message_start_time, message_end_time: the first 16 bytes of a Chunk record body."""
    if len(body) < 16:
        return None
    return struct.unpack_from("<QQ", body, 0)


def read_log(path: str | Path, topics: set[str] | None = None) -> LogFile:
    """Decode every JSON message (only those of ``topics`` if given) of the file at ``path``."""
    path = Path(path)
    try:
        f = path.open("rb")
    except OSError as e:
        raise LogReadError(f"cannot open {path}: {e}") from e
    with f:
        size = path.stat().st_size
        if size < len(MAGIC):
            raise LogReadError(f"{path} is {size} bytes: not an MCAP file (it was never started or is empty)")
        buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            return _walk(path, buf, size, topics)
        finally:
            buf.close()


def _walk(path: Path, buf: Any, size: int, topics: set[str] | None) -> LogFile:
    if buf[:8] != MAGIC:
        raise LogReadError(f"{path} does not start with the MCAP magic; it is not an MCAP file")
    log = LogFile(path, size, defaultdict(list), {})
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    pos = 8
    log.readable_bytes = pos

    def on_record(rec: Any) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            sch = schemas.get(rec.schema_id)
            log.schema_names[rec.topic] = sch.name if sch else ""
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None:
                log.bad_messages.append(f"message on unknown channel {rec.channel_id} at {rec.log_time}")
                return
            if topics is not None and ch.topic not in topics:
                return
            try:
                log.messages[ch.topic].append((rec.log_time, json.loads(rec.data)))
            except (ValueError, UnicodeDecodeError) as e:
                log.bad_messages.append(f"{ch.topic} at {rec.log_time}: not JSON ({e})")

    while True:
        if pos == size:
            log.truncation = (
                "file ends without a footer: the recorder did not close it (crash, kill -9 or power loss)"
            )
            break
        if pos + 9 > size:
            log.truncation = f"file cut inside a record header at byte {pos}"
            break
        opcode = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body_start, body_end = pos + 9, pos + 9 + length
        if body_end > size:
            name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"opcode {opcode}"
            log.truncation = (
                f"file cut inside a {name} record at byte {pos} "
                f"({size - body_start} of {length} bytes present)"
            )
            if opcode == Opcode.CHUNK:
                log.torn_chunk_span_ns = _chunk_header_span(
                    bytes(buf[body_start : min(size, body_start + 16)])
                )
            break
        body = bytes(buf[body_start:body_end])
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.SCHEMA:
                on_record(Schema.read(stream))
            elif opcode == Opcode.CHANNEL:
                on_record(Channel.read(stream))
            elif opcode == Opcode.MESSAGE:
                on_record(Message.read(stream, length))
            elif opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                for rec in breakup_chunk(chunk, validate_crc=True):
                    on_record(rec)
                log.chunks += 1
                log.last_chunk_end_ns = chunk.message_end_time
            elif opcode == Opcode.FOOTER:
                Footer.read(stream)
                if buf[body_end : body_end + 8] == MAGIC:
                    log.complete = True
                    body_end += 8
                else:
                    log.truncation = "footer present but the closing magic is missing"
                log.readable_bytes = body_end
                break
        except (McapError, CRCValidationError, struct.error, ValueError) as e:
            log.truncation = f"corrupt record at byte {pos}: {e}"
            break
        pos = body_end
        log.readable_bytes = pos
    log.messages = dict(log.messages)
    return log
