"""The teleop controller: one :class:`MotionRequest` per tick from the operator input and the current
setpoints. It decides *what the operator asks for*, never whether it is safe (that is ``onboard/safety``).

Per tick, in the selected mode (``mode_state.py``):
- cartesian: sticks (x forward, y right, z up, r tool yaw clockwise) -> tool twist in the arm base frame,
  slewed with ``tool_accel_m_s2``, the tool orientation held by a proportional correction toward a reference
  rotation (which integrates the yaw command), solved by ``cartesian_ik.py``;
- joint: while a preset button (``preset_folded`` / ``preset_extended``) is held with the deadman, the
  selected arm moves toward that preset with eq. 1 (``joint_mode.py``); releasing it stops (in the other
  modes a preset press starts the planned switch instead, which the service runs);
- base: sticks x / r -> forward speed / turn rate (``base_drive.py``).
In every mode the d-pad functions drive the tracks, the flipper buttons move the flippers and the gripper
buttons the selected arm's gripper. Without the deadman held nothing is requested (the supervisor enforces it
anyway; here it keeps the ramps at zero so motion restarts smoothly). Edge functions are taken once per new
input (``OperatorInput.seq``), since the loop may see the same input on several ticks.

Each request names its group (``MotionRequest.group``): the selected arm's joints in Cartesian and joint mode,
plus the gripper or a flipper while its buttons are held; in base mode only the flippers' buttons add joints.
The supervisor moves nothing else.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.motion_request import MotionRequest
from onboard.teleop.base_drive import BaseDrive
from onboard.teleop.cartesian_ik import CartesianIk
from onboard.teleop.config import TeleopConfig
from onboard.teleop.input_filter import shape_axis
from onboard.teleop.joint_mode import at_target, joint_mode_step
from onboard.teleop.mode_state import ModeState
from onboard.teleop.operator_input import OperatorInput
from onboard.teleop.rate_limiter import slew


class TeleopController:
    def __init__(self, model: RobotModel, presets: Presets, cfg: TeleopConfig, dt_s: float) -> None:
        if not (dt_s > 0.0):
            raise ValueError(f"loop period dt_s = {dt_s}: must be > 0")
        self.model, self.presets, self.cfg, self.dt_s = model, presets, cfg, dt_s
        self.state = ModeState(cfg.initial_mode, cfg.initial_arm, arms=model.arms)
        self.ik = CartesianIk(model, cfg)
        self.base = BaseDrive(cfg, dt_s)
        self.twist = np.zeros(6)
        self.joint_target: dict[str, np.ndarray] = {}
        self._R_ref: np.ndarray | None = None
        self._q_prev: np.ndarray | None = None
        self._last_seq: int | None = None
        desc = model.description
        # front / rear flipper buttons move the description's first / second flipper (none: ignored)
        self._flipper_idx = [model.q_index(j) for j in desc.flippers[:2]]
        self._gripper = {a.name: (model.q_index(a.gripper_joint) if a.gripper_joint else None) for a in desc.arms}
        # which way the jaw closes: away from the presets' open value, toward the far end of the joint's range
        # (ours: 0 = fully open, the value grows as it closes; Baxter's fingers: open at their upper limit)
        self._close_sign = {
            a: 1.0 if presets.gripper_open(g) <= 0.5 * (model.lower[g] + model.upper[g]) else -1.0
            for a, g in self._gripper.items() if g is not None
        }
        self._arm_idx = np.concatenate([model.arm_q_indices[a] for a in model.arms])
        # per-tick twist slew step: linear tool_accel, angular 4 x tool_accel (times dt)
        self._twist_step = np.array([cfg.tool_accel_m_s2] * 3 + [4.0 * cfg.tool_accel_m_s2] * 3) * dt_s

    def reconfigure(self, cfg: TeleopConfig) -> None:
        """New settings between two ticks; the mode, the arm and the base's current speed are kept."""
        self.cfg = cfg
        self.ik = CartesianIk(self.model, cfg)
        self.base.cfg = cfg
        self._twist_step = np.array([cfg.tool_accel_m_s2] * 3 + [4.0 * cfg.tool_accel_m_s2] * 3) * self.dt_s

    @property
    def mode(self) -> str:
        return self.state.mode

    @property
    def arm(self) -> str:
        return self.state.arm

    # ------------------------------------------------------------------ edges and state
    def _take_edges(self, inp: OperatorInput) -> None:
        if inp.seq == self._last_seq:
            return
        self._last_seq = inp.seq
        p = inp.pressed
        if "mode_cartesian" in p:
            self.state.request(mode="cartesian")
        if "mode_joint" in p:
            self.state.request(mode="joint")
        if "mode_base" in p:
            self.state.request(mode="base")
        if "select_other_arm" in p:
            self.state.request(arm=self.state.other_arm())

    def _at_rest(self, q: np.ndarray) -> bool:
        if self._q_prev is None:
            return True
        speed = np.max(np.abs(q[self._arm_idx] - self._q_prev[self._arm_idx])) / self.dt_s
        return bool(speed <= self.cfg.rest_speed_rad_s and not np.any(self.twist))

    # ------------------------------------------------------------------ the tick
    def step(self, inp: OperatorInput | None, q_setpoint: np.ndarray) -> MotionRequest:
        """The request for this tick; ``q_setpoint`` is the supervisor's last output (RobotModel order)."""
        q = np.array(q_setpoint, dtype=float)
        codes: list[str] = []
        if inp is not None:
            self._take_edges(inp)
        if self.state.update(self._at_rest(q)):
            self.twist[:] = 0.0
            self._R_ref = None
        self._q_prev = q
        deadman = inp is not None and "deadman" in inp.held
        held = inp.held if deadman else frozenset()
        db = self.cfg.deadband
        ax = [shape_axis(getattr(inp, a), db) if deadman else 0.0 for a in "xyzr"]
        if self.state.pending:
            codes.append("MODE_SWITCH_PENDING")
            ax = [0.0, 0.0, 0.0, 0.0]
        q_des = q.copy()
        req = MotionRequest(source="hold", q_desired=q_des)
        mode, arm = self.state.mode, self.state.arm
        if mode == "cartesian":
            req = self._cartesian(arm, q, ax, deadman and not self.state.pending)
        elif mode == "joint" and not self.state.pending and deadman:
            # paper eq. 1 toward the preset whose button is held (both held: neither)
            names = [n for n in ("folded", "extended") if f"preset_{n}" in held]
            # the buttons are named for our presets; another robot's arm: its preset of the same number (none
            # when it has fewer: the button does nothing)
            name = self.presets.for_button(arm, names[0]) if len(names) == 1 else None
            if name is not None:
                target = self.presets.get(arm, name)
                self.joint_target[arm] = target
                idx = self.model.arm_q_indices[arm]
                q_des[idx] = joint_mode_step(q[idx], target, self.cfg, self.dt_s)
                req = MotionRequest(source="joint", q_desired=q_des, arm=arm)
                if at_target(q_des[idx], target, self.cfg):
                    codes.append("JOINT_TARGET_REACHED")
        # base functions, every mode
        fwd = float("track_forward" in held) - float("track_backward" in held)
        turn = float("track_left" in held) - float("track_right" in held)
        if mode == "base":
            fwd, turn = fwd + ax[0], turn - ax[3]
        req.track_velocity_rad_s = self.base.step(min(max(fwd, -1.0), 1.0), min(max(turn, -1.0), 1.0))
        q_des = req.q_desired
        rate = self.cfg.flipper_speed_rad_s * self.dt_s
        flipper_buttons = (("flipper_front_up", "flipper_front_down"), ("flipper_rear_up", "flipper_rear_down"))
        for idx, (up, down) in zip(self._flipper_idx, flipper_buttons, strict=False):
            q_des[idx] += rate * ((up in held) - (down in held))
        g = self._gripper[arm]
        grip = ("gripper_close" in held) - ("gripper_open" in held) if g is not None else 0
        if grip:
            q_des[g] += self.cfg.gripper_speed_m_s * self.dt_s * grip * self._close_sign[arm]
        group = list(self.model.arm_q_indices[arm]) if mode in ("cartesian", "joint") else []
        if grip:
            group.append(g)
            # a gripper whose second finger mimics the first (URDF <mimic>): both move
            master = self.model.joint_names[g]
            followers = [self.model.q_index(j) for j, (lead, _, _) in self.model.mimic.items() if lead == master]
            if followers:
                self.model.apply_mimic(q_des)
                group.extend(followers)
        for idx, (up, down) in zip(self._flipper_idx, flipper_buttons, strict=False):
            if up in held or down in held:
                group.append(int(idx))
        req.group = tuple(int(i) for i in group)
        if req.source == "hold" and (np.any(q_des != q) or np.any(req.track_velocity_rad_s)):
            req.source = "base"
        req.codes = tuple(codes) + req.codes
        return req

    def _cartesian(self, arm: str, q: np.ndarray, ax: list[float], active: bool) -> MotionRequest:
        c = self.cfg
        v = np.array([ax[0], -ax[1], ax[2]]) * c.max_tool_speed_m_s       # stick y is right (+), frame y left
        wz = -ax[3] * c.max_tool_yaw_rate_rad_s                           # stick r is clockwise (+)
        target = np.concatenate([v, [0.0, 0.0, wz]])
        if not active:
            self.twist[:] = 0.0
        else:
            # a reversed or released stick stops that component at once (stopping is never unsafe; the
            # supervisor's gate keeps the joint accelerations), then the new direction ramps up
            self.twist = np.where(self.twist * target <= 0.0, 0.0, self.twist)
            self.twist = slew(self.twist, target, self._twist_step)
        q_des = q.copy()
        if not np.any(self.twist):
            self._R_ref = None
            return MotionRequest(source="hold", q_desired=q_des, arm=arm)
        J, R = self.ik.arm_jacobian(arm, q)
        if self._R_ref is None:
            self._R_ref = R.copy()
        self._R_ref = pin.exp3(np.array([0.0, 0.0, self.twist[5] * self.dt_s])) @ self._R_ref
        w_corr = c.orientation_gain_1_s * pin.log3(self._R_ref @ R.T)
        lim = c.max_tool_yaw_rate_rad_s
        twist = self.twist.copy()
        twist[3:] = np.minimum(np.maximum(self.twist[3:] + w_corr, -lim), lim)
        step = self.ik.step(arm, q, twist, self.dt_s, jacobian=J)
        q_des[self.model.arm_q_indices[arm]] += step.dq_arm
        dq_per_twist = np.zeros((self.model.nq, 6))
        dq_per_twist[self.model.arm_q_indices[arm]] = step.dq_per_twist
        return MotionRequest(source="cartesian", q_desired=q_des, arm=arm,
                             tool_velocity_m_s=step.twist[:3].copy(),
                             condition_number=step.condition_number, codes=step.codes,
                             tool_twist=step.twist.copy(), dq_per_twist=dq_per_twist)
