"""Stage 3: latched e-stop. The ``estop`` edge latches a quick stop of everything (arms hold, tracks
decelerate with the quick-stop deceleration) until an explicit reset: the ``estop_reset`` edge or a call to
:meth:`EStop.reset`, each accepted only with the sticks neutral (``ESTOP_LATCHED`` while latched)."""

from __future__ import annotations

from onboard.safety.status import ESTOP_LATCHED, SupervisorStatus
from onboard.teleop.operator_input import OperatorInput


class EStop:
    def __init__(self, neutral_tolerance: float) -> None:
        self.latched = False
        self.neutral_tolerance = neutral_tolerance
        self._last_seq: int | None = None

    def trigger(self) -> None:
        self.latched = True

    def reset(self, inp: OperatorInput | None) -> bool:
        """Explicit reset; refused (returns False) unless ``inp`` is present with sticks neutral."""
        if inp is not None and inp.sticks_neutral(self.neutral_tolerance):
            self.latched = False
        return not self.latched

    def allows_motion(self, inp: OperatorInput | None, status: SupervisorStatus) -> bool:
        if inp is not None and inp.seq != self._last_seq:
            self._last_seq = inp.seq
            if "estop" in inp.pressed:
                self.latched = True
            elif "estop_reset" in inp.pressed and self.latched:
                self.reset(inp)
        status.estop_latched = self.latched
        if self.latched:
            status.add(ESTOP_LATCHED)
        return not self.latched
