"""Stage 5: direction-aware self-collision and ground protection (paper 4.3, beyond it and MoveIt Servo).

For every watched pair (arm link, other body) with distance ``d``, witness points ``p_a`` (on the arm) and
``p_o``, and unit normal ``n = (p_a - p_o) / |p_a - p_o|`` (ground: +z), the first-order change of the
distance under a joint step is ``dd = g . dq`` with ``g = n^T (J_pa - J_po)`` (witness-point Jacobians).
Motion that increases the distance is always allowed. The approach ``-g . dq`` is limited to

    min( s(d) * approach_requested,  sqrt(2 a (d - d0)) * dt,  d - d0 ),
    s(d) = clip((d - d0) / (thr - d0), 0, 1)

so approaching motion is scaled down toward zero between the threshold and ``d0``
(``DECELERATE_FOR_COLLISION``; ``HALT_FOR_COLLISION`` when nothing is left), braking first if it comes in
fast. The ground pairs use their own threshold and d0. The paper's three states are reported per arm: 0
normal (d > threshold), 1 limited (d <= threshold), 2 operator input while limited (the request approaches a
pair within the threshold).

Pairs: the closest pair of each arm (robot and ground) is found every tick by one exact distance query over
all pairs (``RobotModel.min_distance``); every pair that was closest while within ``collision_watch_m`` stays
watched (its distance re-read from the same query) until it moves beyond that. The supervisor's final exact
check of the candidate makes the invariant ``d >= d0`` hold regardless of pairs not yet watched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from onboard.model.robot_model import ARMS, DistanceResult, RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.status import DECELERATE_FOR_COLLISION, HALT_FOR_COLLISION, ArmDistance, SupervisorStatus

BUFFER_M = 1e-3  # first-order limits aim this far above d0 (see SelfCollision.constraints)


@dataclass
class ArmMeasure:
    robot: DistanceResult
    ground: DistanceResult
    watched: list[DistanceResult] = field(default_factory=list)   # robot and ground pairs within the watch


_UP = np.array([0.0, 0.0, 1.0])


class SelfCollision:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float) -> None:
        self.model, self.cfg, self.dt_s = model, cfg, dt_s
        self.watch: dict[tuple[str, bool], set[int]] = {(a, g): set() for a in ARMS for g in (False, True)}
        self._parent_joint = [g.parentJoint for g in model.geom.geometryObjects]   # read once, not per tick

    def measure(self, q: np.ndarray) -> dict[str, ArmMeasure]:
        """Exact closest pairs of both arms at ``q`` (robot and ground) plus the watched pairs."""
        out = {}
        m, w = self.model, self.cfg.collision_watch_m
        for arm in ARMS:
            res = {}
            watched: list[DistanceResult] = []
            for ground in (False, True):
                r = m.min_distance(q, arm, ground=ground)
                res[ground] = r
                key = (arm, ground)
                if r.distance_m < w:
                    self.watch[key].add(r.pair_index)
                if self.watch[key]:
                    # the closest pair's result is r itself: read only the other watched pairs
                    ks = sorted(self.watch[key])
                    rest = iter(m.last_pair_results(arm, [k for k in ks if k != r.pair_index], ground=ground))
                    others = [r if k == r.pair_index else next(rest) for k in ks]
                    self.watch[key] = {o.pair_index for o in others if o.distance_m < w}
                    watched += [o for o in others if o.distance_m < w]
            out[arm] = ArmMeasure(res[False], res[True], watched)
        return out

    def is_safe(self, new: dict[str, ArmMeasure], old: dict[str, ArmMeasure]) -> bool:
        """d >= d0 for every arm (robot and ground), or at least not closer than before (liveness from a
        state that already violates it)."""
        c = self.cfg
        for arm in ARMS:
            n, o = new[arm], old[arm]
            if n.robot.distance_m < c.d0_m and n.robot.distance_m < o.robot.distance_m - 1e-9:
                return False
            if n.ground.distance_m < c.ground_d0_m and n.ground.distance_m < o.ground.distance_m - 1e-9:
                return False
        return True

    def _normal_gradient(self, geom_id: int, point: np.ndarray, n: np.ndarray,
                         cache: dict[int, tuple[np.ndarray, np.ndarray]]) -> np.ndarray | None:
        """``n^T J_p`` (nq,) for the point ``p`` on geometry ``geom_id``, without forming ``J_p``: with the
        parent joint's Jacobian [J_v; J_w] (LOCAL_WORLD_ALIGNED at its origin o) and r = p - o,
        J_p = J_v + [w x r] columns, so n^T J_p = n^T J_v + (r x n)^T J_w. None for a static body.
        ``cache`` holds (Jacobian, origin) per joint for this tick."""
        m = self.model
        joint = self._parent_joint[geom_id]
        if joint == 0:
            return None
        hit = cache.get(joint)
        if hit is None:
            hit = (pin.getJointJacobian(m.model, m.data, joint, pin.LOCAL_WORLD_ALIGNED),
                   np.array(m.data.oMi[joint].translation))
            cache[joint] = hit
        J, o = hit
        r = point - o
        rn = np.array([r[1] * n[2] - r[2] * n[1], r[2] * n[0] - r[0] * n[2], r[0] * n[1] - r[1] * n[0]])
        return n @ J[:3] + rn @ J[3:]

    def constraints(self, meas: dict[str, ArmMeasure], dq_req: np.ndarray, status: SupervisorStatus,
                    report: bool = True, restore: bool = False) -> tuple[list[np.ndarray], list[float], dict[str, int]]:
        """Rows ``a`` and bounds ``b`` of ``a . dq <= b`` and the paper's state per arm (needs
        ``model.forward`` and ``pin.computeJointJacobians`` at the configuration ``meas`` was taken at)."""
        c, dt = self.cfg, self.dt_s
        rows: list[np.ndarray] = []
        bounds: list[float] = []
        states: dict[str, int] = {}
        jac_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for arm in ARMS:
            am = meas[arm]
            margin = min(am.robot.distance_m - c.threshold_m, am.ground.distance_m - c.ground_threshold_m)
            state = 0 if margin > 0 else 1
            for r in am.watched:
                ground = self.model.is_ground_pair(r.pair_index)
                thr, d0 = (c.ground_threshold_m, c.ground_d0_m) if ground else (c.threshold_m, c.d0_m)
                if ground:
                    n = _UP
                else:
                    diff = r.point_arm - r.point_other
                    norm = math.sqrt(float(diff @ diff))
                    if norm < 1e-9:
                        continue  # touching: no usable normal; the final check keeps it from getting worse
                    n = diff / norm if r.distance_m >= 0 else -diff / norm
                g = self._normal_gradient(r.geom_arm, r.point_arm, n, jac_cache)
                if g is None:
                    g = np.zeros(self.model.nq)
                if r.geom_other >= 0 and not ground:
                    g_o = self._normal_gradient(r.geom_other, r.point_other, n, jac_cache)
                    if g_o is not None:
                        g = g - g_o
                approach = float(-(g @ dq_req))
                # The first-order limit aims BUFFER_M above d0, so that the second-order part of a step (the
                # witness points move on curves) does not carry the candidate below d0, where the exact final
                # check would have to brake or hold. Inside the buffer, a requested motion (``restore``) may
                # not approach and gives back the lost margin; without a request nothing moves.
                gap_signed = r.distance_m - d0 - BUFFER_M
                gap = max(gap_signed, 0.0)
                s = min(max((r.distance_m - d0) / (thr - d0), 0.0), 1.0)
                brake = math.sqrt(2.0 * c.collision_brake_accel_m_s2 * gap) * dt
                allowed = min(s * max(approach, 0.0), brake, gap)
                if gap_signed < 0.0 and restore:
                    allowed = max(gap_signed, -BUFFER_M)
                rows.append(-g)
                bounds.append(allowed)
                if approach > 0.0 and r.distance_m <= thr:
                    state = 2
                if report and approach > allowed + 1e-12:
                    status.add(HALT_FOR_COLLISION if allowed <= 1e-9 else DECELERATE_FOR_COLLISION)
            states[arm] = state
        return rows, bounds, states

    @staticmethod
    def report(meas: dict[str, ArmMeasure], states: dict[str, int], status: SupervisorStatus) -> None:
        for arm, am in meas.items():
            status.arms[arm] = ArmDistance(am.robot.distance_m, am.robot.pair, am.ground.distance_m,
                                           am.ground.body_arm, states.get(arm, 0))
