"""Stage 5: direction-aware self-collision and ground protection (paper 4.3, beyond it and MoveIt Servo).

For every pair (arm link, other body) within ``collision_watch_m`` with distance ``d``, witness points ``p_a``
(on the arm) and ``p_o``, and unit normal ``n = (p_a - p_o) / |p_a - p_o|`` (ground: +z), the first-order
change of the distance under a joint step is ``dd = g . dq`` with ``g = n^T (J_pa - J_po)`` (witness-point
Jacobians), where only the columns of the joints the motion source commands (its *group*) are kept: the
obstacle side of a pair is never moved to make room (DESIGN.md: only what is commanded moves). Motion that
increases the distance is always allowed. The approach ``-g . dq`` is limited to

    min( s(d) * approach_requested,  sqrt(2 a (d - d0)) * dt,  d - d0 ),
    s(d) = clip((d - d0) / (thr - d0), 0, 1)

so approaching motion is scaled down toward zero between the threshold and ``d0``
(``DECELERATE_FOR_COLLISION``; ``HALT_FOR_COLLISION`` when nothing is left), braking first if it comes in
fast. The ground pairs use their own threshold and d0. The paper's three states are reported per arm: 0
normal (d > threshold), 1 limited (d <= threshold), 2 operator input while limited (the request approaches a
pair within the threshold).

Pairs: *every* pair within ``collision_watch_m`` gets its row, not only each arm's closest, so sliding along
one obstacle into a corner with a second is limited on both (found per arm within the
watch distance, ``RobotModel.near_pairs_pruned``: sphere bounds first, exact distances for the rest; a pair
shared by both arms is constrained once).
The supervisor's final exact check of the candidate compares every such pair (:meth:`is_safe`).

The measure of a configuration (distances, witness points and each watched pair's gradient) is one call of the
compiled kernel where it is built (``CompiledMeasure``, ``onboard/model/native``; issue 14), else the Python path
below (``RobotModel`` queries + :meth:`SelfCollision.gradient`); ``DUALARM_PURE_PYTHON=1`` forces the latter.
Both give the same pairs, distances and gradients (``tests/test_model_measure.py``,
``tests/test_safety_measure_paths.py``).
"""

from __future__ import annotations

import math
import os
import weakref
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from onboard.model.robot_model import DistanceResult, RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.status import DECELERATE_FOR_COLLISION, HALT_FOR_COLLISION, ArmDistance, SupervisorStatus

BUFFER_M = 1e-3  # first-order limits aim this far above d0 (see SelfCollision.constraints)
RESTORE_BELOW_D0_M = 2e-5  # per tick, the separation a requested motion must add to a pair already below d0
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CollisionMeasure:
    """Distances at one configuration: each arm's closest robot and ground pair (for the operator and the
    paper's states) and every pair, robot or ground, within the watch distance (``near``: pair index ->
    result; a pair of both arms appears once)."""

    robot: dict[str, DistanceResult]
    ground: dict[str, DistanceResult]
    near: dict[int, DistanceResult]
    gradients: Mapping[int, np.ndarray | None] | None = None   # per near pair, at q (compiled path)

    def min_robot_m(self) -> float:
        return min(r.distance_m for r in self.robot.values())

    def min_ground_m(self) -> float:
        return min(r.distance_m for r in self.ground.values())


_COMPILED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()   # RobotModel -> CompiledMeasure or None


def compiled_measure(model: RobotModel):
    """The model's compiled measure (built once per model; None without the kernel or with
    ``DUALARM_PURE_PYTHON=1``). Like the model's own data, it is for one thread."""
    if os.environ.get("DUALARM_PURE_PYTHON", "") in ("1", "true", "yes"):
        return None
    if model not in _COMPILED:
        from onboard.model.collision_check import CompiledMeasure
        from onboard.model.native.build import load_kernel

        try:
            _COMPILED[model] = CompiledMeasure(model) if load_kernel() is not None else None
        except RuntimeError:   # a shape the kernel does not handle (a mesh's convex cover): the Python path
            _COMPILED[model] = None
    return _COMPILED[model]


