"""Receive budgets: what each source may cost the robot, in frames and in parse time.

A datagram of 1472 bytes carries ~70 MAVLink frames, and parsing one frame in Python costs tens of
microseconds, so counting datagrams bounds nothing. Each source (a peer address, or all not-yet-admitted
sources together) has two token buckets:

- frames per second (``frames_s``, burst ``burst_frames``);
- parse and handling time, as a share of one core (``cpu_share``, burst ``burst_cpu_s`` seconds).

A frame is parsed only while both buckets have tokens; the time it took is charged after the fact. All
sources other than the owner also share one bucket of ``others_cpu_share``, so many sources (or one
source rotating its port) together cost no more than that. The owner has its own, larger budget and is
served first. What a source sends beyond its budget is dropped unparsed (counted) and its socket is left
unread until the budget refills, so the kernel drops the rest of that source's queue, not another's.
"""

from __future__ import annotations

from dataclasses import dataclass

from onboard.link.statustext import TokenBucket


@dataclass(frozen=True)
class BudgetSpec:
    frames_s: float
    burst_frames: float
    cpu_share: float          # of one core
    burst_cpu_s: float


class SourceBudget:
    def __init__(self, spec: BudgetSpec, now_s: float, pool: TokenBucket | None = None) -> None:
        self.frames = TokenBucket(spec.frames_s, spec.burst_frames, now_s)
        self.cpu = TokenBucket(spec.cpu_share, spec.burst_cpu_s, now_s)
        self.pool = pool
        self.last_s = now_s

    def allows(self, now_s: float) -> bool:
        self.last_s = now_s
        ok = self.frames.refill(now_s) >= 1.0 and self.cpu.refill(now_s) > 0.0
        if self.pool is not None:
            ok = ok and self.pool.refill(now_s) > 0.0
        return ok

    def charge(self, frames: int, cpu_s: float) -> None:
        self.frames.spend(frames)
        self.cpu.spend(cpu_s)
        if self.pool is not None:
            self.pool.spend(cpu_s)

    def seconds_until_allowed(self) -> float:
        waits = [self.frames.seconds_until(1.0), self.cpu.seconds_until(1e-9)]
        if self.pool is not None:
            waits.append(self.pool.seconds_until(1e-9))
        return max(waits)


class RxBudgets:
    """Budgets by source key; ``owner`` names the key served with the owner's budget."""

    SOURCES_MAX = 256

    def __init__(self, owner: BudgetSpec, peer: BudgetSpec, others_cpu_share: float, burst_cpu_s: float,
                 now_s: float) -> None:
        self.owner_spec, self.peer_spec = owner, peer
        self.pool = TokenBucket(others_cpu_share, burst_cpu_s, now_s)
        self._sources: dict[object, SourceBudget] = {}
        self._owner_keys: set[object] = set()

    def set_owner(self, keys: set[object]) -> None:
        if keys != self._owner_keys:
            for k in keys ^ self._owner_keys:
                self._sources.pop(k, None)          # rebuilt with the right spec on next use
            self._owner_keys = set(keys)

    def is_owner(self, key: object) -> bool:
        return key in self._owner_keys

    def of(self, key: object, now_s: float) -> SourceBudget:
        b = self._sources.get(key)
        if b is None:
            if len(self._sources) >= self.SOURCES_MAX:
                stale = min((k for k in self._sources if k not in self._owner_keys),
                            key=lambda k: self._sources[k].last_s, default=None)
                if stale is not None:
                    del self._sources[stale]
            if key in self._owner_keys:
                b = SourceBudget(self.owner_spec, now_s)
            else:
                b = SourceBudget(self.peer_spec, now_s, self.pool)
            self._sources[key] = b
        return b
