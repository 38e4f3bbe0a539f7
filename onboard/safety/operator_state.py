"""The operator state machine: who may move the robot, and whether motion may start (pure: no I/O, no clock).

ISO 10218-1 / IEC 60204-1 9.2.5.4: a reset never restarts motion. Every event that makes motion possible again
(arming, an e-stop reset, a fault reset, fresh input after a stale input or a lost link) needs

- the sticks neutral and no motion button held (tracks, flippers, grippers, joint-mode presets), and
- afterwards a *fresh* deadman press: the deadman released at least once since the event, then held.

States (a transition table, :data:`TRANSITIONS`; ``tests/test_safety_operator_state.py`` walks it)::

    DISARMED --arm(neutral, heartbeat, no latch)--> ARMED(owner)
    ARMED    --disarm / link lost at rest-->        DISARMED
    any      --estop (anyone)-->                    latched e-stop (ESTOP_LATCHED) until reset_estop (owner)
    any      --drive fault / protective stop-->     latched fault (DRIVE_FAULT / PROTECTIVE_STOP) until reset_fault
    ARMED    --stale input / link lost-->           WAIT_FOR_NEUTRAL until fresh neutral input

The latches are independent of arming: an e-stop pressed while disarmed is still latched when arming is tried
(arming is refused until it is reset). Only the owner (the station that armed) resets or drives; anyone may
trigger an e-stop. The service feeds this machine events and reads :meth:`OperatorState.step` once per tick.
"""

from __future__ import annotations

from dataclasses import dataclass

from onboard.safety.status import (
    DEADMAN_RELEASED,
    DISARMED,
    DRIVE_FAULT,
    ESTOP_LATCHED,
    LINK_LOST,
    STALE_INPUT,
    WAIT_FOR_DEADMAN,
    WAIT_FOR_NEUTRAL,
    SupervisorStatus,
)
from onboard.teleop.operator_input import MOTION_FUNCTIONS, OperatorInput

# (state, event) -> state, for the documentation and the transition-table test. "latched" stands for any latch.
TRANSITIONS = {
    ("disarmed", "arm"): "armed",
    ("armed", "disarm"): "disarmed",
    ("armed", "estop"): "estop_latched",
    ("disarmed", "estop"): "estop_latched",
    ("estop_latched", "reset_estop"): "armed (waiting for a fresh deadman press)",
    ("armed", "fault"): "fault_latched",
    ("fault_latched", "reset_fault"): "armed (waiting for a fresh deadman press)",
    ("armed", "stale_input"): "waiting for neutral",
    ("armed", "link_lost"): "waiting for neutral (disarmed once at rest)",
    ("waiting for neutral", "neutral_input"): "armed (waiting for a fresh deadman press)",
}


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str

    def __bool__(self) -> bool:
        return self.ok


def quiet(inp: OperatorInput | None, tol: float) -> str:
    """Why ``inp`` does not allow a (re)start, or "" if it does: present, sticks neutral, no motion button."""
    if inp is None:
        return "no operator input"
    if not inp.sticks_neutral(tol):
        return "sticks must be neutral"
    held = sorted(inp.held & MOTION_FUNCTIONS)
    if held:
        return f"release {', '.join(held)}"
    return ""


