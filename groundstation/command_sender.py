"""COMMAND_LONG with retries until acknowledged (https://mavlink.io/en/services/command.html).

A command is resent every ``retry_interval_s`` with ``confirmation`` counting up until a COMMAND_ACK for its
command id arrives, at most ``max_tries`` times (then it is ``timeout``). ``IN_PROGRESS`` stops the retries
and
waits (up to ``in_progress_timeout_s``) for the final result; its ``progress`` (percent) is kept.
One command per command id is outstanding at a time, as the protocol matches acks by command id.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MAV_RESULT_IN_PROGRESS = 5
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}


@dataclass
class PendingCommand:
    name: str
    command_id: int
    params: tuple[float, ...]
    created_s: float
    tries: int = 0
    next_try_s: float = 0.0
    state: str = "pending"            # pending, in_progress, done, timeout
    result: int | None = None
    progress: int | None = None
    acks: list[tuple[float, int, int]] = field(default_factory=list)   # (t, result, progress)

    @property
    def finished(self) -> bool:
        return self.state in ("done", "timeout")

    def to_dict(self) -> dict:
        return {"name": self.name, "command_id": self.command_id, "params": list(self.params),
                "state": self.state, "tries": self.tries,
                "result": RESULT_NAMES.get(self.result, self.result) if self.result is not None else None,
                "progress": self.progress, "acks": [list(a) for a in self.acks]}


class CommandSender:
    def __init__(self, retry_interval_s: float = 0.5, max_tries: int = 5,
                 in_progress_timeout_s: float = 60.0) -> None:
        self.retry_interval_s = retry_interval_s
        self.max_tries = max_tries
        self.in_progress_timeout_s = in_progress_timeout_s
        self.active: dict[int, PendingCommand] = {}
        self.history: list[PendingCommand] = []

    def submit(self, name: str, command_id: int, params: tuple[float, ...], now_s: float) -> PendingCommand:
        old = self.active.pop(command_id, None)
        if old is not None and not old.finished:
            old.state = "timeout"          # superseded by the new one with the same id
        padded = tuple(params) + (0.0,) * (7 - len(params))
        cmd = PendingCommand(name, command_id, padded, now_s, next_try_s=now_s)
        self.active[command_id] = cmd
        self.history.append(cmd)
        return cmd

    def due(self, now_s: float) -> list[tuple[PendingCommand, int]]:
        """(command, confirmation) to (re)send now; marks timeouts."""
        out = []
        for cid, cmd in list(self.active.items()):
            if cmd.state == "pending" and now_s >= cmd.next_try_s:
                if cmd.tries >= self.max_tries:
                    cmd.state = "timeout"
                    del self.active[cid]
                    continue
                out.append((cmd, cmd.tries))
                cmd.tries += 1
                cmd.next_try_s = now_s + self.retry_interval_s
            elif cmd.state == "in_progress" and now_s - cmd.acks[-1][0] > self.in_progress_timeout_s:
                cmd.state = "timeout"
                del self.active[cid]
        return out

    def on_ack(self, command_id: int, result: int, progress: int, now_s: float) -> PendingCommand | None:
        cmd = self.active.get(command_id)
        if cmd is None:
            return None
        cmd.acks.append((now_s, result, progress))
        cmd.result = result
        if result == MAV_RESULT_IN_PROGRESS:
            cmd.state = "in_progress"
            cmd.progress = progress
        else:
            cmd.state = "done"
            del self.active[command_id]
        return cmd

    def idle(self) -> bool:
        return not self.active
