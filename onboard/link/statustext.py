"""STATUSTEXT (#253) rate limiting and chunking (https://mavlink.io/en/services/statustext.html).

A token bucket (``burst`` tokens, refilled at ``rate_hz``) bounds the messages per second; what does not fit
waits in a bounded queue (oldest dropped and counted). Texts longer than 50 characters are split into chunks
sharing a non-zero ``id`` with increasing ``chunk_seq``; a chunk shorter than 50 characters ends the text.
"""

from __future__ import annotations

from collections import deque

TEXT_LEN = 50


class TokenBucket:
    def __init__(self, rate_hz: float, burst: int, now_s: float) -> None:
        self.rate_hz = rate_hz
        self.burst = burst
        self.tokens = float(burst)
        self.t = now_s

    def take(self, now_s: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now_s - self.t) * self.rate_hz)
        self.t = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


def chunks(text: str, text_id: int) -> list[tuple[bytes, int, int]]:
    """(text bytes, id, chunk_seq) per STATUSTEXT message."""
    raw = text.encode("ascii", "replace")
    if len(raw) <= TEXT_LEN:
        return [(raw, 0, 0)]
    parts = [raw[i:i + TEXT_LEN] for i in range(0, len(raw), TEXT_LEN)]
    return [(p, text_id, seq) for seq, p in enumerate(parts)]


class StatusTextQueue:
    def __init__(self, rate_hz: float, burst: int, queue_max: int, now_s: float) -> None:
        self.bucket = TokenBucket(rate_hz, burst, now_s)
        self.queue: deque[tuple[int, str]] = deque()
        self.queue_max = queue_max
        self.dropped = 0
        self._next_id = 1

    def put(self, severity: int, text: str) -> None:
        if len(self.queue) >= self.queue_max:
            self.queue.popleft()
            self.dropped += 1
        self.queue.append((severity, text))

    def due(self, now_s: float) -> list[tuple[int, bytes, int, int]]:
        """(severity, text, id, chunk_seq) of every message allowed out now."""
        out = []
        while self.queue and self.bucket.take(now_s):
            severity, text = self.queue.popleft()
            text_id = self._next_id
            self._next_id = self._next_id % 65535 + 1
            out.extend((severity, raw, i, seq) for raw, i, seq in chunks(text, text_id))
        return out