class SelfCollision:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float, compiled: bool | None = None) -> None:
        """``compiled``: use the compiled measure (None: where it is available and handles every shape)."""
        self.model, self.cfg, self.dt_s = model, cfg, dt_s
        self._parent_joint = [g.parentJoint for g in model.geom.geometryObjects]   # read once, not per tick
        self._ground_pairs = {a: list(model.group_ground_pairs[a]) for a in self.model.arms}
        self._compiled = compiled_measure(model) if compiled is not False else None
        if compiled and self._compiled is None:
            raise RuntimeError("the compiled collision measure is not available (kernel not built)")
        self._robot_set = {a: frozenset(int(k) for k in model.robot_pairs[a]) for a in self.model.arms}

    def limits_of(self, pair_index: int) -> tuple[float, float]:
        """(threshold, d0) of a pair: the ground's or the robot's."""
        c = self.cfg
        if self.model.is_ground_pair(pair_index):
            return c.ground_threshold_m, c.ground_d0_m
        return c.threshold_m, c.d0_m

    def measure(self, q: np.ndarray) -> CollisionMeasure:
        """Exact closest pairs of both arms at ``q`` and every pair within ``collision_watch_m`` (runs FK)."""
        m, w = self.model, self.cfg.collision_watch_m
        if self._compiled is not None:
            raw = self._compiled.measure_arrays(q, w)
            if raw is not None:   # None: a non-finite q, left to the Python path (it evaluates every pair)
                return self._from_arrays(q, w, raw)
        robot, ground, near = {}, {}, {}
        for arm in self.model.arms:
            close = m.near_pairs_pruned(q, arm, w)
            robot[arm] = close[0] if close else m.min_distance(q, arm)
            for r in close:
                near.setdefault(r.pair_index, r)
            g = m.min_distance(q, arm, ground=True)     # every ground pair of the arm, analytic
            ground[arm] = g
            for r in m.last_pair_results(arm, self._ground_pairs[arm], ground=True):
                if r.distance_m < w:
                    near.setdefault(r.pair_index, r)
        return CollisionMeasure(robot, ground, near)

    def _from_arrays(self, q: np.ndarray, w: float, raw) -> CollisionMeasure:
        """The compiled kernel's result as a :class:`CollisionMeasure`, in the Python path's order (each arm's
        robot pairs closest first, then its ground pairs)."""
        m = self.model
        pin.forwardKinematics(m.model, m.data, q)   # the contract of measure(): model.data holds the joints at q
        pairs, d, p, g, has_g, closest = raw
        row = {k: i for i, k in enumerate(pairs.tolist())}
        dist = d.tolist()
        order = sorted((i for i in range(len(dist)) if dist[i] < w), key=dist.__getitem__)

        def result(arm: str, k: int) -> DistanceResult:
            i = row[k]
            return m.pair_result(arm, k, dist[i], p[i, :3], p[i, 3:])

        near: dict[int, DistanceResult] = {}
        for arm in self.model.arms:
            robot_set = self._robot_set[arm]
            for i in order:
                k = int(pairs[i])
                if k in robot_set and k not in near:
                    near[k] = result(arm, k)
            for k in self._ground_pairs[arm]:
                if k in row and dist[row[k]] < w and k not in near:
                    near[k] = result(arm, k)
        grads = {k: (g[row[k]] if has_g[row[k]] else None) for k in near}
        return CollisionMeasure({a: result(a, closest[(a, False)]) for a in self.model.arms},
                                {a: result(a, closest[(a, True)]) for a in self.model.arms}, near, grads)

    def is_safe(self, new: CollisionMeasure, old: CollisionMeasure) -> bool:
        """Every watched pair at or above its d0, or at least not closer than it was (liveness from a state
        that already violates it, e.g. a seeded one). A pair below d0 that was not watched before fails."""
        for k, r in new.near.items():
            d0 = self.limits_of(k)[1]
            if r.distance_m >= d0:
                continue
            before = old.near.get(k)
            if before is None or r.distance_m < before.distance_m - 1e-9:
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

    def gradient(self, r: DistanceResult, cache: dict) -> np.ndarray | None:
        """``g`` (nq,) with ``dd = g . dq`` for pair result ``r`` (all joints), None if there is no usable
        normal (touching) or nothing moves either body."""
        ground = self.model.is_ground_pair(r.pair_index)
        if ground:
            n = _UP
        else:
            diff = r.point_arm - r.point_other
            norm = math.sqrt(float(diff @ diff))
            if norm < 1e-9:
                return None  # touching: no usable normal; the final check keeps it from getting worse
            n = diff / norm if r.distance_m >= 0 else -diff / norm
        g = self._normal_gradient(r.geom_arm, r.point_arm, n, cache)
        if r.geom_other >= 0 and not ground:
            g_o = self._normal_gradient(r.geom_other, r.point_other, n, cache)
            if g_o is not None:
                g = -g_o if g is None else g - g_o
        return g

    def constraints(self, meas: CollisionMeasure, dq_req: np.ndarray, group_mask: np.ndarray,
                    status: SupervisorStatus, restore: bool = False,
                    ) -> tuple[list[np.ndarray], list[float], dict[str, int]]:
        """Rows ``a`` (nq, zero outside ``group_mask``) and bounds ``b`` of ``a . dq <= b``, and the paper's
        state per arm (needs ``model.forward`` and ``pin.computeJointJacobians`` at the configuration
        ``meas`` was taken at)."""
        c, dt = self.cfg, self.dt_s
        rows: list[np.ndarray] = []
        bounds: list[float] = []
        states = {arm: 0 if min(meas.robot[arm].distance_m - c.threshold_m,
                                meas.ground[arm].distance_m - c.ground_threshold_m) > 0 else 1
                  for arm in self.model.arms}
        if not np.any(group_mask):
            return rows, bounds, states
        jac_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        arm_of = self.model._link_arm
        grads = meas.gradients
        for k, r in meas.near.items():
            g = grads[k] if grads is not None and k in grads else self.gradient(r, jac_cache)
            if g is None:
                continue
            g = np.where(group_mask, g, 0.0)
            if not np.any(g):
                continue  # neither body of the pair is moved by this source
            thr, d0 = self.limits_of(k)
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
                # inside the buffer: give the lost margin back; below d0 already (a seeded state, a d0 raised by
                # a parameter): separate slowly, RESTORE_BELOW_D0_M a tick, enough to cover the second-order
                # loss of motion along the obstacle, so the arm can still slide and back away
                allowed = max(gap_signed, -BUFFER_M) if r.distance_m >= d0 else -RESTORE_BELOW_D0_M
            rows.append(-g)
            bounds.append(allowed)
            if approach > 0.0 and r.distance_m <= thr:
                for arm in {arm_of.get(r.body_arm), arm_of.get(r.body_other)} - {None}:
                    states[arm] = 2
            if approach > allowed + 1e-12:
                status.add(HALT_FOR_COLLISION if allowed <= 1e-9 else DECELERATE_FOR_COLLISION)
        return rows, bounds, states

    @staticmethod
    def report(meas: CollisionMeasure, states: dict[str, int], status: SupervisorStatus) -> None:
        for arm in meas.robot:
            r, g = meas.robot[arm], meas.ground[arm]
            status.arms[arm] = ArmDistance(r.distance_m, r.pair, g.distance_m, g.body_arm, states.get(arm, 0))
