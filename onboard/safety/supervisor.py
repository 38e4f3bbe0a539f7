"""The safety supervisor: the last stage before the motors for every source of motion (teleop, joint mode,
planned trajectories, base driving). One :meth:`Supervisor.tick` per control-loop period turns a
:class:`MotionRequest` into a safe setpoint and a status. "Hold" is a valid output; "no output" is not.

Stages, in the order of issue 3 (each in its own file):
1. watchdog and authority (``watchdog.py``)  2. deadman (``deadman.py``)  3. e-stop (``estop.py``)
   -> any of them: the arm target becomes "hold" (the gate ramps the joints down within their acceleration
   limits) and the tracks decelerate to zero (quick-stop deceleration for e-stop and lost link);
4. workspace walls (``walls.py``)  5. self-collision and ground (``self_collision.py``)
   -> linear constraints on the joint step, solved by projection (``projection.py``);
6. joint gate (``joint_gate.py``): position / velocity / acceleration limits, non-finite -> hold + FAULT.
Then a final exact check of the candidate: every arm's minimum distance (recomputed over all pairs) >= d0,
ground >= ground d0, every walled frame within its box (+ tolerance), or at least no worse than the current
setpoint. If it fails, the gate-feasible braking step is tried, then a plain hold (``FINAL_CHECK_HOLD``).
So the geometric invariants hold whatever the multi-pair or second-order subtleties of stages 4-5.

The supervisor owns the "last setpoint" (seed it from measured positions with :meth:`seed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.deadman import deadman_allows_motion
from onboard.safety.estop import EStop
from onboard.safety.joint_gate import JointGate
from onboard.safety.motion_request import SOURCES, MotionRequest
from onboard.safety.projection import project_onto_halfspaces
from onboard.safety.self_collision import ArmMeasure, SelfCollision
from onboard.safety.status import FAULT, FINAL_CHECK_HOLD, VELOCITY_LIMITED, SupervisorStatus
from onboard.safety.walls import Walls
from onboard.safety.watchdog import Watchdog
from onboard.teleop.operator_input import OperatorInput


class SupervisorNotSeededError(RuntimeError):
    """tick() before seed(): the supervisor needs the measured joint positions to start from."""


@dataclass
class TickOutput:
    q_setpoint: np.ndarray              # all joints (RobotModel.joint_names order): arms, grippers, flippers
    track_velocity_rad_s: np.ndarray    # left, right sprocket
    status: SupervisorStatus


class Supervisor:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float) -> None:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"loop period dt_s = {dt_s}: must be a positive number of seconds")
        cfg.validate()
        self.model, self.cfg, self.dt_s = model, cfg, dt_s
        self.watchdog = Watchdog(cfg.stale_input_s, cfg.link_lost_s, cfg.neutral_tolerance)
        self.estop = EStop(cfg.neutral_tolerance)
        self.walls = Walls(model, cfg, dt_s)
        self.collision = SelfCollision(model, cfg, dt_s)
        self.gate = JointGate(model, cfg, dt_s)
        self.rejected_inputs = 0
        self.q: np.ndarray | None = None
        self.dq_last = np.zeros(model.nq)
        self.track = np.zeros(2)
        self._meas: dict[str, ArmMeasure] | None = None
        self._excess: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    def seed(self, q_measured: np.ndarray) -> None:
        """Start from measured joint positions (RobotModel order), at rest."""
        q = np.array(q_measured, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"seed: expected {self.model.nq} finite joint positions, got {q!r}")
        self.q = q
        self.dq_last = np.zeros(self.model.nq)
        self.track = np.zeros(2)
        self._meas = self.collision.measure(q)       # FK of the joints at q
        pin.updateFramePlacements(self.model.model, self.model.data)
        self._excess = self.walls.excess(self.walls.positions())

    @property
    def q_setpoint(self) -> np.ndarray:
        if self.q is None:
            raise SupervisorNotSeededError("call Supervisor.seed(q_measured) before tick()")
        return self.q.copy()

    def reset_estop(self, inp: OperatorInput | None) -> bool:
        """Explicit e-stop reset (accepted with sticks neutral only); True if the e-stop is now clear."""
        return self.estop.reset(inp)

    # ------------------------------------------------------------------ helpers
    def _valid(self, req: MotionRequest) -> str:
        try:
            qd = np.asarray(req.q_desired, dtype=float)
            tv = np.asarray(req.track_velocity_rad_s, dtype=float)
        except (TypeError, ValueError):
            return "request arrays are not numeric"
        if req.source not in SOURCES:
            return f"unknown source {req.source!r}"
        if qd.shape != (self.model.nq,) or tv.shape != (2,):
            return f"q_desired must have {self.model.nq} values and track_velocity_rad_s 2"
        if not (np.all(np.isfinite(qd)) and np.all(np.isfinite(tv))):
            return "non-finite value in the request"
        if req.tool_twist is not None or req.dq_per_twist is not None:
            tw, M = np.asarray(req.tool_twist, dtype=float), np.asarray(req.dq_per_twist, dtype=float)
            if tw.shape != (6,) or M.shape != (self.model.nq, 6) or not (np.all(np.isfinite(tw))
                                                                       and np.all(np.isfinite(M))):
                return "tool_twist / dq_per_twist malformed or non-finite"
        return ""

    def _check(self, q_cand: np.ndarray) -> tuple[bool, dict[str, ArmMeasure], np.ndarray]:
        meas = self.collision.measure(q_cand)              # runs FK of the joints at q_cand
        # the walled frames at q_cand too (the distance queries update joint placements, not frames)
        pin.updateFramePlacements(self.model.model, self.model.data)
        excess = self.walls.excess(self.walls.positions())
        tol = self.cfg.wall_tolerance_m
        walls_ok = bool(np.all((excess <= tol) | (excess <= self._excess + 1e-9)))
        return walls_ok and self.collision.is_safe(meas, self._meas), meas, excess

    # ------------------------------------------------------------------ the tick
    def tick(self, request: MotionRequest, inp: OperatorInput | None, now_s: float,
             operator_heartbeat_age_s: float, armed: bool) -> TickOutput:
        if self.q is None:
            raise SupervisorNotSeededError("call Supervisor.seed(q_measured) before tick()")
        m, dt = self.model, self.dt_s
        st = SupervisorStatus(source=getattr(request, "source", "hold"))
        problem = self._valid(request) if isinstance(request, MotionRequest) else "not a MotionRequest"
        if inp is not None and not all(math.isfinite(v) for v in (inp.x, inp.y, inp.z, inp.r, inp.stamp_s)):
            problem = problem or "non-finite operator input"
            inp = None
        if problem:
            self.rejected_inputs += 1
            st.add(FAULT)
            st.detail = problem
        # 1-3: authority, deadman, e-stop (evaluate all, to report every active reason)
        ok = self.watchdog.allows_motion(inp, now_s, operator_heartbeat_age_s, armed, st)
        ok = deadman_allows_motion(inp, st) and ok
        ok = self.estop.allows_motion(inp, st) and ok
        move = ok and not problem
        q = self.q
        if move:
            dq_req = np.asarray(request.q_desired, dtype=float) - q
            lim = self.cfg.track_velocity_limit_rad_s
            track_target = np.minimum(np.maximum(np.asarray(request.track_velocity_rad_s, dtype=float), -lim), lim)
            if np.any(track_target != request.track_velocity_rad_s):
                st.add(VELOCITY_LIMITED)
            st.condition_number = float(request.condition_number)
            for c in request.codes:
                st.add(c)
        else:
            dq_req = np.zeros(m.nq)
            track_target = np.zeros(2)
        # 4-5: constraints at the current setpoint
        m.forward(q)
        pin.computeJointJacobians(m.model, m.data)
        positions = self.walls.positions()
        if move and request.tool_twist is not None and request.arm is not None:
            arm = request.arm
            i = [f for _, f in self.walls.frames].index(f"{arm}_tool")
            tw = np.asarray(request.tool_twist, dtype=float)
            tw2 = self.walls.clip_twist(arm, positions[i], tw, st)
            if np.any(tw2 != tw):
                dq_req = dq_req + np.asarray(request.dq_per_twist, dtype=float) @ (tw2 - tw)
        restore = bool(np.any(dq_req))  # only a requested motion may give back margin lost to curvature
        rows_w, b_w = self.walls.constraints(positions, dq_req, st, restore=restore)
        rows_c, b_c, states = self.collision.constraints(self._meas, dq_req, st, restore=restore)
        rows = rows_w + rows_c
        dq = dq_req
        if rows:
            dq = project_onto_halfspaces(dq_req, np.array(rows), np.array(b_w + b_c))
        # 6: joint gate
        dq = self.gate.limit(q, self.dq_last, dq, st)
        if not np.all(np.isfinite(dq)):
            st.add(FAULT)
            dq = self.gate.limit(q, self.dq_last, np.zeros(m.nq), None)
        # final exact check, with braking and hold as fall-backs
        ok_c, meas, excess = self._check(q + dq)
        st.quick_stop = False
        if not ok_c:
            st.add(FINAL_CHECK_HOLD)
            dq = self.gate.limit(q, self.dq_last, np.zeros(m.nq), None)
            ok_c, meas, excess = self._check(q + dq)
            if not ok_c:  # the profile brake is not enough: brake at the quick-stop deceleration
                st.quick_stop = True
                dq = self.gate.limit(q, self.dq_last, np.zeros(m.nq), None, self.cfg.quick_stop_accel_scale)
                ok_c, meas, excess = self._check(q + dq)
                if not ok_c:  # nothing short of stopping now keeps the invariant: stop (reported, logged)
                    dq = np.zeros(m.nq)
                    meas, excess = self._check(q)[1:]
        # tracks: velocity and acceleration limits (quick stop for e-stop / lost link)
        quick = st.estop_latched or st.link_lost
        a = self.cfg.track_quick_stop_rad_s2 if quick else self.cfg.track_accel_limit_rad_s2
        self.track = self.track + np.minimum(np.maximum(track_target - self.track, -a * dt), a * dt)
        # commit
        self.q = q + dq
        self.dq_last = dq
        self._meas, self._excess = meas, excess
        self.collision.report(meas, states, st)
        st.rejected_inputs = self.rejected_inputs
        st.request_disarm = st.link_lost and not np.any(dq) and not np.any(self.track)
        return TickOutput(self.q.copy(), self.track.copy(), st)
