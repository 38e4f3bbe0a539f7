"""Walls apply to extra frames when configured (here the long arm's wrist), not only to the tool.

On each robot the suite runs on (``robot``: ours, Baxter as published, the four-arm robot; issue 15): each arm
gets an extra walled frame, one of its joint frames, and a wall face just beyond it that its tool is far from,
both chosen from the model at the start preset (the frame that moves most like the tool when the tool moves
straight out through that face: its Jacobian through the tool Jacobian's pseudo-inverse); the Cartesian stick
then pushes each arm in turn through the face. Ours keeps the default walls' case."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from onboard.safety.config import OWN_ARMS, SafetyConfig
from onboard.safety.walls import Walls
from onboard.teleop.config import TeleopConfig
from tests._loop_helpers import Loop
from tests.robots import robot_safety, start_configuration
from tests.test_safety_experiments import model_and_presets

GAP_M = 0.03  # the face beyond the frame: the first arm's, each next arm's 2 cm more (no two alike)
TOOL_CLEAR_M = 0.1  # the tool at least this far behind the frame: the frame reaches the face first
FACES = ("x", "y", "z")


def test_a_configured_wrist_frame_stops_at_the_wall_too():
    """Ours, with its default walls: the folded long arm driven up."""
    m, p = model_and_presets()
    cfg = SafetyConfig(wall_extra_frames=("long_arm_wrist1",))
    loop = Loop(p.configuration("folded", "folded"), safety=cfg)
    walls = Walls(m, cfg, loop.sup.dt_s)
    loop.run(3)
    worst, contacts = -np.inf, set()
    for _ in range(800):  # up: the folded arm's wrist reaches the 0.65 m wall first
        out = loop.step(loop.inp(z=1.0))
        m.forward(loop.sup.q_setpoint)
        ex = walls.excess(walls.positions())
        worst = max(worst, float(ex.max()))
        contacts |= {c.split(":")[0] for c in out.status.wall_contacts}
    assert "long_arm_wrist1" in contacts
    assert worst <= 1e-3, f"a walled frame went {worst * 1e3:.2f} mm beyond its wall"


def _in_base(m, arm: str, frame: str) -> np.ndarray:
    """``frame``'s origin in ``arm``'s base frame (after ``m.forward``): the test's own reading."""
    a = m.description.arm(arm)
    base = m.data.oMf[m.frame_ids[a.base_frame]]
    return base.rotation.T @ (m.data.oMf[m.frame_ids[frame]].translation - base.translation)


def _extra_frame(m, q: np.ndarray, arm: str) -> tuple[str, int, int]:
    """(frame, axis, sign): of ``arm``'s joint frames but its first, and the faces of its box, the pair where the
    frame is at least TOOL_CLEAR_M ahead of the tool and moves most nearly with it (then farthest ahead) when
    the tool moves straight through the face (orientation held where the arm has six joints)."""
    a = m.description.arm(arm)
    idx = m.arm_q_indices[arm]
    m.forward(q)
    pin.computeJointJacobians(m.model, m.data)
    Rb = m.data.oMf[m.frame_ids[a.base_frame]].rotation
    J = pin.getFrameJacobian(m.model, m.data, m.frame_ids[a.tool_frame], pin.LOCAL_WORLD_ALIGNED)[:, idx]
    Jb = np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])
    dq_per_v = np.linalg.pinv(Jb if len(idx) >= 6 else Jb[:3])[:, :3]
    tool = _in_base(m, arm, a.tool_frame)
    best = None
    for joint in a.joints[1:]:
        f = m.frame_ids[joint]
        Jf = Rb.T @ pin.getFrameJacobian(m.model, m.data, f, pin.LOCAL_WORLD_ALIGNED)[:3, idx]
        ahead = _in_base(m, arm, joint) - tool
        for axis in range(3):
            for sign in (1, -1):
                e = sign * np.eye(3)[axis]
                key = (round(float(e @ Jf @ dq_per_v @ e), 2), float(e @ ahead))
                if key[1] >= TOOL_CLEAR_M and key[0] > 0.5 and (best is None or key > best[0]):
                    best = (key, joint, axis, sign)
    assert best is not None, f"{arm}: no joint frame ahead of its tool"
    return best[1:]


