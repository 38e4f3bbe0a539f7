"""STATUSTEXT (#253) by priority, rate limiting, refusal summaries and chunking
(https://mavlink.io/en/services/statustext.html).

- A token bucket (``burst`` tokens, refilled at ``rate_hz``) bounds the messages per second.
- What does not fit waits in a bounded queue and leaves most severe first (MAV_SEVERITY: lower is more
  severe), in arrival order within a severity. When the queue is full, the least severe and oldest text is
  dropped (and counted); a new text less severe than everything queued is dropped itself. So warnings never
  push out a critical text (link lost, drive fault).
- :class:`RepeatSummary`: the same refusal repeated (a stranger's denied commands, a flood of bad
  parameters) goes out once, then at most once per ``window_s`` as "... (N more in T s)".
- Texts longer than 50 characters are split into chunks sharing a non-zero ``id`` with increasing
  ``chunk_seq``; a chunk shorter than 50 characters ends the text.
"""

from __future__ import annotations

import heapq
import itertools

TEXT_LEN = 50


class TokenBucket:
    def __init__(self, rate_hz: float, burst: float, now_s: float) -> None:
        self.rate_hz = rate_hz
        self.burst = burst
        self.tokens = float(burst)
        self.t = now_s

    def refill(self, now_s: float) -> float:
        self.tokens = min(self.burst, self.tokens + max(0.0, now_s - self.t) * self.rate_hz)
        self.t = now_s
        return self.tokens

    def take(self, now_s: float, amount: float = 1.0) -> bool:
        if self.refill(now_s) >= amount:
            self.tokens -= amount
            return True
        return False

    def spend(self, amount: float) -> None:
        """Take ``amount`` after the fact (may go negative: the debt is paid before the next take)."""
        self.tokens -= amount

    def seconds_until(self, amount: float = 1.0) -> float:
        return 0.0 if self.tokens >= amount else (amount - self.tokens) / self.rate_hz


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
        self.queue: list[tuple[int, int, str]] = []      # heap of (severity, arrival, text)
        self.queue_max = queue_max
        self.dropped = 0
        self._arrival = itertools.count()
        self._next_id = 1

    def put(self, severity: int, text: str) -> None:
        severity = min(max(int(severity), 0), 7)
        if len(self.queue) >= self.queue_max:
            worst = max(self.queue, key=lambda e: (e[0], -e[1]))       # least severe, oldest of those
            if worst[0] < severity:                                   # everything queued matters more
                self.dropped += 1
                return
            self.queue.remove(worst)
            heapq.heapify(self.queue)
            self.dropped += 1
        heapq.heappush(self.queue, (severity, next(self._arrival), text))

    def __len__(self) -> int:
        return len(self.queue)

    def due(self, now_s: float) -> list[tuple[int, bytes, int, int]]:
        """(severity, text, id, chunk_seq) of every message allowed out now, most severe first."""
        out = []
        while self.queue and self.bucket.take(now_s):
            severity, _, text = heapq.heappop(self.queue)
            text_id = self._next_id
            self._next_id = self._next_id % 65535 + 1
            out.extend((severity, raw, i, seq) for raw, i, seq in chunks(text, text_id))
        return out


class RepeatSummary:
    """Let a repeated text (same ``key``) through once per ``window_s``; count the rest and say how many."""

    def __init__(self, window_s: float, keys_max: int = 256) -> None:
        self.window_s = window_s
        self.keys_max = keys_max
        self._state: dict[str, list] = {}      # key -> [window start, suppressed count, last text]
        self.suppressed = 0

    def offer(self, key: str, text: str, now_s: float) -> str | None:
        """The text to send now, or None when it is a repeat inside the window (counted)."""
        st = self._state.get(key)
        if st is None or now_s - st[0] >= self.window_s:
            if st is None and len(self._state) >= self.keys_max:
                self._state.pop(next(iter(self._state)))
            n = st[1] if st is not None else 0
            self._state[key] = [now_s, 0, text]
            return text if n == 0 else f"{text} (+{n} more in {self.window_s:g} s)"
        st[1] += 1
        st[2] = text
        self.suppressed += 1
        return None

    def flush(self, now_s: float) -> list[str]:
        """Summaries of windows that ended with suppressed repeats."""
        out = []
        for key, st in list(self._state.items()):
            if now_s - st[0] >= self.window_s:
                if st[1]:
                    out.append(f"{st[2]} (+{st[1]} more in {self.window_s:g} s)")
                del self._state[key]
        return out
