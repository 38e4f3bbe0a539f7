"""Cartesian mode (paper 4.1, mode 1): one damped-least-squares step of the selected arm's joints.

The task is the tool twist ``t = [v; w]`` in the arm base frame (v from the sticks, w the commanded yaw rate
plus an orientation-hold correction). With the arm Jacobian ``J`` (6 x 6, arm base axes, Pinocchio
LOCAL_WORLD_ALIGNED at the tool origin) and task weights ``W = diag(1, 1, 1, w_o, w_o, w_o)``:

    dq = (J^T W^2 J + lambda^2 I)^-1 J^T W^2 t dt          (weighted DLS, Nakamura & Hanafusa 1986)

so ``dq = M t`` with ``M`` returned as ``dq_per_twist`` (the supervisor re-maps a wall-clipped twist through
it). Singularity handling (as MoveIt Servo's ``DECELERATE_FOR_SINGULARITY`` / ``HALT_FOR_SINGULARITY``): with
the condition number kappa of ``W J``, lambda rises linearly from ``damping_min`` to ``damping_max`` between
the decelerate and halt thresholds; and a step that *increases* kappa there is scaled by
``(kappa_halt - kappa) / (kappa_halt - kappa_dec)`` (0 at the halt threshold); a step that decreases kappa is
never scaled, so the operator can always back out of a singularity.

An arm of fewer than six joints cannot hold the tool's orientation while its tool moves: weighed against the
stick, the orientation hold bent the path (a three-joint arm asked to move level dropped 14 cm over 0.6 m). For
such an arm the task is the tool's position alone (``w_o = 0``; the yaw stick and the orientation hold have no
effect): the tool moves on the stick's straight line and its orientation follows from the joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from onboard.model.robot_model import RobotModel
from onboard.teleop.config import TeleopConfig


@dataclass(frozen=True)
class IkStep:
    dq_arm: np.ndarray          # increment of the arm's n joints this tick (rad)
    dq_per_twist: np.ndarray    # n x 6: dq_arm = dq_per_twist @ twist (includes dt)
    twist: np.ndarray           # [v (m/s); w (rad/s)] actually used, arm base frame
    condition_number: float
    speed_scale: float          # 1 = no singularity slow-down
    codes: tuple[str, ...]




class CartesianIk:
    def __init__(self, model: RobotModel, cfg: TeleopConfig) -> None:
        self.model = model
        self.cfg = cfg
        wo = cfg.orientation_weight_m_rad
        self.w2 = np.array([1.0, 1.0, 1.0, wo * wo, wo * wo, wo * wo])
        self.w = np.sqrt(self.w2)
        self.w2_position = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])   # an arm of fewer than six joints
        self._eyes: dict[int, np.ndarray] = {}

    def _eye(self, n: int) -> np.ndarray:
        eye = self._eyes.get(n)
        if eye is None:
            eye = self._eyes[n] = np.eye(n)
        return eye

    def arm_jacobian(self, arm: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(6 x n tool Jacobian of the arm's n joints in the arm base axes, tool rotation in the arm base frame)
        at ``q``."""
        m = self.model
        m.forward(q)
        pin.computeJointJacobians(m.model, m.data)
        a = m.description.arm(arm)
        J = pin.getFrameJacobian(m.model, m.data, m.frame_ids[a.tool_frame], pin.LOCAL_WORLD_ALIGNED)
        Rb = m.data.oMf[m.frame_ids[a.base_frame]].rotation
        Rt = m.data.oMf[m.frame_ids[a.tool_frame]].rotation
        Ja = J[:, m.arm_q_indices[arm]]
        out = np.empty((6, Ja.shape[1]))
        out[:3] = Rb.T @ Ja[:3]
        out[3:] = Rb.T @ Ja[3:]
        return out, Rb.T @ Rt

    def weights(self, n_joints: int) -> np.ndarray:
        """The squared task weights for an arm of ``n_joints``: position and orientation from six joints,
        position alone below (module docstring)."""
        return self.w2 if n_joints >= 6 else self.w2_position

    def condition(self, J: np.ndarray) -> float:
        s = np.linalg.svd(np.sqrt(self.weights(J.shape[1]))[:, None] * J, compute_uv=False)
        return float(s[0] / s[-1]) if s[-1] > 1e-12 else float("inf")

    def step(self, arm: str, q: np.ndarray, twist: np.ndarray, dt_s: float,
             jacobian: np.ndarray | None = None) -> IkStep:
        """One DLS step; ``jacobian``: the arm Jacobian at ``q`` if the caller has it already
        (:meth:`arm_jacobian`), so it is not computed twice per tick."""
        cfg = self.cfg
        J = self.arm_jacobian(arm, q)[0] if jacobian is None else jacobian
        kappa = self.condition(J)
        k_dec, k_halt = cfg.singularity_decelerate_condition, cfg.singularity_halt_condition
        ramp = min(max((kappa - k_dec) / (k_halt - k_dec), 0.0), 1.0) if math.isfinite(kappa) else 1.0
        lam = cfg.damping_min + (cfg.damping_max - cfg.damping_min) * ramp
        w2 = self.weights(J.shape[1])
        if w2 is self.w2_position:
            twist = np.concatenate([twist[:3], np.zeros(3)])
        JtW = J.T * w2
        eye = self._eye(J.shape[1])
        M = np.linalg.solve(JtW @ J + lam * lam * eye, JtW) * dt_s
        dq = M @ twist
        scale, codes = 1.0, ()
        if ramp > 0.0 and np.any(dq):
            q_next = np.array(q, dtype=float)
            q_next[self.model.arm_q_indices[arm]] += dq
            kappa_next = self.condition(self.arm_jacobian(arm, q_next)[0])
            if kappa_next > kappa:
                scale = 1.0 - ramp
                codes = ("HALT_FOR_SINGULARITY",) if scale <= 0.0 else ("DECELERATE_FOR_SINGULARITY",)
                # Liveness: holding the orientation can be what drives toward the singularity whatever the
                # stick says. Then the translation alone, with the orientation free, is tried; it is taken
                # when it leads away from the singularity, so the operator can always back out. An arm that
                # already moves its tool's position alone tries the other way: the orientation weighed in
                # (e.g. a stretched three-joint arm, whose position step bends its elbow straighter).
                if np.any(twist[:3]):
                    W_free = self.w2 if w2 is self.w2_position else self.w2_position
                    JtWf = J.T * W_free
                    Mf = np.linalg.solve(JtWf @ J + lam * lam * eye, JtWf) * dt_s
                    tw_f = np.concatenate([twist[:3], np.zeros(3)])
                    dq_f = Mf @ tw_f
                    q_f = np.array(q, dtype=float)
                    q_f[self.model.arm_q_indices[arm]] += dq_f
                    if self.condition(self.arm_jacobian(arm, q_f)[0]) <= kappa:
                        return IkStep(dq_f, Mf, tw_f, kappa, 1.0, ("DECELERATE_FOR_SINGULARITY",))
        return IkStep(dq * scale, M, twist * scale, kappa, scale, codes)
