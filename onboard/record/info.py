"""``onboard log info``: what is in a log, and what was lost.

Duration, topics with counts and mean rates, recorder drops/rejects (from the last ``/recorder/stats``),
faults (``/events`` at ERROR or FATAL), warnings, the supervisor statuses seen (active codes with tick counts
and first time, collision states, the smallest logged minimum distance), and for a file that was not closed
(``kill -9``, crash, power loss) where it was cut and the data lost after the last complete chunk.
"""

from __future__ import annotations

import time
from collections import Counter

from onboard.record.reader import LogFile
from onboard.record.schemas import LOG_LEVELS

_LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()}


def _utc(t_ns: int) -> str:
    return (
        time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_ns / 1e9)) + f".{(t_ns // 1_000_000) % 1000:03d} UTC"
    )


def format_info(log: LogFile, max_events: int = 20) -> str:
    out = [f"file: {log.path} ({log.size_bytes} bytes, {log.chunks} chunks)"]
    span = log.times_ns()
    if span is None:
        out.append("no messages")
    else:
        t0, t1 = span
        dur = (t1 - t0) * 1e-9
        out.append(f"start: {_utc(t0)}  end: {_utc(t1)}  duration: {dur:.3f} s")
    if log.complete:
        out.append("closed properly: summary and index present")
    else:
        out.append(f"INCOMPLETE: {log.truncation}")
        out.append(
            f"  readable up to byte {log.readable_bytes}; {log.unreadable_bytes} bytes after it unreadable"
        )
        if log.last_chunk_end_ns is not None:
            out.append(f"  last complete chunk ends at {_utc(log.last_chunk_end_ns)}; anything later is lost")
        if log.torn_chunk_span_ns is not None:
            a, b = log.torn_chunk_span_ns
            out.append(f"  torn chunk lost: {(b - a) * 1e-9:.3f} s of messages ({_utc(a)} .. {_utc(b)})")
    if log.bad_messages:
        out.append(f"undecodable messages: {len(log.bad_messages)} (first: {log.bad_messages[0]})")
    out.append("topics:")
    width = max((len(t) for t in log.messages), default=5)
    for topic in sorted(log.messages):
        msgs = log.messages[topic]
        n = len(msgs)
        dt = (msgs[-1][0] - msgs[0][0]) * 1e-9
        rate = f"{(n - 1) / dt:9.1f} Hz" if n > 1 and dt > 0 else "        -   "
        out.append(f"  {topic:<{width}}  {n:8d}  {rate}  {log.schema_names.get(topic, '')}")
    stats = log.last("/recorder/stats")
    if stats is None:
        out.append("recorder stats: none logged")
    else:
        out.append(
            f"recorder: written {stats.get('written')}, dropped {stats.get('dropped')}, "
            f"rejected {stats.get('rejected')}{'' if stats.get('final') else ' (not final: file not closed)'}"
        )
        for t, c in sorted((stats.get("dropped_by_topic") or {}).items()):
            out.append(f"  dropped {t}: {c}")
        for r, c in sorted((stats.get("rejected_by_reason") or {}).items()):
            out.append(f"  rejected {r}: {c}")
    events = log.topic("/events")
    levels = Counter(m.get("level", 0) for _, m in events)
    out.append(
        "events: "
        + (", ".join(f"{_LEVEL_NAMES.get(lv, lv)} {c}" for lv, c in sorted(levels.items())) or "none")
    )
    faults = [(t, m) for t, m in events if m.get("level", 0) >= LOG_LEVELS["ERROR"]]
    out.append(f"faults (ERROR/FATAL events): {len(faults)}")
    t_ref = span[0] if span else 0
    for t, m in faults[:max_events]:
        out.append(
            f"  t={(t - t_ref) * 1e-9:9.3f} s  {_LEVEL_NAMES.get(m.get('level'), '?')}  "
            f"[{m.get('name', '')}] {m.get('message', '')}"
        )
    warns = [(t, m) for t, m in events if m.get("level", 0) == LOG_LEVELS["WARNING"]]
    for t, m in warns[:max_events]:
        out.append(f"  t={(t - t_ref) * 1e-9:9.3f} s  WARNING  [{m.get('name', '')}] {m.get('message', '')}")
    if len(warns) > max_events:
        out.append(f"  ... {len(warns) - max_events} more warnings")
    status = log.topic("/supervisor/status")
    if status:
        codes: Counter[str] = Counter()
        first: dict[str, int] = {}
        states: Counter[int] = Counter()
        dmin, dmin_t, dmin_pair = float("inf"), 0, None
        for t, m in status:
            for c in m.get("active_codes") or []:
                codes[c] += 1
                first.setdefault(c, t)
            states[m.get("collision_state", -1)] += 1
            d = m.get("min_distance_m")
            if isinstance(d, (int, float)) and d < dmin:
                dmin, dmin_t, dmin_pair = d, t, m.get("pair")
        out.append(
            f"supervisor: {len(status)} ticks; collision states "
            + ", ".join(f"{s}: {c}" for s, c in sorted(states.items()))
        )
        for c, n in codes.most_common():
            out.append(f"  {c}: {n} ticks, first at t={(first[c] - t_ref) * 1e-9:.3f} s")
        if not codes:
            out.append("  no active codes")
        if dmin_pair is not None:
            out.append(
                f"  smallest logged min distance {dmin:.4f} m at t={(dmin_t - t_ref) * 1e-9:.3f} s "
                f"({' - '.join(dmin_pair)})"
            )
    return "\n".join(out)
