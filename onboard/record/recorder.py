"""The MCAP flight recorder: one writer thread fed by a bounded queue; the caller never blocks.

``write(topic, msg)`` costs a dict lookup, a length check and a ``deque.append`` (atomic under the GIL); JSON
serialisation, schema/channel registration, chunking, compression and disk I/O all happen in the
writer thread.
When the queue holds ``queue_size`` items the message is dropped, counted per topic, and ``write`` returns
False; the writer logs every batch of drops into the file itself (``/events`` WARNING and
``/recorder/stats``),
so an incident is never silent.

Crash safety (MCAP spec, mcap.dev/spec: a reader can stop at any record boundary): the writer closes the chunk
in progress every ``flush_interval_s`` or when it exceeds ``chunk_size_bytes``, writes it with its message
indexes and flushes (optionally fsyncs). A ``kill -9`` leaves a valid MCAP prefix that
:func:`onboard.record.reader.read_log` reads to the last complete chunk. :meth:`Recorder.close` writes the
summary (schemas, channels, statistics, chunk indexes) and footer; call it from the service's SIGINT/SIGTERM
shutdown path.

The message dict passed to ``write`` belongs to the recorder from then on: do not mutate it afterwards (the
builders in :mod:`onboard.record.topics` return a fresh dict every call).
"""

from __future__ import annotations

import base64
import collections
import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from onboard.record.config import RecordConfig
from onboard.record.schemas import topic_spec
from onboard.record.topics import TOPIC_EVENTS, TOPIC_RECORDER_STATS, log_event, stamp

LIBRARY = "onboard-record"
PROFILE = ""  # no ROS profile: JSON messages with JSON Schema
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class RecorderError(RuntimeError):
    """The recorder cannot do what was asked (e.g. the file cannot be created); the message says
    what to do."""


@dataclass
class RecorderStats:
    """Cumulative counters. ``dropped``: queue full; ``rejected``: unknown topic, not a dict, not JSON-able,
    recorder not running or failed."""

    written: int = 0
    dropped: int = 0
    rejected: int = 0
    flushes: int = 0  # chunks closed by the flush timer (size-triggered ones not counted)
    dropped_by_topic: dict[str, int] = field(default_factory=dict)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)


