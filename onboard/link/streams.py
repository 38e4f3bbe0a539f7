"""Message intervals of the streamed telemetry (https://mavlink.io/en/services/telemetry.html,
MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL, what MAVSDK's ``set_rate_*`` sends).

Streamed: the messages of :func:`onboard.link.telemetry.encode_snapshot` (SYS_STATUS and the project's
DUALARM_* messages). SET_MESSAGE_INTERVAL param1 = message id, param2 = interval in us: -1 stops the
stream, 0 restores the default (``telemetry_rate_hz``), a positive interval is clamped to
[1/``max_rate_hz``, 60 s]. Any other message id, or a NaN/inf/non-integer one, is DENIED.
"""

from __future__ import annotations

import math

DISABLED = -1.0
MAX_INTERVAL_S = 60.0


class StreamIntervalError(ValueError):
    """The message id or interval of a SET/GET_MESSAGE_INTERVAL cannot be used."""


class Streams:
    def __init__(self, message_ids: tuple[int, ...], default_interval_s: float, max_rate_hz: float) -> None:
        self.default_interval_s = default_interval_s
        self.min_interval_s = 1.0 / max_rate_hz
        self.interval_s: dict[int, float] = {m: default_interval_s for m in message_ids}
        self.next_s: dict[int, float] = {m: 0.0 for m in message_ids}

    def message_id(self, value: float) -> int:
        if not math.isfinite(value) or value != math.floor(value) or int(value) not in self.interval_s:
            raise StreamIntervalError(f"message {value:g} is not streamed; streamed: "
                                      f"{', '.join(str(m) for m in self.interval_s)}")
        return int(value)

    def set_interval(self, msg_id_param: float, interval_us: float, now_s: float) -> float:
        """Apply a SET_MESSAGE_INTERVAL; returns the interval now in force (s, -1 stopped)."""
        msg_id = self.message_id(msg_id_param)
        if not math.isfinite(interval_us):
            raise StreamIntervalError(f"interval {interval_us} is not a number of microseconds")
        if interval_us == -1:
            value = DISABLED
        elif interval_us == 0:
            value = self.default_interval_s
        elif interval_us > 0:
            value = min(max(interval_us * 1e-6, self.min_interval_s), MAX_INTERVAL_S)
        else:
            raise StreamIntervalError(f"interval {interval_us:g} us: use -1 (stop), 0 (default) or > 0")
        self.interval_s[msg_id] = value
        self.next_s[msg_id] = now_s
        return value

    def interval_us(self, msg_id_param: float) -> int:
        value = self.interval_s[self.message_id(msg_id_param)]
        return -1 if value == DISABLED else int(round(value * 1e6))

    def due(self, now_s: float) -> set[int]:
        """Message ids to send now (their next time is advanced)."""
        out = set()
        for m, interval in self.interval_s.items():
            if interval != DISABLED and now_s >= self.next_s[m]:
                out.add(m)
                # keep the phase when on time, restart it after a long pause
                nxt = self.next_s[m] + interval
                self.next_s[m] = nxt if nxt > now_s else now_s + interval
        return out

    def next_due_s(self) -> float:
        return min((self.next_s[m] for m, i in self.interval_s.items() if i != DISABLED), default=math.inf)