class OperatorState:
    """See the module docstring. ``stale_input_s``, ``link_lost_s``, ``neutral_tolerance`` from ``[safety]``."""

    def __init__(self, stale_input_s: float, link_lost_s: float, neutral_tolerance: float) -> None:
        self.stale_input_s = stale_input_s
        self.link_lost_s = link_lost_s
        self.neutral_tolerance = neutral_tolerance
        self.armed = False
        self.owner: int | None = None
        self.estop_latched = False
        self.estop_by: int | None = None
        self.fault: str = ""                 # "" or the latched fault's code (DRIVE_FAULT, PROTECTIVE_STOP)
        self.fault_detail: str = ""
        self.need_neutral = True             # a fresh quiet input is needed before motion
        self.need_deadman_release = True     # the deadman must be released once before it counts
        self._last_seq: int | None = None
        self.events: list[str] = []          # what happened since the caller last took them (for the log)

    # ------------------------------------------------------------------ events
    def _restart_guard(self) -> None:
        self.need_neutral = True
        self.need_deadman_release = True

    def arm(self, sysid: int, inp: OperatorInput | None, *, heartbeat_ok: bool = True,
            drive_fault: bool = False) -> Verdict:
        if self.armed:
            if sysid == self.owner:
                return Verdict(True, "already armed")
            return Verdict(False, f"robot is owned by sysid {self.owner}")
        if self.estop_latched:
            return Verdict(False, "cannot arm: E-STOP latched (reset it first)")
        if drive_fault or self.fault:
            return Verdict(False, f"cannot arm: {self.fault or DRIVE_FAULT} latched ({self.fault_detail})")
        if not heartbeat_ok:
            return Verdict(False, f"cannot arm: no HEARTBEAT from sysid {sysid}")
        # a station that has sent no input yet may arm (e.g. MAVSDK arms before its first MANUAL_CONTROL):
        # motion still needs a quiet input and a fresh deadman press afterwards
        why = quiet(inp, self.neutral_tolerance) if inp is not None else ""
        if why:
            return Verdict(False, f"cannot arm: {why}")
        self.armed, self.owner = True, sysid
        self._restart_guard()
        self.events.append(f"armed by sysid {sysid}")
        return Verdict(True, "armed")

    def disarm(self, reason: str = "") -> None:
        if self.armed:
            self.events.append(f"disarmed: {reason}" if reason else "disarmed")
        self.armed, self.owner = False, None
        self._restart_guard()

    def trigger_estop(self, sysid: int | None = None) -> None:
        """Anyone may stop the robot."""
        if not self.estop_latched:
            self.events.append(f"E-STOP by sysid {sysid}")
        self.estop_latched, self.estop_by = True, sysid
        self._restart_guard()

    def may_command(self, sysid: int) -> bool:
        """Resets, modes and motion: the owner only while armed; anyone while disarmed."""
        return not self.armed or sysid == self.owner

    def reset_estop(self, sysid: int, inp: OperatorInput | None) -> Verdict:
        if not self.estop_latched:
            return Verdict(True, "E-STOP not latched")
        if not self.may_command(sysid):
            return Verdict(False, f"E-STOP reset refused: robot is owned by sysid {self.owner}")
        why = quiet(inp, self.neutral_tolerance)
        if why:
            return Verdict(False, f"E-STOP reset refused: {why}")
        self.estop_latched, self.estop_by = False, None
        self._restart_guard()
        self.events.append(f"E-STOP reset by sysid {sysid}")
        return Verdict(True, "E-STOP reset")

    def report_fault(self, code: str, detail: str) -> None:
        """A drive fault (``DRIVE_FAULT``) or a protective stop of the supervisor (``PROTECTIVE_STOP``)."""
        if not self.fault:
            self.events.append(f"{code}: {detail}")
            self.fault, self.fault_detail = code, detail
        self._restart_guard()

    def report_drive_fault(self, detail: str) -> None:
        self.report_fault(DRIVE_FAULT, detail)

    def reset_fault(self, sysid: int, inp: OperatorInput | None) -> Verdict:
        if not self.may_command(sysid):
            return Verdict(False, f"fault reset refused: robot is owned by sysid {self.owner}")
        why = quiet(inp, self.neutral_tolerance)
        if why:
            return Verdict(False, f"fault reset refused: {why}")
        had = self.fault
        self.fault, self.fault_detail = "", ""
        self._restart_guard()
        self.events.append(f"fault reset by sysid {sysid}" + (f" ({had})" if had else ""))
        return Verdict(True, "fault reset")

    def take_events(self) -> list[str]:
        ev, self.events = self.events, []
        return ev

    # ------------------------------------------------------------------ per tick
    def step(self, inp: OperatorInput | None, now_s: float, heartbeat_age_s: float,
             status: SupervisorStatus) -> bool:
        """Whether the operator allows motion this tick; adds every reason it does not to ``status``.
        Takes the e-stop / e-stop-reset edges of a new input (once per ``inp.seq``)."""
        if inp is not None and inp.seq != self._last_seq:
            self._last_seq = inp.seq
            if "estop" in inp.pressed:
                self.trigger_estop(inp.source_sysid)
            elif "estop_reset" in inp.pressed and self.estop_latched:
                self.reset_estop(inp.source_sysid, inp)
        ok = True
        stale = inp is None or not (now_s - inp.stamp_s <= self.stale_input_s)   # NaN counts as stale
        lost = not (heartbeat_age_s <= self.link_lost_s)
        if stale:
            status.watchdog_stale = True
            status.add(STALE_INPUT)
            ok = False
        if lost:
            status.link_lost = True
            status.add(LINK_LOST)
            ok = False
        if (stale or lost) and self.armed:
            self._restart_guard()
        if not self.armed:
            status.add(DISARMED)
            ok = False
        if self.estop_latched:
            status.estop_latched = True
            status.add(ESTOP_LATCHED)
            ok = False
        if self.fault:
            status.add(self.fault)
            ok = False
        deadman = inp is not None and "deadman" in inp.held
        status.deadman_held = deadman
        if not deadman:
            status.add(DEADMAN_RELEASED)
            ok = False
        # a quiet input counts only from a live link: while the input is stale or the owner's heartbeat is lost,
        # nothing the link hands over may clear the restart guard
        if not (stale or lost) and self.need_neutral and self.armed and not self.estop_latched and not self.fault:
            if not quiet(inp, self.neutral_tolerance):
                self.need_neutral = False
        if self.need_neutral:
            if self.armed and not (stale or lost):
                status.add(WAIT_FOR_NEUTRAL)
            ok = False
        elif self.need_deadman_release:
            if not deadman:
                self.need_deadman_release = False      # released: the next press is a fresh one
            else:
                status.add(WAIT_FOR_DEADMAN)
                ok = False
        return ok
