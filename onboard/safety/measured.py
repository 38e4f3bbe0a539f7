"""Measured-state protection: the real robot is guarded, not only the command (DESIGN.md, safety rules).

Every tick the supervisor also evaluates the configuration the drives report. Three conditions, each a named
status and a protective stop (latched until an explicit fault reset; the service quick-stops the drives):

- ``MEASURED_TOO_CLOSE``: a watched pair's *measured* distance below ``d0 - measured_distance_tolerance_m``
  (ground: ``ground_d0 - tol``);
- ``MEASURED_OUTSIDE_WALL``: a walled point's measured position outside its wall by more than
  ``measured_wall_tolerance_m``;
- ``FOLLOWING_ERROR``: a joint's measured position farther than its bound ``e_j`` from the setpoints it was
  given over the last ``LAG_TICKS`` ticks (the drive interpolates one period behind the setpoint and the
  feedback is one CAN cycle old, so a measurement anywhere between those setpoints is "following").

The bound is derived from the distance tolerance, so that following within it keeps the measured state within
the tolerance of a setpoint that the supervisor proved >= d0: a joint error ``e_j`` moves a point of the arm
by at most ``e_j * L_j``, ``L_j`` the joint's lever arm (the chain length from its axis to the farthest
collision geometry beyond it, an upper bound over all configurations), so with one ``e`` per arm

    sum_j e * L_j <= tol   =>   e = tol / sum_j L_j.

Flippers: ``e = tol / L``; prismatic grippers: ``e = tol / 2`` (two fingers). The same bounds are the drives'
following-error windows (CiA 402 0x6065), so the drive backs the supervisor up.

After a protective stop the setpoints are re-seeded from the measurement; from a state already beyond a limit
only getting worse trips the guard again (the floors follow the measurement back up to the limits), so the
operator can back away.
"""

from __future__ import annotations

import math

import numpy as np

from onboard.model.robot_model import ARMS, FLIPPER_JOINTS, GRIPPER_JOINTS, RobotModel, containing_cylinder
from onboard.safety.config import SafetyConfig
from onboard.safety.status import FOLLOWING_ERROR, MEASURED_OUTSIDE_WALL, MEASURED_TOO_CLOSE, SupervisorStatus

LAG_TICKS = 3       # setpoints a measurement may lag behind (drive interpolation + feedback transport)
SLACK_M = 1e-3      # a protective stop from a state already beyond a limit needs it to get this much worse


def lever_arms(model: RobotModel) -> np.ndarray:
    """Per joint (q order): an upper bound of the distance from the joint's axis origin to any collision
    geometry it moves, over all configurations (joint-to-joint chain lengths plus the geometry's extent)."""
    pm = model.model
    lever = np.zeros(model.nq)
    parents = list(pm.parents)
    for g in model.geom.geometryObjects:
        j = g.parentJoint
        if j == 0:
            continue
        _, H, rho = containing_cylinder(g.geometry)
        reach = float(np.linalg.norm(g.placement.translation)) + math.hypot(H, rho)
        length, k = 0.0, j
        while k != 0:
            idx = pm.joints[k].idx_q
            lever[idx] = max(lever[idx], length + reach)
            length += float(np.linalg.norm(pm.jointPlacements[k].translation))
            k = parents[k]
    return lever


def following_error_bounds(model: RobotModel, cfg: SafetyConfig) -> np.ndarray:
    """``e_j`` (rad, m for grippers) per joint, q order (module docstring)."""
    tol = cfg.measured_distance_tolerance_m
    L = lever_arms(model)
    e = np.full(model.nq, tol)
    for arm in ARMS:
        idx = model.arm_q_indices[arm]
        e[idx] = tol / float(np.sum(L[idx]))
    for name in FLIPPER_JOINTS:
        i = model.q_index(name)
        e[i] = tol / max(L[i], 1e-3)
    for name in GRIPPER_JOINTS.values():
        e[model.q_index(name)] = tol / 2.0
    return e


class MeasuredGuard:
    """The three checks of the module docstring on one measured configuration per tick."""

    def __init__(self, model: RobotModel, cfg: SafetyConfig) -> None:
        self.model, self.cfg = model, cfg
        self.bounds = following_error_bounds(model, cfg)
        self._history: list[np.ndarray] = []
        self._robot_floor = cfg.d0_m - cfg.measured_distance_tolerance_m
        self._ground_floor = cfg.ground_d0_m - cfg.measured_distance_tolerance_m
        self._wall_ceiling = cfg.measured_wall_tolerance_m

    def limits(self) -> tuple[float, float, float]:
        c = self.cfg
        return (c.d0_m - c.measured_distance_tolerance_m, c.ground_d0_m - c.measured_distance_tolerance_m,
                c.measured_wall_tolerance_m)

    def reset(self, q_setpoint: np.ndarray, min_robot_m: float, min_ground_m: float, max_excess_m: float) -> None:
        """After a seed: start the lag history at ``q_setpoint`` and the floors where the robot is."""
        robot, ground, wall = self.limits()
        self._history = [np.array(q_setpoint, dtype=float)]
        self._robot_floor = min(robot, min_robot_m - SLACK_M)
        self._ground_floor = min(ground, min_ground_m - SLACK_M)
        self._wall_ceiling = max(wall, max_excess_m + SLACK_M)

    def note_setpoint(self, q_setpoint: np.ndarray) -> None:
        self._history.append(np.array(q_setpoint, dtype=float))
        if len(self._history) > LAG_TICKS + 1:
            del self._history[0]

    def check(self, q_measured: np.ndarray, min_robot_m: float, min_ground_m: float, robot_pair: str,
              max_excess_m: float, wall_frame: str, status: SupervisorStatus) -> str:
        """"" if the measured state is fine, else why (and the code added to ``status``)."""
        robot, ground, wall = self.limits()
        # floors follow the measurement back up to the limits (module docstring)
        self._robot_floor = min(robot, max(self._robot_floor, min_robot_m - SLACK_M))
        self._ground_floor = min(ground, max(self._ground_floor, min_ground_m - SLACK_M))
        self._wall_ceiling = max(wall, min(self._wall_ceiling, max_excess_m + SLACK_M))
        why = []
        if min_robot_m < self._robot_floor:
            status.add(MEASURED_TOO_CLOSE)
            why.append(f"measured distance {min_robot_m * 1e3:.1f} mm ({robot_pair}) below "
                       f"{self._robot_floor * 1e3:.1f} mm")
        if min_ground_m < self._ground_floor:
            status.add(MEASURED_TOO_CLOSE)
            why.append(f"measured ground distance {min_ground_m * 1e3:.1f} mm below "
                       f"{self._ground_floor * 1e3:.1f} mm")
        if max_excess_m > self._wall_ceiling:
            status.add(MEASURED_OUTSIDE_WALL)
            why.append(f"measured {wall_frame} {max_excess_m * 1e3:.1f} mm outside its wall")
        if self._history:
            h = np.array(self._history)
            lo, hi = h.min(axis=0), h.max(axis=0)
            err = np.maximum(lo - q_measured, q_measured - hi)
            over = np.flatnonzero(err > self.bounds)
            if over.size:
                status.add(FOLLOWING_ERROR)
                j = int(over[np.argmax(err[over] / self.bounds[over])])
                why.append(f"{self.model.joint_names[j]} {err[j]:.4f} from its setpoints "
                           f"(bound {self.bounds[j]:.4f})")
        return "; ".join(why)
