"""Measured-state protection: the real robot is guarded, not only the command (DESIGN.md, safety rules).

Every tick the supervisor also evaluates the configuration the drives report. Three conditions, each a named
status and a protective stop (latched until an explicit fault reset; the service quick-stops the drives):

- ``MEASURED_TOO_CLOSE``: a watched pair's *measured* distance below ``d0 - measured_distance_tolerance_m``
  (ground: ``ground_d0 - tol``);
- ``MEASURED_OUTSIDE_WALL``: a walled point's measured position outside its wall by more than
  ``measured_wall_tolerance_m``;
- ``FOLLOWING_ERROR``: the measured joints (each arm with its gripper, every other driven joint alone, named so
  in the reason) farther from the setpoints they were given over the last
  ``LAG_TICKS`` ticks than the tolerance allows. A joint counts only its error *beyond* the range of those
  setpoints (the drive interpolates one period behind, the feedback is one CAN cycle old and a loaded loop runs
  late, so a measurement anywhere between recent setpoints is "following": a lag along the path is not a
  divergence from it). A reading that is ``a`` ticks old (no new TPDO from its drive for ``a`` cycles; the
  caller says so in ``age_ticks``) is judged against the ``LAG_TICKS`` setpoints before it was sampled, the
  window moved ``a`` ticks back (at most ``MAX_AGE_TICKS``; the master declares a PDO timeout before that):
  the drive cannot have followed setpoints it had not been sent yet.

The bound is derived from the distance tolerance, so that following within it keeps the measured state within
the tolerance of a setpoint the supervisor proved >= d0: a joint error ``e_j`` moves a point of its arm by at
most ``e_j * L_j``, ``L_j`` the joint's lever arm (the chain length from its axis to the farthest collision
geometry beyond it, an upper bound over all configurations), so per arm

    sum_j e_j * L_j <= tol      (checked every tick on the measured errors)

and the drives' own following-error window (CiA 402 0x6065), the backup, is the error that would use the whole
tolerance by one joint alone: ``e_j = tol / L_j`` (flippers alike; prismatic grippers ``tol``).

After a (re-)seed the following-error check waits ``SETTLE_TICKS`` (drives just enabled settle onto their
hold position); the distance and wall checks do not wait. After a protective stop the setpoints are re-seeded
from the measurement; from a state already beyond a limit
only getting worse trips the guard again (the floors follow the measurement back up to the limits), so the
operator can back away.
"""

from __future__ import annotations

import math

import numpy as np

from onboard.model.robot_model import RobotModel, containing_cylinder
from onboard.safety.config import SafetyConfig
from onboard.safety.status import FOLLOWING_ERROR, MEASURED_OUTSIDE_WALL, MEASURED_TOO_CLOSE, SupervisorStatus

LAG_TICKS = 20      # setpoints a measurement may lag behind: drive interpolation, feedback transport and late
                    # ticks of a loaded loop (0.1 s at 5 ms); a lag along the path is not a divergence from it
MAX_AGE_TICKS = 20  # the oldest reading the window moves back for (the master's PDO timeout is 20 cycles)
HISTORY = LAG_TICKS + MAX_AGE_TICKS + 1  # setpoints kept: the window of the oldest reading
_AGO = np.arange(HISTORY)
SLACK_M = 1e-3      # a protective stop from a state already beyond a limit needs it to get this much worse
SETTLE_TICKS = 50   # after a (re-)seed the following-error check waits this long (0.25 s at 5 ms): drives just
                    # enabled settle onto their hold position (brake released, position loop taking the load)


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


def displacement_weights(model: RobotModel) -> np.ndarray:
    """Per joint: metres of point displacement per unit of joint error (the lever arm; 1 for the prismatic
    grippers)."""
    w = lever_arms(model)
    for name in model.prismatic_joints:
        w[model.q_index(name)] = 1.0
    return np.maximum(w, 1e-3)


def following_error_bounds(model: RobotModel, cfg: SafetyConfig) -> np.ndarray:
    """The drives' following-error windows ``e_j = tol / L_j`` (rad, m for grippers), q order."""
    return cfg.measured_distance_tolerance_m / displacement_weights(model)


