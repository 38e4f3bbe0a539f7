"""Stage 4: workspace walls (paper 4.2, eq. 2-4).

Per arm a box in the arm base frame, ``lower <= p - p0 <= upper`` (eq. 2), plus the radial bound of eq. 4,
``|p - p0|^2 <= R^2`` with R^2 the largest squared vertex distance. It applies to the tool frame and to the
extra frames configured (``safety.wall_extra_frames``). Inside, motion is free. Near a wall only the outward
component of the frame's motion is limited: the outward step may not exceed

    s(dist) = min(dist, sqrt(2 a dist) * dt)          (a = safety.wall_brake_accel_m_s2)

so the frame decelerates to rest exactly at the wall instead of hitting it at full speed (the paper clears the
increment at the wall; braking first keeps the joint acceleration limits). Along and away from the wall the
motion stays free. Outside a wall (a seeded state) ``s = 0``: no further outward, inward is free.

For a Cartesian request (twist + its DLS map given) the tool's outward velocity components are clipped in
Cartesian space, exactly the paper's "clear the increment"; every other frame and source becomes a linear
constraint ``n^T J_f dq <= s`` on the joint step (see ``projection.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.status import DECELERATE_FOR_WALL, WALL_CONTACT, SupervisorStatus

_FACE_NAMES = ("x-", "y-", "z-", "x+", "y+", "z+")
CONTACT_M = 1e-3  # closer than this to a wall counts as in contact
WALL_BUFFER_M = 2e-4  # first-order limits stop this far inside a wall (the final check allows wall_tolerance_m)


class Walls:
    def __init__(self, model: RobotModel, cfg: SafetyConfig, dt_s: float) -> None:
        self.model, self.cfg, self.dt_s = model, cfg, dt_s
        arms = model.arms
        self.lower = {a: np.array(cfg.wall_box(a)[0]) for a in arms}
        self.upper = {a: np.array(cfg.wall_box(a)[1]) for a in arms}
        self.radius = {}
        for a in arms:
            lo, hi = self.lower[a], self.upper[a]
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            self.radius[a] = float(np.sqrt(np.max(np.sum(corners**2, axis=1))))
        self.frames: list[tuple[str, str]] = []     # (arm, frame)
        desc = model.description
        for a in arms:
            self.frames.append((a, desc.arm(a).tool_frame))
        for fr in cfg.wall_extra_frames:
            if fr not in model.frame_ids:
                raise KeyError(f"safety.wall_extra_frames: frame {fr!r} is not in the model")
            arm = model.arm_of_frame(fr)
            if arm is None:
                raise KeyError(f"safety.wall_extra_frames: frame {fr!r} does not move with an arm")
            self.frames.append((arm, fr))
        self._fid = [model.frame_ids[f] for _, f in self.frames]
        self._bid = {a: model.frame_ids[desc.arm(a).base_frame] for a in arms}
        # per walled frame, stacked once (vectorised excess / faces): its arm's box and radial bound
        self._frame_arm = [a for a, _ in self.frames]
        self._base_of = [self._bid[a] for a in self._frame_arm]
        self._lo = np.array([self.lower[a] for a in self._frame_arm])
        self._hi = np.array([self.upper[a] for a in self._frame_arm])
        self._rad = np.array([self.radius[a] for a in self._frame_arm])
        self._normals = np.zeros((7, 3))
        self._normals[:3] = -np.eye(3)
        self._normals[3:6] = np.eye(3)

    # ------------------------------------------------------------------ geometry from model.data
    def positions(self) -> np.ndarray:
        """Every walled frame's position in its arm base frame (after ``model.forward``), one row each."""
        oMf = self.model.data.oMf.tolist()
        base = {b: oMf[b] for b in self._bid.values()}
        out = np.empty((len(self.frames), 3))
        for i, (b, fid) in enumerate(zip(self._base_of, self._fid, strict=True)):
            B = base[b]
            out[i] = B.actInv(oMf[fid].translation)         # R_b^T (p - p_b)
        return out

    def excess(self, positions: np.ndarray) -> np.ndarray:
        """Per frame: how far (m) it is outside its box or radial bound (<= 0 inside)."""
        p = np.asarray(positions, dtype=float)
        box = np.maximum(np.max(p - self._hi, axis=1), np.max(self._lo - p, axis=1))
        return np.maximum(box, np.sqrt(np.einsum("ij,ij->i", p, p)) - self._rad)

    def _faces(self, arm: str, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outward normals (7 x 3: six faces + radial) and distances to them (7,)."""
        n = self._normals.copy()
        r = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        n[6] = p / r if r > 1e-9 else 0.0
        dist = np.empty(7)
        dist[:3] = p - self.lower[arm]
        dist[3:6] = self.upper[arm] - p
        dist[6] = self.radius[arm] - r
        return n, dist

    def _allowed_step(self, dist: np.ndarray, restore: bool = False) -> np.ndarray:
        """How far (m) a frame may move toward each face this tick: braking to stop WALL_BUFFER_M inside the
        wall, so a step's second-order part stays within the final check's tolerance; inside that buffer a
        requested motion (``restore``) gives the margin back instead of creeping outward."""
        signed = dist - WALL_BUFFER_M
        d = np.maximum(signed, 0.0)
        out = np.minimum(d, np.sqrt(2.0 * self.cfg.wall_brake_accel_m_s2 * d) * self.dt_s)
        if restore:
            out = np.where(signed < 0.0, np.maximum(signed, -WALL_BUFFER_M), out)
        return out

    def _report(self, frame: str, faces: np.ndarray, dist: np.ndarray, status: SupervisorStatus) -> None:
        for k in faces:
            name = _FACE_NAMES[k] if k < 6 else "radial"
            if dist[k] <= CONTACT_M:
                status.add(WALL_CONTACT)
                status.wall_contacts.append(f"{frame}:{name}")
            else:
                status.add(DECELERATE_FOR_WALL)

    # ------------------------------------------------------------------ stage
    def clip_twist(self, arm: str, p_tool: np.ndarray, twist: np.ndarray,
                   status: SupervisorStatus) -> np.ndarray:
        """Paper 4.2 in Cartesian space: remove from the tool velocity what would cross a wall this tick."""
        n, dist = self._faces(arm, p_tool)
        allowed = self._allowed_step(dist) / self.dt_s
        v = np.array(twist[:3], dtype=float)
        hit = []
        for k in range(7):
            out = float(n[k] @ v)
            if out > allowed[k] + 1e-12:
                v -= (out - allowed[k]) * n[k]
                hit.append(k)
        if hit:
            self._report(self.model.description.arm(arm).tool_frame, np.array(hit), dist, status)
        return np.concatenate([v, twist[3:]])

    def constraints(self, positions: list[np.ndarray], dq_req: np.ndarray, group_mask: np.ndarray,
                    status: SupervisorStatus, report: bool = True,
                    restore: bool = False) -> tuple[list[np.ndarray], list[float]]:
        """Rows ``a`` (zero outside ``group_mask``: a wall is kept by the joints the source commands only) and
        bounds ``b`` of ``a . dq <= b`` for every face near or pushed by the request (needs ``model.forward``
        and ``pin.computeJointJacobians`` at the current setpoint)."""
        m = self.model
        rows: list[np.ndarray] = []
        bounds: list[float] = []
        if not np.any(group_mask):
            return rows, bounds
        p_all = np.asarray(positions, dtype=float)
        # a frame farther than 0.05 m from all its faces adds no row: find them in one vectorised test
        margin = np.minimum(np.min(p_all - self._lo, axis=1), np.min(self._hi - p_all, axis=1))
        margin = np.minimum(margin, self._rad - np.sqrt(np.einsum("ij,ij->i", p_all, p_all)))
        for i in np.flatnonzero(margin < 0.05).tolist():
            (arm, frame), fid, p = self.frames[i], self._fid[i], p_all[i]
            n, dist = self._faces(arm, p)
            allowed = self._allowed_step(dist, restore)
            near = dist < 0.05
            Rb = m.data.oMf[self._bid[arm]].rotation
            Jp = Rb.T @ pin.getFrameJacobian(m.model, m.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            rows_f = np.where(group_mask, n @ Jp, 0.0)
            if not np.any(rows_f):
                continue  # the source does not move this frame
            out = rows_f @ dq_req
            hit = []
            for k in np.nonzero(near)[0]:
                if not np.any(rows_f[k]):
                    continue
                rows.append(rows_f[k])
                bounds.append(float(allowed[k]))
                if out[k] > allowed[k] + 1e-12:
                    hit.append(k)
            if hit and report:
                self._report(frame, np.array(hit), dist, status)
        return rows, bounds
