"""Named reasons why motion is slowed, limited or halted (after MoveIt Servo's ``StatusCode``,
``moveit_servo/utils/datatypes.hpp``), and the per-tick status that lists every active one with the numbers
behind it. Nothing stops silently: every stage that changes a request adds its code."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class StatusCode(StrEnum):
    """Every reason motion is slowed, limited, held or stopped (one vocabulary for the supervisor, the service
    and the operator's HUD; the value is what the logs and telemetry carry)."""

    NO_WARNING = "NO_WARNING"
    STALE_INPUT = "STALE_INPUT"                  # operator input older than safety.stale_input_s
    LINK_LOST = "LINK_LOST"                      # no operator heartbeat for safety.link_lost_s: stop, then disarm
    WAIT_FOR_NEUTRAL = "WAIT_FOR_NEUTRAL"        # after arming / a reset / stale input: sticks neutral, no button
    WAIT_FOR_DEADMAN = "WAIT_FOR_DEADMAN"        # after arming / a reset: release the deadman, then press it again
    DISARMED = "DISARMED"
    DEADMAN_RELEASED = "DEADMAN_RELEASED"
    ESTOP_LATCHED = "ESTOP_LATCHED"              # stop category 1: quick stop at the drives, then brakes
    DRIVE_FAULT = "DRIVE_FAULT"                  # a latched CAN/drive fault: explicit fault reset needed
    PROTECTIVE_STOP = "PROTECTIVE_STOP"          # the measured state broke a limit: latched, fault reset needed
    MEASURED_TOO_CLOSE = "MEASURED_TOO_CLOSE"    # measured configuration below d0 - measured tolerance
    MEASURED_OUTSIDE_WALL = "MEASURED_OUTSIDE_WALL"  # measured walled point outside its wall + tolerance
    FOLLOWING_ERROR = "FOLLOWING_ERROR"          # measured joints diverge from the setpoints beyond the bound
    INTERNAL_ERROR = "INTERNAL_ERROR"            # an exception inside a tick: category 1 stop, reported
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
    MODE_SWITCH_PENDING = "MODE_SWITCH_PENDING"  # teleop: a mode/arm change waits for the arm to be at rest
    JOINT_TARGET_REACHED = "JOINT_TARGET_REACHED"  # joint mode: the arm is at the preset
    PLANNING = "PLANNING"                        # service: a configuration switch is being planned (hold)
    PLANNED_MOTION = "PLANNED_MOTION"            # service: a planned switch is moving the arms
    PLANNER_FAILED = "PLANNER_FAILED"            # service: the last switch found no path (reason in STATUSTEXT)


# the plain names, as the stages import them
NO_WARNING = StatusCode.NO_WARNING
STALE_INPUT = StatusCode.STALE_INPUT
LINK_LOST = StatusCode.LINK_LOST
WAIT_FOR_NEUTRAL = StatusCode.WAIT_FOR_NEUTRAL
WAIT_FOR_DEADMAN = StatusCode.WAIT_FOR_DEADMAN
DISARMED = StatusCode.DISARMED
DEADMAN_RELEASED = StatusCode.DEADMAN_RELEASED
ESTOP_LATCHED = StatusCode.ESTOP_LATCHED
DRIVE_FAULT = StatusCode.DRIVE_FAULT
PROTECTIVE_STOP = StatusCode.PROTECTIVE_STOP
MEASURED_TOO_CLOSE = StatusCode.MEASURED_TOO_CLOSE
MEASURED_OUTSIDE_WALL = StatusCode.MEASURED_OUTSIDE_WALL
FOLLOWING_ERROR = StatusCode.FOLLOWING_ERROR
INTERNAL_ERROR = StatusCode.INTERNAL_ERROR
WALL_CONTACT = StatusCode.WALL_CONTACT
DECELERATE_FOR_WALL = StatusCode.DECELERATE_FOR_WALL
DECELERATE_FOR_COLLISION = StatusCode.DECELERATE_FOR_COLLISION
HALT_FOR_COLLISION = StatusCode.HALT_FOR_COLLISION
DECELERATE_FOR_SINGULARITY = StatusCode.DECELERATE_FOR_SINGULARITY
HALT_FOR_SINGULARITY = StatusCode.HALT_FOR_SINGULARITY
JOINT_BOUND = StatusCode.JOINT_BOUND
VELOCITY_LIMITED = StatusCode.VELOCITY_LIMITED
ACCELERATION_LIMITED = StatusCode.ACCELERATION_LIMITED
FINAL_CHECK_HOLD = StatusCode.FINAL_CHECK_HOLD
FAULT = StatusCode.FAULT
MODE_SWITCH_PENDING = StatusCode.MODE_SWITCH_PENDING
JOINT_TARGET_REACHED = StatusCode.JOINT_TARGET_REACHED
PLANNING = StatusCode.PLANNING
PLANNED_MOTION = StatusCode.PLANNED_MOTION
PLANNER_FAILED = StatusCode.PLANNER_FAILED
CODES = tuple(c.value for c in StatusCode)
# latched stops that only an explicit reset clears
LATCHED_CODES = frozenset({StatusCode.ESTOP_LATCHED, StatusCode.DRIVE_FAULT, StatusCode.PROTECTIVE_STOP})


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
    wall_contacts: list[str] = field(default_factory=list)    # "<frame>:<axis><side>", e.g. "<tool>:x+"
    condition_number: float = 1.0
    watchdog_stale: bool = False
    link_lost: bool = False
    deadman_held: bool = False
    estop_latched: bool = False
    request_disarm: bool = False    # link lost and everything at rest: the service should disarm now
    quick_stop: bool = False        # the final check braked at the quick-stop deceleration this tick
    rejected_inputs: int = 0        # running count of malformed requests / inputs
    group: tuple[int, ...] = ()     # q indices the motion source commanded this tick (all others held)
    measured_min_distance_m: float = float("nan")   # closest robot pair of the drives' measured configuration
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
                "rejected_inputs": self.rejected_inputs, "group": list(self.group),
                "measured_min_distance_m": (self.measured_min_distance_m
                                            if self.measured_min_distance_m == self.measured_min_distance_m
                                            else None),
                "detail": self.detail}
