"""The safety supervisor: the last stage before the motors for every source of motion (teleop, joint mode,
planned trajectories, base driving). One :meth:`Supervisor.tick` per control-loop period turns a
:class:`MotionRequest` into a safe setpoint and a status. "Hold" is a valid output; "no output" is not.

Only what is commanded moves: a request names its *group* (the joints the source commands); every other joint
keeps its setpoint bit for bit (one still moving when the group changed only decelerates to rest), and the
walls, the collision constraints and the final check change the group's joints only.

Stages, in order (each in its own file):
1-3. the operator state (``operator_state.py``): armed and owner, stale input, lost link, deadman, latched
   e-stop and faults, neutral sticks and a fresh deadman press after every (re)start; plus the measured-state
   protection (``measured.py``: measured distances, walls, following error -> protective stop)
   -> any of them: "hold" (the gate ramps the joints down within their acceleration limits) and the tracks
   decelerate to zero (quick-stop deceleration for e-stop and lost link);
4. workspace walls (``walls.py``)  5. self-collision and ground, every watched pair (``self_collision.py``)
   -> linear constraints on the group's joint step, solved by projection (``projection.py``);
6. joint gate (``joint_gate.py``): position / velocity / acceleration limits, non-finite -> hold + FAULT.
Then a final exact check of the candidate: every watched pair >= its d0, every walled frame within its box
(+ tolerance), or at least no worse than the current setpoint. If it fails, the gate-feasible braking step is
tried, then the quick-stop brake, then a plain hold (``FINAL_CHECK_HOLD``). So the geometric invariants hold
whatever the multi-pair or second-order subtleties of stages 4-5.

The supervisor owns the "last setpoint" (seed it from measured positions with :meth:`seed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from onboard.config import ConfigError
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.joint_gate import JointGate
from onboard.safety.measured import MeasuredGuard
from onboard.safety.motion_request import SOURCES, MotionRequest
from onboard.safety.operator_state import OperatorState
from onboard.safety.projection import project_onto_halfspaces
from onboard.safety.self_collision import CollisionMeasure, SelfCollision
from onboard.safety.status import FAULT, FINAL_CHECK_HOLD, PROTECTIVE_STOP, VELOCITY_LIMITED, SupervisorStatus
from onboard.safety.walls import Walls
from onboard.teleop.operator_input import OperatorInput


class SupervisorNotSeededError(RuntimeError):
    """tick() before seed(): the supervisor needs the measured joint positions to start from."""


@dataclass
class TickOutput:
    q_setpoint: np.ndarray              # all joints (RobotModel.joint_names order): arms, grippers, flippers
    track_velocity_rad_s: np.ndarray    # left, right sprocket
    status: SupervisorStatus


@dataclass(frozen=True)
class _Stages:
    """Everything that depends on the configuration: rebuilt whole by :meth:`Supervisor.reconfigure`."""

    cfg: SafetyConfig
    walls: Walls
    collision: SelfCollision
    gate: JointGate
    measured: MeasuredGuard


class Supervisor:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float, compiled: bool | None = None) -> None:
        """``compiled``: the collision measure's path (``self_collision.py``; None: the compiled kernel where it
        is built)."""
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"loop period dt_s = {dt_s}: must be a positive number of seconds")
        self.model, self.dt_s, self._compiled = model, dt_s, compiled
        self._stages = self._build(cfg)
        self.operator = OperatorState(cfg.stale_input_s, cfg.link_lost_s, cfg.neutral_tolerance)
        self.rejected_inputs = 0
        self.q: np.ndarray | None = None
        self.dq_last = np.zeros(model.nq)
        self.track = np.zeros(2)
        self._meas: CollisionMeasure | None = None
        self._excess: np.ndarray | None = None

    def _build(self, cfg: SafetyConfig) -> _Stages:
        cfg.validate()
        m, dt = self.model, self.dt_s
        return _Stages(cfg, Walls(m, cfg, dt), SelfCollision(m, cfg, dt, self._compiled), JointGate(m, cfg, dt),
                       MeasuredGuard(m, cfg))

    # the stages of the current configuration (read-only views)
    cfg = property(lambda self: self._stages.cfg)
    walls = property(lambda self: self._stages.walls)
    collision = property(lambda self: self._stages.collision)
    gate = property(lambda self: self._stages.gate)

    @property
    def following_error_bounds(self) -> np.ndarray:
        """Per joint (q order): the measured-vs-setpoint bound, also the drives' following-error window."""
        return self._stages.measured.bounds.copy()

    def reconfigure(self, cfg: SafetyConfig) -> None:
        """Validate ``cfg`` whole and build every stage from it, then swap (call between ticks). On any error
        the old configuration stays and ConfigError says why."""
        try:
            new = self._build(cfg)
        except ConfigError:
            raise
        except (KeyError, ValueError) as e:
            raise ConfigError(f"safety: {e}") from e
        self._stages = new
        op = self.operator
        op.stale_input_s, op.link_lost_s, op.neutral_tolerance = cfg.stale_input_s, cfg.link_lost_s, \
            cfg.neutral_tolerance
        if self.q is not None:
            self._meas, self._excess = self._evaluate(self.q)
            new.measured.reset(self.q, self._meas.min_robot_m(), self._meas.min_ground_m(),
                               float(np.max(self._excess)))

    # ------------------------------------------------------------------ state
    def seed(self, q_measured: np.ndarray) -> None:
        """Start from measured joint positions (RobotModel order), at rest. Motion needs neutral sticks and a
        fresh deadman press afterwards (a re-seed follows a reset, which never restarts). A URDF ``<mimic>``
        joint starts where its lead puts it (:meth:`_follow_leads`)."""
        q = np.array(q_measured, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"seed: expected {self.model.nq} finite joint positions, got {q!r}")
        self.model.apply_mimic(q)
        self.q = q
        self.dq_last = np.zeros(self.model.nq)
        self.track = np.zeros(2)
        self._meas, self._excess = self._evaluate(q)
        self._stages.measured.reset(q, self._meas.min_robot_m(), self._meas.min_ground_m(),
                                    float(np.max(self._excess)))
        self.operator._restart_guard()

    @property
    def q_setpoint(self) -> np.ndarray:
        if self.q is None:
            raise SupervisorNotSeededError("call Supervisor.seed(q_measured) before tick()")
        return self.q.copy()

    # ------------------------------------------------------------------ helpers
    def _valid(self, req: MotionRequest) -> str:
        try:
            qd = np.asarray(req.q_desired, dtype=float)
            tv = np.asarray(req.track_velocity_rad_s, dtype=float)
            group = [int(i) for i in req.group]
        except (TypeError, ValueError):
            return "request arrays are not numeric"
        if req.source not in SOURCES:
            return f"unknown source {req.source!r}"
        if qd.shape != (self.model.nq,) or tv.shape != (2,):
            return f"q_desired must have {self.model.nq} values and track_velocity_rad_s 2"
        if any(i < 0 or i >= self.model.nq for i in group):
            return f"group {req.group!r}: joint indices must be in 0..{self.model.nq - 1}"
        if not (np.all(np.isfinite(qd)) and np.all(np.isfinite(tv))):
            return "non-finite value in the request"
        if req.tool_twist is not None or req.dq_per_twist is not None:
            try:
                tw, M = np.asarray(req.tool_twist, dtype=float), np.asarray(req.dq_per_twist, dtype=float)
            except (TypeError, ValueError):   # not numbers: refused like the rest, not raised out of tick
                return "tool_twist / dq_per_twist malformed or non-finite"
            if tw.shape != (6,) or M.shape != (self.model.nq, 6) or not (np.all(np.isfinite(tw))
                                                                       and np.all(np.isfinite(M))):
                return "tool_twist / dq_per_twist malformed or non-finite"
        return ""

    def _evaluate(self, q: np.ndarray) -> tuple[CollisionMeasure, np.ndarray]:
        """Watched pairs and wall excess of every walled frame at ``q``."""
        meas = self.collision.measure(q)                    # runs FK of the joints at q
        # the walled frames at q too (the distance queries update joint placements, not frames)
        pin.updateFramePlacements(self.model.model, self.model.data)
        return meas, self.walls.excess(self.walls.positions())

    def _check(self, q_cand: np.ndarray) -> tuple[bool, CollisionMeasure, np.ndarray]:
        meas, excess = self._evaluate(q_cand)
        tol = self.cfg.wall_tolerance_m
        walls_ok = bool(np.all((excess <= tol) | (excess <= self._excess + 1e-9)))
        return walls_ok and self.collision.is_safe(meas, self._meas), meas, excess

    def _check_measured(self, q_measured: np.ndarray, st: SupervisorStatus,
                        age_ticks: np.ndarray | None = None) -> None:
        """Measured-state protection (``measured.py``): a violation latches a protective stop."""
        q = np.asarray(q_measured, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            st.add(FAULT)
            st.detail = st.detail or "measured joint positions missing or non-finite"
            self.operator.report_fault(PROTECTIVE_STOP, "measured joint positions missing or non-finite")
            return
        meas, excess = self._evaluate(q)
        robot = min(meas.robot.values(), key=lambda r: r.distance_m)
        i = int(np.argmax(excess))
        why = self._stages.measured.check(q, robot.distance_m, meas.min_ground_m(), "|".join(robot.pair),
                                          float(excess[i]), self.walls.frames[i][1], st, age_ticks)
        st.measured_min_distance_m = robot.distance_m
        if why:
            self.operator.report_fault(PROTECTIVE_STOP, why)
            st.detail = st.detail or why

    def _follow_leads(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``dq`` with every URDF ``<mimic>`` joint's step set so that it ends where its lead puts it
        (multiplier x lead + offset, within its limits): the joint has no drive of its own (a gripper's second
        finger), so the configuration the final check judges is the one the robot will be in, whatever the
        request, the projection or the gate did to it alone. A follower whose lead does not move and which is
        not moved keeps its setpoint bit for bit."""
        mimic = self.model.mimic_indices
        if not mimic:
            return dq
        target = self.model.apply_mimic(q + dq)
        out = dq.copy()
        for i, lead, _, _ in mimic:
            if dq[lead] != 0.0 or dq[i] != 0.0:
                out[i] = target[i] - q[i]
        return out

    # ------------------------------------------------------------------ the tick
    def tick(self, request: MotionRequest, inp: OperatorInput | None, now_s: float,
             operator_heartbeat_age_s: float, q_measured: np.ndarray | None = None,
             measured_age_ticks: np.ndarray | None = None) -> TickOutput:
        """One period: ``request`` from the motion source, the latest operator input, the age of the owner's
        heartbeat and, on the robot, the drives' measured configuration (RobotModel order) with, per joint, how
        many ticks old each reading is (``measured.py``; None: all fresh)."""
        if self.q is None:
            raise SupervisorNotSeededError("call Supervisor.seed(q_measured) before tick()")
        m, dt, cfg = self.model, self.dt_s, self.cfg
        st = SupervisorStatus(source=getattr(request, "source", "hold"))
        problem = self._valid(request) if isinstance(request, MotionRequest) else "not a MotionRequest"
        if inp is not None and not all(math.isfinite(v) for v in (inp.x, inp.y, inp.z, inp.r, inp.stamp_s)):
            problem = problem or "non-finite operator input"
            inp = None
        if problem:
            self.rejected_inputs += 1
            st.add(FAULT)
            st.detail = problem
        if q_measured is not None:
            self._check_measured(q_measured, st, measured_age_ticks)
        # 1-3: the operator state (every active reason is reported)
        ok = self.operator.step(inp, now_s, operator_heartbeat_age_s, st)
        move = ok and not problem
        q = self.q
        group = np.zeros(m.nq, dtype=bool)
        if move:
            group[list(request.group)] = True
            dq_req = np.where(group, np.asarray(request.q_desired, dtype=float) - q, 0.0)
            lim = cfg.track_velocity_limit_rad_s if m.description.tracks else 0.0   # no tracks: nothing to drive
            track_target = np.minimum(np.maximum(np.asarray(request.track_velocity_rad_s, dtype=float), -lim), lim)
            if m.description.tracks and np.any(track_target != request.track_velocity_rad_s):
                st.add(VELOCITY_LIMITED)
            st.condition_number = float(request.condition_number)
            for c in request.codes:
                st.add(c)
        else:
            dq_req = np.zeros(m.nq)
            track_target = np.zeros(2)
        st.group = tuple(np.flatnonzero(group).tolist())
        # 4-5: constraints at the current setpoint, on the group's joints only
        m.forward(q)
        pin.computeJointJacobians(m.model, m.data)
        positions = self.walls.positions()
        if move and request.tool_twist is not None and request.arm is not None:
            arm = request.arm
            i = [f for _, f in self.walls.frames].index(m.description.arm(arm).tool_frame)
            tw = np.asarray(request.tool_twist, dtype=float)
            tw2 = self.walls.clip_twist(arm, positions[i], tw, st)
            if np.any(tw2 != tw):
                M = np.where(group[:, None], np.asarray(request.dq_per_twist, dtype=float), 0.0)
                dq_req = dq_req + M @ (tw2 - tw)
        restore = bool(np.any(dq_req))  # only a requested motion may give back margin lost to curvature
        rows_w, b_w = self.walls.constraints(positions, dq_req, group, st, restore=restore)
        rows_c, b_c, states = self.collision.constraints(self._meas, dq_req, group, st, restore=restore)
        rows = rows_w + rows_c
        dq = dq_req
        if rows:
            A, b = np.array(rows), np.array(b_w + b_c)
            dq = project_onto_halfspaces(dq_req, A, b)
            # The joint gate's box (limits, velocity, acceleration) joins the projection where the first
            # result leaves it: clipping a joint afterwards would turn the step off the constraints (e.g. a
            # joint at its bound while the tool slides along a wall) and leave the final check to brake.
            lo, hi = self.gate.box(q, self.dq_last)
            for _ in range(3):
                out = group & (lo <= hi) & ((dq < lo - 1e-12) | (dq > hi + 1e-12))
                if not np.any(out):
                    break
                extra_rows, extra_b = [], []
                for j in np.flatnonzero(out):
                    e = np.zeros(m.nq)
                    e[j] = 1.0
                    extra_rows += [e, -e]
                    extra_b += [hi[j], -lo[j]]
                A, b = np.vstack([A, extra_rows]), np.concatenate([b, extra_b])
                dq = project_onto_halfspaces(dq_req, A, b, max_iter=40)
            dq = np.where(group, dq, 0.0)   # exact zeros outside the group (the rows are zero there)
        # 6: joint gate (a joint outside the group that is still moving only brakes: its request is zero)
        dq = self.gate.limit(q, self.dq_last, dq, st)
        if not np.all(np.isfinite(dq)):
            st.add(FAULT)
            dq = self.gate.limit(q, self.dq_last, np.zeros(m.nq), None)
        dq = self._follow_leads(q, dq)
        # final exact check, with braking and hold as fall-backs
        ok_c, meas, excess = self._check(q + dq)
        st.quick_stop = False
        if not ok_c:
            st.add(FINAL_CHECK_HOLD)
            dq = self._follow_leads(q, self.gate.limit(q, self.dq_last, np.zeros(m.nq), None))
            ok_c, meas, excess = self._check(q + dq)
            if not ok_c:  # the profile brake is not enough: brake at the quick-stop deceleration
                st.quick_stop = True
                dq = self._follow_leads(
                    q, self.gate.limit(q, self.dq_last, np.zeros(m.nq), None, cfg.quick_stop_accel_scale))
                ok_c, meas, excess = self._check(q + dq)
                if not ok_c:  # nothing short of stopping now keeps the invariant: stop (reported, logged)
                    dq = np.zeros(m.nq)
                    meas, excess = self._check(q)[1:]
        # tracks: velocity and acceleration limits (quick stop for e-stop / lost link)
        quick = st.estop_latched or st.link_lost
        a = cfg.track_quick_stop_rad_s2 if quick else cfg.track_accel_limit_rad_s2
        self.track = self.track + np.minimum(np.maximum(track_target - self.track, -a * dt), a * dt)
        # commit
        self.q = q + dq
        self.dq_last = dq
        self._meas, self._excess = meas, excess
        self._stages.measured.note_setpoint(self.q)
        self.collision.report(meas, states, st)
        st.rejected_inputs = self.rejected_inputs
        st.request_disarm = st.link_lost and self.operator.armed and not np.any(dq) and not np.any(self.track)
        return TickOutput(self.q.copy(), self.track.copy(), st)
