"""The supervisor's per-tick status in the shapes the recorder (``/supervisor/status``) and the link
(telemetry) expect. Pure conversions, no decisions."""

from __future__ import annotations

import math
from typing import Any

from onboard.record import topics as T
from onboard.safety.status import SupervisorStatus

_SIDE = {"-": "min", "+": "max"}


def wall_contacts(st: SupervisorStatus, arm_of) -> list[tuple[str, str, str, str]]:
    """``"<frame>:x+"`` -> (arm, frame, axis, side); the radial bound of eq. 4 is axis ``r``. ``arm_of``:
    frame -> arm (``RobotModel.arm_of_frame``)."""
    out = []
    for item in st.wall_contacts:
        frame, _, face = item.partition(":")
        arm = arm_of(frame)
        if face == "radial":
            out.append((arm, frame, "r", "max"))
        elif len(face) == 2 and face[0] in "xyz" and face[1] in _SIDE:
            out.append((arm, frame, face[0], _SIDE[face[1]]))
    return out


def wall_names(st: SupervisorStatus, arm: str, arm_of) -> set[str]:
    """Telemetry wall names (``x_min`` ...) in contact for ``arm`` (any of its wall frames)."""
    return {f"{axis}_{side}" for a, _, axis, side in wall_contacts(st, arm_of) if a == arm and axis != "r"}


def closest(st: SupervisorStatus) -> tuple[float, tuple[str, str] | None, int]:
    """Smallest robot distance over both arms, its pair, and the highest collision state."""
    best, pair, state = math.inf, None, 0
    for d in st.arms.values():
        state = max(state, d.collision_state)
        if d.distance_m < best:
            best, pair = d.distance_m, tuple(d.pair)
    return best, pair, state


def status_message(stamp_ns: int, tick: int, st: SupervisorStatus, arm_of, **extra: Any) -> dict[str, Any]:
    """The /supervisor/status record; ``arm_of``: frame -> arm, as :func:`wall_contacts` (the model's
    ``arm_of_frame``)."""
    best, pair, state = closest(st)
    contacts = [dict(T.wall_contact(a, axis, side), frame=f) for a, f, axis, side in wall_contacts(st, arm_of)
                if axis != "r"]
    radial = [f for _, f, axis, _ in wall_contacts(st, arm_of) if axis == "r"]
    arms = {a: {"min_distance_m": d.distance_m, "pair": list(d.pair), "collision_state": d.collision_state,
                "ground_distance_m": d.ground_distance_m, "ground_link": d.ground_link}
            for a, d in st.arms.items()}
    return T.supervisor_status(
        stamp_ns, tick, list(st.codes) or ["NO_WARNING"], None if math.isinf(best) else best, pair, contacts,
        state, st.condition_number, arms=arms, radial_wall_frames=radial, watchdog_stale=st.watchdog_stale,
        link_lost=st.link_lost, deadman_held=st.deadman_held, estop_latched=st.estop_latched,
        rejected_inputs=st.rejected_inputs, detail=st.detail, **extra)