def _default(o: Any) -> Any:
    """JSON fallback for values the builders did not already convert."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (bytes, bytearray)):
        return base64.b64encode(bytes(o)).decode("ascii")
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


class Recorder:
    """Writes one MCAP file (see module docstring). ``start()`` then ``write(...)`` from any thread, then
    ``close()``. Also a context manager."""

    def __init__(self, path: str | Path, config: RecordConfig | None = None) -> None:
        self.path = Path(path)
        self.config = config or RecordConfig()
        self._queue: collections.deque[tuple[str, Any, int]] = collections.deque()
        self._maxlen = self.config.queue_size
        self._known_topics: set[str] = set()
        self._lock = threading.Lock()  # taken only on the rare paths: drops, rejects, start/close
        self._stats = RecorderStats()
        self._running = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_default).encode
        # writer-thread state
        self._file: Any = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._dirty = False
        self._reported_drops = 0
        self._reported_rejects = 0

    # ------------------------------------------------------------------ caller side (any thread)
    def start(self) -> Recorder:
        with self._lock:
            if self._running or self._thread is not None:
                raise RecorderError(f"recorder for {self.path} already started; one start() per Recorder")
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "wb")  # noqa: SIM115 - closed by the writer thread
            except OSError as e:
                raise RecorderError(
                    f"cannot create log file {self.path}: {e}; check the directory and "
                    "permissions or pass another --log path"
                ) from e
            self._writer = Writer(
                self._file,
                chunk_size=self.config.chunk_size_bytes,
                compression=_COMPRESSION[self.config.compression],
            )
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._running = True
            self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
            self._thread.start()
        return self

    def write(self, topic: str, msg: dict[str, Any], log_time_ns: int | None = None) -> bool:
        """Queue ``msg`` for ``topic``; never blocks. Returns False (and counts it) if the message is dropped
        (queue full) or rejected (recorder not running, unknown topic, ``msg`` not a dict)."""
        if not self._running:
            self._count_reject("not_running" if self._error is None else "writer_failed")
            return False
        if topic not in self._known_topics:
            if topic_spec(topic) is None:
                self._count_reject(f"unknown_topic:{topic}"[:80])
                return False
            self._known_topics.add(topic)
        if type(msg) is not dict:
            self._count_reject("not_a_dict")
            return False
        if len(self._queue) >= self._maxlen:
            with self._lock:
                s = self._stats
                s.dropped += 1
                s.dropped_by_topic[topic] = s.dropped_by_topic.get(topic, 0) + 1
            return False
        self._queue.append((topic, msg, time.time_ns() if log_time_ns is None else log_time_ns))
        return True

    @property
    def queue_depth(self) -> int:
        return len(self._queue)

    @property
    def error(self) -> BaseException | None:
        """The I/O error that stopped the writer thread, if any (the service should report it)."""
        return self._error

    def stats(self) -> RecorderStats:
        with self._lock:
            s = self._stats
            return RecorderStats(
                s.written,
                s.dropped,
                s.rejected,
                s.flushes,
                dict(s.dropped_by_topic),
                dict(s.rejected_by_reason),
            )

    def close(self, timeout_s: float = 10.0) -> RecorderStats:
        """Drain the queue, write the summary and index, close the file. Idempotent."""
        thread = self._thread
        if thread is not None:
            self._stop.set()
            thread.join(timeout_s)
            if thread.is_alive():
                raise RecorderError(
                    f"writer thread of {self.path} did not finish within {timeout_s} s "
                    f"({len(self._queue)} messages queued); the disk may be stalled"
                )
        self._running = False
        return self.stats()

    def __enter__(self) -> Recorder:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _count_reject(self, reason: str) -> None:
        with self._lock:
            s = self._stats
            s.rejected += 1
            s.rejected_by_reason[reason] = s.rejected_by_reason.get(reason, 0) + 1

    # ------------------------------------------------------------------ writer thread
    def _run(self) -> None:
        cfg = self.config
        q = self._queue
        popleft = q.popleft
        last_flush = last_stats = time.monotonic()
        try:
            while True:
                n = 0
                while q:
                    self._write_item(*popleft())
                    n += 1
                    if n >= 4096:  # keep the flush deadline even under a flood
                        break
                now = time.monotonic()
                if now - last_stats >= cfg.stats_interval_s:
                    self._write_stats(final=False)
                    last_stats = now
                if self._dirty and now - last_flush >= cfg.flush_interval_s:
                    self._flush()
                    last_flush = now
                if self._stop.is_set() and not q:
                    break
                if not q:
                    time.sleep(cfg.idle_poll_s)
            self._write_stats(final=True)
            self._writer.finish()  # type: ignore[union-attr]
            self._file.flush()
            if cfg.fsync:
                os.fsync(self._file.fileno())
        except Exception as e:  # noqa: BLE001 - an I/O failure must be reported, not kill the loop
            self._error = e
            self._running = False
        finally:
            try:
                self._file.close()
            except OSError:
                pass
            self._running = False

    def _channel(self, topic: str) -> int:
        spec = topic_spec(topic)
        assert spec is not None  # write() admitted only known topics
        sid = self._schemas.get(spec.schema_name)
        if sid is None:
            sid = self._writer.register_schema(spec.schema_name, "jsonschema", spec.schema_bytes)  # type: ignore
            self._schemas[spec.schema_name] = sid
        cid = self._writer.register_channel(topic, "json", sid)  # type: ignore[union-attr]
        self._channels[topic] = cid
        self._seq[cid] = 0
        return cid

    def _write_item(self, topic: str, msg: Any, t_ns: int) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic)
        try:
            data = self._encode(msg).encode()
        except (TypeError, ValueError) as e:
            self._count_reject(f"not_json:{topic}:{type(e).__name__}")
            return
        if t_ns < 0:
            self._count_reject(f"negative_time:{topic}")
            return
        seq = self._seq[cid] = self._seq[cid] + 1
        self._writer.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)  # type: ignore
        self._stats.written += 1  # only this thread writes this counter
        self._dirty = True

    def _flush(self) -> None:
        self._writer.flush()  # type: ignore[union-attr]  # closes the chunk in progress, flushes the stream
        self._stats.flushes += 1
        if self.config.fsync:
            os.fsync(self._file.fileno())
        self._dirty = False

    def _write_stats(self, final: bool) -> None:
        """``/recorder/stats`` every ``stats_interval_s``, and an ``/events`` warning for every new batch of
        drops or rejects since the last one."""
        s = self.stats()
        now = time.time_ns()
        if s.dropped > self._reported_drops:
            n = s.dropped - self._reported_drops
            topics = ", ".join(f"{t} {c}" for t, c in sorted(s.dropped_by_topic.items()))
            self._write_item(
                TOPIC_EVENTS,
                log_event(
                    now,
                    "WARNING",
                    f"recorder queue full: dropped {n} messages since the last report "
                    f"(total {s.dropped}: {topics}); the disk or the writer thread is too slow",
                    name="recorder",
                ),
                now,
            )
            self._reported_drops = s.dropped
        if s.rejected > self._reported_rejects:
            n = s.rejected - self._reported_rejects
            reasons = ", ".join(f"{r} {c}" for r, c in sorted(s.rejected_by_reason.items()))
            self._write_item(
                TOPIC_EVENTS,
                log_event(
                    now,
                    "WARNING",
                    f"recorder rejected {n} messages since the last report (total {s.rejected}: {reasons})",
                    name="recorder",
                ),
                now,
            )
            self._reported_rejects = s.rejected
        if final or s.written:
            self._write_item(
                TOPIC_RECORDER_STATS,
                {
                    "timestamp": stamp(now),
                    "written": s.written,
                    "dropped": s.dropped,
                    "rejected": s.rejected,
                    "queue_depth": len(self._queue),
                    "dropped_by_topic": s.dropped_by_topic,
                    "rejected_by_reason": s.rejected_by_reason,
                    "flushes": s.flushes,
                    "final": final,
                },
                now,
            )
