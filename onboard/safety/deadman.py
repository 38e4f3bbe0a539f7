"""Stage 2: deadman. No arm or base motion unless the ``deadman`` function is held in the current input
(``DEADMAN_RELEASED`` otherwise; motion ramps down to a hold)."""

from __future__ import annotations

from onboard.safety.status import DEADMAN_RELEASED, SupervisorStatus
from onboard.teleop.operator_input import OperatorInput


def deadman_allows_motion(inp: OperatorInput | None, status: SupervisorStatus) -> bool:
    held = inp is not None and "deadman" in inp.held
    status.deadman_held = held
    if not held:
        status.add(DEADMAN_RELEASED)
    return held
