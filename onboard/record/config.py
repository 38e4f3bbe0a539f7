"""Configuration of the MCAP flight recorder (TOML section ``[record]``).

Crash-loss bound: the writer closes the chunk in progress every ``flush_interval_s`` (and whenever it exceeds
``chunk_size_bytes``), writes it and flushes it to the OS (``fsync`` too when ``fsync`` is true). A
``kill -9``
loses only what was not yet flushed: at most ``flush_interval_s`` plus the queue's backlog (measured in
``bench/bench_record.py`` and ``tests/test_record_crash.py``; see docs/notes/issue-7.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from onboard.config import ConfigError, choice, rng


@dataclass(frozen=True)
class RecordConfig:
    enabled: bool = True
    # default file; {utc} becomes the UTC start time, e.g. 20250101T120000Z
    path_pattern: str = "logs/{utc}.mcap"
    queue_size: int = field(default=200_000, metadata=rng(100, 10_000_000))
    chunk_size_bytes: int = field(default=1_048_576, metadata=rng(1024, 64 * 1_048_576))
    flush_interval_s: float = field(default=0.25, metadata=rng(0.01, 5.0))
    compression: str = field(default="zstd", metadata=choice("zstd", "lz4", "none"))
    fsync: bool = True  # fsync after each flushed chunk (power loss, not just kill -9)
    stats_interval_s: float = field(default=1.0, metadata=rng(0.1, 60.0))  # /recorder/stats period
    idle_poll_s: float = field(default=0.002, metadata=rng(0.0001, 0.1))  # writer sleep when queue empty

    def validate(self) -> None:
        if "{utc}" not in self.path_pattern and not self.path_pattern.endswith(".mcap"):
            raise ConfigError(
                f"record.path_pattern = {self.path_pattern!r}: must contain {{utc}} or end in .mcap"
            )
        if self.stats_interval_s < self.flush_interval_s:
            raise ConfigError(
                f"record.stats_interval_s = {self.stats_interval_s}: must be >= "
                f"record.flush_interval_s ({self.flush_interval_s})"
            )

    def default_path(self, now_s: float | None = None) -> Path:
        """The file for a run started at ``now_s`` (Unix time), e.g. ``logs/20250101T120000Z.mcap``."""
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now_s is None else now_s))
        return Path(self.path_pattern.format(utc=stamp))