class MeasuredGuard:
    """The three checks of the module docstring on one measured configuration per tick."""

    def __init__(self, model: RobotModel, cfg: SafetyConfig) -> None:
        self.model, self.cfg = model, cfg
        self.bounds = following_error_bounds(model, cfg)
        self.weights = displacement_weights(model)
        # the joints whose errors add up on one body, each chain with the name its reason gives: each arm with
        # its gripper; every other joint alone (a flipper, Baxter's head), except a <mimic> joint, which is
        # where its lead puts it (no drive of its own)
        self._chains: list[tuple[str, np.ndarray]] = [
            (a, np.array([*model.arm_q_indices[a], *(model.q_index(j) for j in (model.gripper_joints.get(a),) if j)],
                         dtype=int))
            for a in model.arms]
        in_chain = {int(i) for _, idx in self._chains for i in idx} | {i for i, *_ in model.mimic_indices}
        self._chains += [(model.joint_names[i], np.array([i])) for i in range(model.nq) if i not in in_chain]
        # the last HISTORY setpoints, a ring: row (self._next - 1 - k) % HISTORY is the one k ticks ago
        self._ring = np.zeros((HISTORY, model.nq))
        self._next = 0
        self._count = 0
        self._settle = SETTLE_TICKS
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
        self._ring[0] = np.asarray(q_setpoint, dtype=float)
        self._next, self._count = 1, 1
        self._settle = SETTLE_TICKS
        self._robot_floor = min(robot, min_robot_m - SLACK_M)
        self._ground_floor = min(ground, min_ground_m - SLACK_M)
        self._wall_ceiling = max(wall, max_excess_m + SLACK_M)

    def note_setpoint(self, q_setpoint: np.ndarray) -> None:
        self._ring[self._next] = np.asarray(q_setpoint, dtype=float)
        self._next = (self._next + 1) % HISTORY
        self._count = min(self._count + 1, HISTORY)

    @property
    def history_length(self) -> int:
        """How many setpoints the guard holds (at most ``HISTORY``)."""
        return self._count

    def _setpoint_range(self, age_ticks: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the lowest and highest of the ``LAG_TICKS + 1`` setpoints ending ``age`` ticks ago (fewer,
        and at least the oldest, while the guard holds fewer)."""
        h = self._ring[(self._next - 1 - _AGO[:self._count]) % HISTORY]   # newest first
        if age_ticks is None:
            w = h[:LAG_TICKS + 1]
            return w.min(axis=0), w.max(axis=0)
        age = np.asarray(age_ticks, dtype=float)
        a_lo, a_hi = age.min(), age.max()
        if a_lo == a_hi:                         # the common case: every reading equally old (NaN is not)
            a = min(int(min(a_lo, MAX_AGE_TICKS)) if a_lo > 0 else 0, self._count - 1)
            w = h[a:a + LAG_TICKS + 1]
            return w.min(axis=0), w.max(axis=0)
        ages = np.where(age > 0, np.minimum(age, min(MAX_AGE_TICKS, self._count - 1)), 0.0).astype(int)  # NaN: 0
        lo, hi = np.empty(len(ages)), np.empty(len(ages))
        for a in set(ages.tolist()):
            cols = ages == a
            w = h[a:a + LAG_TICKS + 1, cols]
            lo[cols], hi[cols] = w.min(axis=0), w.max(axis=0)
        return lo, hi

    def check(self, q_measured: np.ndarray, min_robot_m: float, min_ground_m: float, robot_pair: str,
              max_excess_m: float, wall_frame: str, status: SupervisorStatus,
              age_ticks: np.ndarray | None = None) -> str:
        """"" if the measured state is fine, else why (and the code added to ``status``). ``age_ticks``: per
        joint, how many ticks old the reading is (None: all fresh)."""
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
        if self._settle > 0:
            self._settle -= 1
        elif self._count:
            lo, hi = self._setpoint_range(age_ticks)
            err = np.maximum(np.maximum(lo - q_measured, q_measured - hi), 0.0)
            disp = err * self.weights
            for name, idx in self._chains:
                total = float(np.sum(disp[idx]))
                if total > self.cfg.measured_distance_tolerance_m:
                    status.add(FOLLOWING_ERROR)
                    j = int(idx[np.argmax(disp[idx])])
                    why.append(f"following error moves {name} by up to "
                               f"{total * 1e3:.1f} mm (most: {self.model.joint_names[j]} {err[j]:.4f})")
                    break
        return "; ".join(why)