def _walled(m, cfg: SafetyConfig, q: np.ndarray) -> tuple[SafetyConfig, dict[str, tuple[str, int, int, float]]]:
    """``cfg`` with each arm's extra frame walled and its chosen face GAP_M (+ 2 cm per arm before it) beyond
    it: (the configuration, per arm (frame, axis, sign, the face's coordinate))."""
    own, walls, chosen = {}, dict(cfg.arm_walls), {}
    for i, arm in enumerate(m.arms):
        frame, axis, sign = _extra_frame(m, q, arm)
        m.forward(q)
        face = float(_in_base(m, arm, frame)[axis] + sign * (GAP_M + 0.02 * i))
        lo, hi = (list(v) for v in cfg.wall_box(arm))
        (hi if sign > 0 else lo)[axis] = face
        if arm in OWN_ARMS:
            own[f"{arm}_wall_lower_m"], own[f"{arm}_wall_upper_m"] = tuple(lo), tuple(hi)
        else:
            walls[arm] = dataclasses.replace(walls[arm], lower_m=tuple(lo), upper_m=tuple(hi))
        chosen[arm] = (frame, axis, sign, face)
    out = dataclasses.replace(cfg, arm_walls=walls, wall_extra_frames=tuple(c[0] for c in chosen.values()), **own)
    out.validate()
    return out, chosen


def _beyond(m, cfg: SafetyConfig, arm: str, frame: str) -> float:
    """How far (m) ``frame`` is outside ``arm``'s box or its radial bound (the largest vertex distance), after
    ``m.forward``: the test's own reading of paper eq. 2-4."""
    lo, hi = (np.array(v) for v in cfg.wall_box(arm))
    p = _in_base(m, arm, frame)
    radius = max(np.linalg.norm([x, y, z]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2]))
    return float(max(np.max(p - hi), np.max(lo - p), np.linalg.norm(p) - radius))


def test_each_arms_extra_frame_stops_at_a_wall_its_tool_is_far_from(robot):
    """Every arm's extra frame walled at once; each arm in turn (the teleop's next arm) driven 1.5 s straight
    through its face: its extra frame stops at the face, its tool never meets a wall, and no walled frame of
    any arm goes beyond its walls."""
    m, p = robot
    q0 = start_configuration(p, m)
    cfg, chosen = _walled(m, robot_safety(m), q0)
    m.forward(q0)
    for a in m.arms:  # everything starts inside
        assert all(_beyond(m, cfg, a, f) < -0.01 for f in (m.description.arm(a).tool_frame, chosen[a][0])), a
    loop = Loop(q0, safety=cfg, teleop=TeleopConfig(initial_arm=m.arms[0]), robot=(m, p))
    frames = [(a, f) for a in m.arms for f in (m.description.arm(a).tool_frame, chosen[a][0])]
    worst = -np.inf
    for i, (arm, (frame, axis, sign, face)) in enumerate(chosen.items()):
        if i:
            loop.run(40, deadman=False)
            loop.step(loop.inp(deadman=False, pressed=frozenset({"select_other_arm"})))
        assert loop.tel.arm == arm
        loop.run(3)
        stick = {"x": 0.0, "y": 0.0, "z": 0.0}
        stick[FACES[axis]] = float(sign) * (-1.0 if axis == 1 else 1.0)  # the stick's y is the frame's -y
        contacts, start = set(), loop.sup.q_setpoint.copy()
        for _ in range(150):
            out = loop.step(loop.inp(**stick))
            contacts |= set(out.status.wall_contacts)
            m.forward(loop.sup.q_setpoint)
            worst = max([worst] + [_beyond(m, cfg, a, f) for a, f in frames])
        tool = m.description.arm(arm).tool_frame
        assert f"{frame}:{FACES[axis]}{'+' if sign > 0 else '-'}" in contacts, (arm, frame, contacts)
        assert not any(c.startswith(f"{tool}:") for c in contacts), (arm, contacts)
        assert abs(_in_base(m, arm, frame)[axis] - face) < 2e-3, (arm, frame, _in_base(m, arm, frame), face)
        moved = np.abs(loop.sup.q_setpoint - start) > 1e-6
        assert moved.any() and {m.arm_of_frame(j) for j, x in zip(m.joint_names, moved, strict=True) if x} == {arm}
    assert worst <= 1e-3, f"a walled frame went {worst * 1e3:.2f} mm beyond its wall"
