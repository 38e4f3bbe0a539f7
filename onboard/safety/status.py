"""Named reasons why motion is slowed, limited or halted (after MoveIt Servo's ``StatusCode``,
``moveit_servo/utils/datatypes.hpp``), and the per-tick status that lists every active one with the numbers
behind it. Nothing stops silently: every stage that changes a request adds its code."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

NO_WARNING = "NO_WARNING"
STALE_INPUT = "STALE_INPUT"                  # operator input older than safety.stale_input_s
LINK_LOST = "LINK_LOST"                      # no operator heartbeat for safety.link_lost_s: stop, then disarm
WAIT_FOR_NEUTRAL = "WAIT_FOR_NEUTRAL"        # after a stale input / lost link: sticks must return to neutral
DISARMED = "DISARMED"
DEADMAN_RELEASED = "DEADMAN_RELEASED"
ESTOP_LATCHED = "ESTOP_LATCHED"
WALL_CONTACT = "WALL_CONTACT"                # outward motion at a wall removed (paper eq. 2-4)
DECELERATE_FOR_WALL = "DECELERATE_FOR_WALL"  # outward motion slowed to stop at the wall
DECELERATE_FOR_COLLISION = "DECELERATE_FOR_COLLISION"
HALT_FOR_COLLISION = "HALT_FOR_COLLISION"
DECELERATE_FOR_SINGULARITY = "DECELERATE_FOR_SINGULARITY"  # raised by the Cartesian source
HALT_FOR_SINGULARITY = "HALT_FOR_SINGULARITY"
JOINT_BOUND = "JOINT_BOUND"                  # a joint at its position limit (minus margin)
VELOCITY_LIMITED = "VELOCITY_LIMITED"
ACCELERATION_LIMITED = "ACCELERATION_LIMITED"
FINAL_CHECK_HOLD = "FINAL_CHECK_HOLD"        # the candidate failed the exact check: brake or hold instead
FAULT = "FAULT"                              # non-finite or malformed request/input: hold

CODES = (NO_WARNING, STALE_INPUT, LINK_LOST, WAIT_FOR_NEUTRAL, DISARMED, DEADMAN_RELEASED, ESTOP_LATCHED,
         WALL_CONTACT, DECELERATE_FOR_WALL, DECELERATE_FOR_COLLISION, HALT_FOR_COLLISION,
         DECELERATE_FOR_SINGULARITY, HALT_FOR_SINGULARITY, JOINT_BOUND, VELOCITY_LIMITED,
         ACCELERATION_LIMITED, FINAL_CHECK_HOLD, FAULT)


@dataclass
class ArmDistance:
    distance_m: float
    pair: tuple[str, str]
    ground_distance_m: float
    ground_link: str
    collision_state: int = 0   # paper 4.3: 0 normal, 1 limited (d <= thr), 2 operator input while limited

    def to_dict(self) -> dict[str, Any]:
        return {"distance_m": self.distance_m, "pair": list(self.pair),
                "ground_distance_m": self.ground_distance_m, "ground_link": self.ground_link,
                "collision_state": self.collision_state}


@dataclass
class SupervisorStatus:
    codes: list[str] = field(default_factory=list)
    source: str = "hold"
    arms: dict[str, ArmDistance] = field(default_factory=dict)
    wall_contacts: list[str] = field(default_factory=list)    # e.g. "long_arm_tool:x+"
    condition_number: float = 1.0
    watchdog_stale: bool = False
    link_lost: bool = False
    deadman_held: bool = False
    estop_latched: bool = False
    request_disarm: bool = False    # link lost and everything at rest: the service should disarm now
    quick_stop: bool = False        # the final check braked at the quick-stop deceleration this tick
    rejected_inputs: int = 0        # running count of malformed requests / inputs
    detail: str = ""

    def add(self, code: str) -> None:
        if code not in self.codes:
            self.codes.append(code)

    def to_dict(self) -> dict[str, Any]:
        return {"codes": list(self.codes) or [NO_WARNING], "source": self.source,
                "arms": {a: d.to_dict() for a, d in self.arms.items()},
                "wall_contacts": list(self.wall_contacts),
                "condition_number": self.condition_number, "watchdog_stale": self.watchdog_stale,
                "link_lost": self.link_lost, "deadman_held": self.deadman_held,
                "estop_latched": self.estop_latched,
                "request_disarm": self.request_disarm, "quick_stop": self.quick_stop,
                "rejected_inputs": self.rejected_inputs,
                "detail": self.detail}
