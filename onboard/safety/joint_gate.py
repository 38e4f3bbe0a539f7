"""Stage 6, last: the joint gate. Whatever came before, its output is within limits for every joint:

- position: ``lower + margin <= q <= upper - margin``, approached with braking, the step toward a limit at
  distance ``d`` being at most ``min(d, sqrt(a d) * dt)`` (half the acceleration limit, so braking stays
  feasible); outside the band (a seeded state) only motion back inward is allowed;
- velocity: ``|dq| <= v_max * dt`` (URDF velocity limits times ``safety.velocity_scale``);
- acceleration: ``|dq - dq_last| <= a_max * dt^2`` (``safety.*_accel_limit_*``).
Position and velocity bounds take precedence if the three cannot all hold (``ACCELERATION_LIMITED`` then; it
cannot happen from states the gate produced itself). Codes ``JOINT_BOUND``, ``VELOCITY_LIMITED``,
``ACCELERATION_LIMITED`` name what was clipped.
"""

from __future__ import annotations

import numpy as np

from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.status import ACCELERATION_LIMITED, JOINT_BOUND, VELOCITY_LIMITED, SupervisorStatus


class JointGate:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float) -> None:
        self.dt_s = dt_s
        self.lo = model.lower + cfg.joint_margin_rad
        self.hi = model.upper - cfg.joint_margin_rad
        for name in model.prismatic_joints:   # (m): a margin in rad makes no sense, use 1 mm
            i = model.q_index(name)
            self.lo[i], self.hi[i] = model.lower[i] + 1e-3, model.upper[i] - 1e-3
        self.v_step = model.velocity_limit * cfg.velocity_scale * dt_s
        a = np.full(model.nq, cfg.arm_accel_limit_rad_s2)
        for name in model.flipper_joints:
            a[model.q_index(name)] = cfg.flipper_accel_limit_rad_s2
        for name in model.gripper_joints.values():
            a[model.q_index(name)] = cfg.gripper_accel_limit_m_s2
        for name, (lead, _, _) in model.mimic.items():   # a mimic joint brakes as its lead does
            a[model.q_index(name)] = a[model.q_index(lead)]
        self.accel = a
        self.a_step = a * dt_s * dt_s

    def box(self, q: np.ndarray, dq_last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The step box ``lo <= dq <= hi`` of :meth:`limit` (position, velocity and acceleration together);
        where the three cannot all hold, ``lo > hi`` (the supervisor leaves those joints to :meth:`limit`)."""
        dt = self.dt_s
        d_up = np.maximum(self.hi - q, 0.0)
        d_dn = np.maximum(q - self.lo, 0.0)
        up = np.minimum(np.minimum(d_up, np.sqrt(self.accel * d_up) * dt), self.v_step)
        dn = np.maximum(-np.minimum(d_dn, np.sqrt(self.accel * d_dn) * dt), -self.v_step)
        return np.maximum(dn, dq_last - self.a_step), np.minimum(up, dq_last + self.a_step)

    def limit(self, q: np.ndarray, dq_last: np.ndarray, dq: np.ndarray,
              status: SupervisorStatus | None, accel_scale: float = 1.0) -> np.ndarray:
        """``accel_scale`` > 1 only for the emergency brake of the final check (the quick-stop deceleration,
        CiA 402 0x6085, is steeper than the profile's)."""
        dt = self.dt_s
        d_up = np.maximum(self.hi - q, 0.0)
        d_dn = np.maximum(q - self.lo, 0.0)
        up = np.minimum(d_up, np.sqrt(self.accel * d_up) * dt)
        dn = -np.minimum(d_dn, np.sqrt(self.accel * d_dn) * dt)
        pos_lo, pos_hi = dn, up
        lo = np.maximum(pos_lo, -self.v_step)
        hi = np.minimum(pos_hi, self.v_step)
        a_step = self.a_step * accel_scale if accel_scale != 1.0 else self.a_step
        a_lo, a_hi = dq_last - a_step, dq_last + a_step
        lo2, hi2 = np.maximum(lo, a_lo), np.minimum(hi, a_hi)
        infeasible = lo2 > hi2
        out = np.minimum(np.maximum(dq, lo2), hi2)          # = np.clip, without its overhead
        if np.any(infeasible):   # keep position and velocity, as close to the acceleration box as possible
            out = np.where(infeasible, np.minimum(np.maximum(np.minimum(np.maximum(dq, a_lo), a_hi), lo), hi),
                           out)
        if status is not None:
            clipped = np.abs(out - dq) > 1e-12
            if np.any(clipped):
                if np.any(clipped & ((dq > pos_hi) | (dq < pos_lo))):
                    status.add(JOINT_BOUND)
                if np.any(clipped & (np.abs(dq) > self.v_step)):
                    status.add(VELOCITY_LIMITED)
                if np.any(infeasible) or np.any(clipped & ((dq > a_hi) | (dq < a_lo))):
                    status.add(ACCELERATION_LIMITED)
        return out
