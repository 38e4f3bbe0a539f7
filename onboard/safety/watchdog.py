"""Stage 1: watchdog and authority.

- operator input older than ``stale_input_s`` (or none yet) -> hold: ``STALE_INPUT``;
- no operator heartbeat for ``link_lost_s`` -> controlled stop, then disarm: ``LINK_LOST``;
- not armed -> hold: ``DISARMED``.
After a stale input or a lost link, motion resumes only with a fresh input whose sticks are neutral
(``WAIT_FOR_NEUTRAL`` until then), so a stick that was pushed when the link dropped does not restart motion.
"""

from __future__ import annotations

from onboard.safety.status import DISARMED, LINK_LOST, STALE_INPUT, WAIT_FOR_NEUTRAL, SupervisorStatus
from onboard.teleop.operator_input import OperatorInput


class Watchdog:
    def __init__(self, stale_input_s: float, link_lost_s: float, neutral_tolerance: float) -> None:
        self.stale_input_s = stale_input_s
        self.link_lost_s = link_lost_s
        self.neutral_tolerance = neutral_tolerance
        self.need_neutral = True     # at start: the first input must be neutral

    def allows_motion(self, inp: OperatorInput | None, now_s: float, heartbeat_age_s: float, armed: bool,
                      status: SupervisorStatus) -> bool:
        ok = True
        stale = inp is None or not (now_s - inp.stamp_s <= self.stale_input_s)
        lost = not (heartbeat_age_s <= self.link_lost_s)   # NaN counts as lost
        if stale:
            status.watchdog_stale = True
            status.add(STALE_INPUT)
            self.need_neutral, ok = True, False
        if lost:
            status.link_lost = True
            status.add(LINK_LOST)
            self.need_neutral, ok = True, False
        if not armed:
            status.add(DISARMED)
            ok = False
        if ok and self.need_neutral:
            if inp is not None and inp.sticks_neutral(self.neutral_tolerance):
                self.need_neutral = False
            else:
                status.add(WAIT_FOR_NEUTRAL)
                ok = False
        return ok
