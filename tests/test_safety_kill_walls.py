"""walls.py stage alone (docs/notes/mutation.md): the faces and distances of paper eq. 2-4 (box + radial bound),
the excess per frame, the Cartesian clip and the joint-step constraints, against the module docstring and an
independent computation. The supervisor's final exact check hides a wrong wall stage (it brakes or holds
instead), so the stage is checked by itself. Fast: synthetic positions, one forward pass.

On each robot the suite runs on (``robot``: ours, Baxter, the four-arm robot, issue 15), from its start preset
with its own wall boxes, arms, tool frames and Jacobians; the checks specific to ours (its names, the turret) are
kept beside the generic ones."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import ARMS, URDF_PATH
from onboard.safety.config import OWN_ARMS, SafetyConfig
from onboard.safety.status import SupervisorStatus
from onboard.safety.walls import CONTACT_M, WALL_BUFFER_M, Walls
from tests._loop_helpers import model_and_presets
from tests.robots import robot_safety, start_configuration

DT = 0.005
FACES = ("x-", "y-", "z-", "x+", "y+", "z+", "radial")
INSIDE = (0.3, 0.0, 0.1)   # a point well inside every robot's boxes (checked where used)


def _ours(m) -> bool:
    return m.urdf_path == URDF_PATH


def _tools(m) -> list[str]:
    return [m.description.arm(a).tool_frame for a in m.arms]


def _walls(robot, cfg: SafetyConfig | None = None) -> tuple[Walls, object, SafetyConfig]:
    """The stage on ``robot`` (its own safety configuration unless ``cfg``), the model at its start preset (ours:
    both arms folded) with the joint Jacobians computed."""
    m, p = robot
    cfg = cfg or robot_safety(m)
    q = start_configuration(p, m)
    if _ours(m):
        assert np.array_equal(q, p.configuration("folded", "folded"))
    w = Walls(m, cfg, DT)
    m.forward(q)
    pin.computeJointJacobians(m.model, m.data)
    return w, m, cfg


def _with_boxes(cfg: SafetyConfig, boxes: dict) -> SafetyConfig:
    """``cfg`` with these arms' boxes {arm: (lower, upper)} replaced: ours by their ``<arm>_wall_*_m`` fields,
    another robot's by its ``arm_walls`` entry."""
    own, walls = {}, dict(cfg.arm_walls)
    for arm, (lo, hi) in boxes.items():
        lo, hi = tuple(float(x) for x in lo), tuple(float(x) for x in hi)
        if arm in OWN_ARMS:
            own[f"{arm}_wall_lower_m"], own[f"{arm}_wall_upper_m"] = lo, hi
        else:
            walls[arm] = dataclasses.replace(walls[arm], lower_m=lo, upper_m=hi)
    out = dataclasses.replace(cfg, arm_walls=walls, **own)
    out.validate()
    return out


def _box(cfg: SafetyConfig, arm: str) -> tuple[np.ndarray, np.ndarray]:
    return tuple(map(np.array, cfg.wall_box(arm)))


def _radius(cfg: SafetyConfig, arm: str) -> float:
    lo, hi = cfg.wall_box(arm)
    return max(float(np.linalg.norm(c)) for c in itertools.product(*zip(lo, hi, strict=True)))


def _farthest_corner(cfg: SafetyConfig, arm: str) -> np.ndarray:
    """The box vertex farthest from the base origin (the upper one first among equals: ours, the upper bounds)."""
    lo, hi = cfg.wall_box(arm)
    return np.array(max(itertools.product(*zip(hi, lo, strict=True)), key=lambda c: float(np.linalg.norm(c))))


def _near_faces(cfg: SafetyConfig, arm: str, p, within: float = 0.05) -> list[str]:
    """The faces (and the radial bound) of ``arm``'s box closer than ``within`` to ``p``: the test's own reading."""
    lo, hi = _box(cfg, arm)
    p = np.asarray(p, dtype=float)
    dist = np.concatenate([p - lo, hi - p, [_radius(cfg, arm) - float(np.linalg.norm(p))]])
    return [FACES[k] for k in np.flatnonzero(dist < within)]


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def _step(cfg: SafetyConfig, dist: float) -> float:
    d = max(dist - WALL_BUFFER_M, 0.0)
    return min(d, (2.0 * cfg.wall_brake_accel_m_s2 * d) ** 0.5 * DT)


def _tool_at_x_plus(cfg: SafetyConfig, m, i: int, x_from_face: float) -> np.ndarray:
    """Every arm's tool at INSIDE but arm ``i``'s, which is ``x_from_face`` beyond its x+ face (negative: inside);
    x+ is asserted to be the only face near any of them."""
    arm = m.arms[i]
    pos = np.array([INSIDE] * len(m.arms))
    pos[i] = [_box(cfg, arm)[1][0] + x_from_face, 0.0, 0.1]
    assert all(_near_faces(cfg, a, p) == ([] if a != arm else ["x+"])
               for a, p in zip(m.arms, pos, strict=True)), (arm, x_from_face)
    return pos


def _mask(m, *arms: str) -> np.ndarray:
    g = np.zeros(m.nq, dtype=bool)
    for a in arms:
        g[m.arm_q_indices[a]] = True
    return g


# the default boxes, and boxes whose farthest corner is at the lower bounds (and one off the base origin); on
# another robot its i-th arm takes the box of our arm i % 2
BOXES = [{}, {"long_arm_wall_lower_m": (-1.6, -0.7, -0.8), "long_arm_wall_upper_m": (0.3, 0.2, 0.1),
              "short_arm_wall_lower_m": (-0.2, -0.9, -0.3), "short_arm_wall_upper_m": (0.1, 0.5, 0.2)},
         {"short_arm_wall_lower_m": (-0.3, -0.2, -1.1), "short_arm_wall_upper_m": (0.2, 0.1, 0.9),
          "long_arm_wall_lower_m": (0.1, 0.1, 0.1), "long_arm_wall_upper_m": (1.5, 0.65, 0.65)}]


def _boxes_cfg(m, box: int) -> SafetyConfig:
    if _ours(m):
        return dataclasses.replace(SafetyConfig(), **BOXES[box])
    boxes = {}
    for i, arm in enumerate(m.arms):
        own = OWN_ARMS[i % 2]
        if f"{own}_wall_lower_m" in BOXES[box]:
            boxes[arm] = (BOXES[box][f"{own}_wall_lower_m"], BOXES[box][f"{own}_wall_upper_m"])
    return _with_boxes(robot_safety(m), boxes)


@pytest.mark.parametrize("box", range(len(BOXES)))
def test_faces_are_the_six_box_faces_and_the_radial_bound_of_eq_4(box, robot):
    m = robot[0]
    cfg = _boxes_cfg(m, box)
    w, m, _ = _walls(robot, cfg)
    if _ours(m):
        assert m.arms == ARMS
    if box:                                              # the boxes asked for, on every arm
        assert {tuple(cfg.wall_box(a)[0]) for a in m.arms} == {BOXES[box][f"{a}_wall_lower_m"] for a in OWN_ARMS}
    rng = np.random.default_rng(3)
    for arm in m.arms:
        lo, hi = _box(cfg, arm)
        R = _radius(cfg, arm)
        assert w.radius[arm] == pytest.approx(R, abs=1e-12)
        for _ in range(25):
            p = lo - 0.1 + rng.random(3) * (hi - lo + 0.2)
            n, dist = w._faces(arm, p)
            r = float(np.linalg.norm(p))
            assert n.shape == (7, 3) and dist.shape == (7,)
            assert np.allclose(n[:3], -np.eye(3)) and np.allclose(n[3:6], np.eye(3))
            assert np.allclose(n[6], p / r, rtol=0, atol=1e-12)
            assert np.allclose(dist, np.concatenate([p - lo, hi - p, [R - r]]), rtol=0, atol=1e-12)
        # at (and within 1e-9 m of) the base origin there is no radial direction
        for p in (np.zeros(3), np.array([1e-9, 0.0, 0.0])):
            n, dist = w._faces(arm, p)
            assert np.array_equal(n[6], np.zeros(3)) and dist[6] == pytest.approx(R)


def test_excess_is_per_frame_the_worst_of_box_and_radial_bound(robot):
    m = robot[0]
    # besides the tools, each arm's middle joint frame (ours: the wrists, wrist1)
    extra = tuple(m.description.arm(a).joints[len(m.description.arm(a).joints) // 2] for a in m.arms)
    if _ours(m):
        assert extra == ("long_arm_wrist1", "short_arm_wrist1")
    cfg = dataclasses.replace(robot_safety(m), wall_extra_frames=extra)
    w, m, _ = _walls(robot, cfg)
    arms = list(m.arms) * 2
    assert w.frames == list(zip(arms, _tools(m) + list(extra), strict=True))
    if _ours(m):
        assert [a for a, _ in w.frames] == ["long_arm", "short_arm", "long_arm", "short_arm"]
    # frame k, by k % 4 (ours: long tool, short tool, long wrist, short wrist): outside an upper face, outside a
    # lower face, inside, beyond the radial bound only (diagonally beyond the farthest corner: radial excess the
    # larger)
    pos, corners = [], {}
    for k, arm in enumerate(arms):
        lo, hi = _box(cfg, arm)
        v = _farthest_corner(cfg, arm)
        corners[k] = v + 0.1 * np.sign(v)
        pos.append([hi + np.array([0.03, 0.0, 0.0]) - np.array([0.0, 0.1, 0.1]),
                    lo + np.array([0.1, -0.02, 0.1]),
                    0.5 * (lo + hi),
                    corners[k]][k % 4])
    pos = np.array(pos)
    if _ours(m):
        assert np.array_equal(pos[3], np.array(cfg.wall_box("short_arm")[1]) + 0.1)
    want = []
    for arm, p in zip(arms, pos, strict=True):
        lo, hi = _box(cfg, arm)
        want.append(max(np.max(p - hi), np.max(lo - p), np.linalg.norm(p) - _radius(cfg, arm)))
    got = w.excess(pos)
    assert got.shape == (len(arms),)
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    for k, arm in enumerate(arms):
        if k % 4 == 0:
            assert got[k] == pytest.approx(0.03), (k, arm)
        elif k % 4 == 1:
            assert got[k] == pytest.approx(0.02), (k, arm)
        elif k % 4 == 2:
            assert got[k] < -0.1, (k, arm)
        else:
            R = _radius(cfg, arm)
            assert got[k] == pytest.approx(float(np.linalg.norm(corners[k])) - R) and got[k] > 0.1 + 1e-3, (k, arm)
    assert w.excess(pos.tolist()) == pytest.approx(got)          # any sequence of positions


def test_clip_twist_removes_the_outward_speed_beyond_the_braking_law_and_names_the_face(robot):
    w, m, cfg = _walls(robot)
    allowed = _step(cfg, 0.004) / DT
    for arm, tool in zip(m.arms, _tools(m), strict=True):
        lo, hi = _box(cfg, arm)
        p = np.array([hi[0] - 0.004, 0.0, 0.1])            # 4 mm from x+, far from the rest
        assert _near_faces(cfg, arm, p) == ["x+"], arm
        st = SupervisorStatus()
        out = w.clip_twist(arm, p, [1, 0, 0, 0, 0, 3], st)   # any numeric sequence, ints too
        assert np.allclose(out, [allowed, 0.0, 0.0, 0.0, 0.0, 3.0], rtol=0, atol=1e-12), arm
        assert _codes(st) == {"DECELERATE_FOR_WALL"} and st.wall_contacts == [], arm
        # in contact (within CONTACT_M): the face is named
        if _ours(m):
            assert tool == f"{arm}_tool"                     # e.g. short_arm_tool:x+
        for gap in (0.9 * CONTACT_M, 0.5 * CONTACT_M):
            st = SupervisorStatus()
            w.clip_twist(arm, np.array([hi[0] - gap, 0.0, 0.1]), np.array([0.2, 0, 0, 0, 0, 0.0]), st)
            assert _codes(st) == {"WALL_CONTACT"} and st.wall_contacts == [f"{tool}:x+"], arm
        # exactly the allowed speed, or 1e-12 above it, is not clipped and not reported (the stage's own numbers)
        exact = float(w._allowed_step(w._faces(arm, p)[1])[3] / DT)
        assert exact == pytest.approx(allowed, abs=1e-12)
        for v in (exact, exact + 1e-12):
            st = SupervisorStatus()
            out = w.clip_twist(arm, p, np.array([v, 0, 0, 0, 0, 0.0]), st)
            assert out[0] == v and _codes(st) == set(), (arm, v)
        # inward and along: free
        st = SupervisorStatus()
        out = w.clip_twist(arm, p, np.array([-0.3, 0.3, 0.3, 0, 0, 0.0]), st)
        assert np.array_equal(out, [-0.3, 0.3, 0.3, 0, 0, 0]) and _codes(st) == set(), arm


def test_the_radial_bound_clips_the_radial_speed_where_it_binds(robot):
    """Near the farthest corner the box faces each allow their own braking step, and a diagonal motion adds them
    up beyond what the radial bound allows (the braking law is concave): eq. 4 clips what remains."""
    w, m, cfg = _walls(robot)
    for i, (arm, tool) in enumerate(zip(m.arms, _tools(m), strict=True)):
        lo, hi = _box(cfg, arm)
        R = _radius(cfg, arm)
        v = _farthest_corner(cfg, arm)                  # ours: the upper bounds
        assert np.all(v != 0.0) and float(np.linalg.norm(v)) == pytest.approx(R, abs=1e-12)
        u = v / np.linalg.norm(v)                       # toward the farthest corner
        p = u * (R - 0.02)
        st = SupervisorStatus()
        out = w.clip_twist(arm, p, np.concatenate([2.0 * u, np.zeros(3)]), st)
        assert float(u @ out[:3]) == pytest.approx(_step(cfg, 0.02) / DT, abs=1e-9), arm
        s = np.sign(v)                                  # toward each face of that corner: within its own step
        dist = np.where(s > 0, hi - p, p - lo)
        assert all(s[i] * out[i] <= _step(cfg, dist[i]) / DT + 1e-9 for i in range(3)), arm
        # the faces alone would have let more through radially: the radial bound is what binds
        assert sum(abs(u[i]) * _step(cfg, dist[i]) for i in range(3)) > _step(cfg, 0.02) + 1e-6, arm
        assert _codes(st) == {"DECELERATE_FOR_WALL"} and st.wall_contacts == [], arm
        # on a joint step the radial bound is a row too, after the corner's three faces: (p / |p|)^T J, its step
        pos = _centres(cfg, m)
        pos[i] = p
        group = _mask(m, arm)
        rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
        radial = np.where(group, (p / np.linalg.norm(p)) @ _frame_jacobian(m, arm, tool), 0.0)
        assert len(rows) == 4 and np.allclose(rows[-1], radial, rtol=0, atol=1e-12), arm
        assert b[-1] == pytest.approx(_step(cfg, 0.02), abs=1e-12), arm


def test_reports_name_each_face_and_count_contact_within_contact_m():
    # the report alone (a frame's name given, no geometry): the same on any robot, so ours only
    m, p = model_and_presets()
    w = Walls(m, SafetyConfig(), DT)
    for k, name in enumerate(FACES):
        for gap, code in ((CONTACT_M, "WALL_CONTACT"), (0.5 * CONTACT_M, "WALL_CONTACT"),
                          (2 * CONTACT_M, "DECELERATE_FOR_WALL")):
            st = SupervisorStatus()
            dist = np.full(7, 1.0)
            dist[k] = gap
            w._report("f", np.array([k]), dist, st)
            assert _codes(st) == {code}
            assert st.wall_contacts == ([f"f:{name}"] if code == "WALL_CONTACT" else [])


def _rows(w, m, positions, dq, group, restore=False, report=True, **kw):
    st = SupervisorStatus()
    kwargs = {"report": report}
    if restore is not None:
        kwargs["restore"] = restore
    rows, b = w.constraints(positions, dq, group, st, **kwargs, **kw)
    return rows, b, st


def _frame_jacobian(m, arm: str, frame: str) -> np.ndarray:
    """The translational Jacobian of ``frame`` in ``arm``'s base frame (the robot's description, not the stage's)."""
    Rb = m.data.oMf[m.frame_ids[m.description.arm(arm).base_frame]].rotation
    return Rb.T @ pin.getFrameJacobian(m.model, m.data, m.frame_ids[frame], pin.LOCAL_WORLD_ALIGNED)[:3]


def _centres(cfg, m) -> np.ndarray:
    return np.array([0.5 * np.add(*cfg.wall_box(a)) for a in m.arms])


def test_constraints_are_the_near_faces_rows_on_the_group_only(robot):
    w, m, cfg = _walls(robot)
    tools = _tools(m)
    # tool k: k even 20 mm from x+ (normal +x), k odd 10 mm from z- (normal -z) (ours: long x+, short z-)
    pos, want = [], []
    for k, (arm, tool) in enumerate(zip(m.arms, tools, strict=True)):
        lo, hi = _box(cfg, arm)
        J = _frame_jacobian(m, arm, tool)
        if k % 2 == 0:
            pos.append([hi[0] - 0.02, 0.0, 0.1])
            want.append((J[0], _step(cfg, 0.02)))
            assert _near_faces(cfg, arm, pos[-1]) == ["x+"], arm
        else:
            pos.append([0.3, 0.0, lo[2] + 0.01])
            want.append((-J[2], _step(cfg, 0.01)))
            assert _near_faces(cfg, arm, pos[-1]) == ["z-"], arm
    pos = np.array(pos)
    dq = np.zeros(m.nq)
    for k, arm in enumerate(m.arms):                     # one arm moves: only its frame's row
        group = _mask(m, arm)
        rows, b, st = _rows(w, m, pos, dq, group)
        assert len(rows) == 1 and np.allclose(rows[0], np.where(group, want[k][0], 0.0), rtol=0, atol=1e-12), arm
        assert np.any(rows[0][group]) and not np.any(rows[0][~group]), arm
        assert b == [pytest.approx(want[k][1], abs=1e-15)] and isinstance(b[0], float), arm
        assert _codes(st) == set()
    every = _mask(m, *m.arms)
    rows, b, st = _rows(w, m, pos, dq, every)
    assert len(rows) == len(m.arms)
    for k in range(len(m.arms)):                         # in the arms' order (ours: long x+, short z-)
        assert np.allclose(rows[k], np.where(every, want[k][0], 0.0), rtol=0, atol=1e-12), k
        assert b[k] == pytest.approx(want[k][1], abs=1e-15), k
    # nothing commanded: no rows; nothing near: no rows
    assert _rows(w, m, pos, dq, np.zeros(m.nq, dtype=bool))[:2] == ([], [])
    far = _centres(cfg, m)
    assert all(_near_faces(cfg, a, p) == [] for a, p in zip(m.arms, far, strict=True))
    assert _rows(w, m, far, dq, every)[:2] == ([], [])


def test_a_face_exactly_0_05_m_away_adds_no_row(robot):
    m = robot[0]
    base = robot_safety(m)
    group = np.ones(m.nq, dtype=bool)
    for i, (arm, tool) in enumerate(zip(m.arms, _tools(m), strict=True)):
        lo, hi = _box(base, arm)
        cfg = _with_boxes(base, {arm: (lo, (0.05, hi[1], hi[2]))})   # ours, short arm: (0.05, 0.5, 0.6)
        w, m, _ = _walls(robot, cfg)
        pos = np.array([INSIDE] * len(m.arms))
        pos[i] = [0.0, 0.0, 0.1]                         # x+ exactly 0.05 - 0.0 = 0.05 m away
        assert all(_near_faces(cfg, a, p, 0.05 + 1e-9) == ([] if a != arm else ["x+"])
                   for a, p in zip(m.arms, pos, strict=True)), arm
        assert _rows(w, m, pos, np.zeros(m.nq), group)[:2] == ([], []), arm
        pos[i, 0] = 1e-12                                # a hair nearer: its row
        assert len(_rows(w, m, pos, np.zeros(m.nq), group)[0]) == 1, arm
        y = hi[1] - 0.03
        if _ours(m) and arm == "short_arm":
            assert y == 0.47
        pos[i] = [0.0, y, 0.1]                           # y+ 30 mm away, x+ still exactly 0.05 m: y+ alone
        rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
        assert len(rows) == 1 and np.allclose(rows[0], _frame_jacobian(m, arm, tool)[1]), arm


def _joint_with_a_zero_axis(m, arm: str, tool: str) -> tuple[int, int, int]:
    """A joint of ``arm`` that moves its tool along one base axis (the first with |J| > 1e-6) and not at all along
    another (exactly 0: z if it can, ours the turret about z), found from the Jacobian: (joint, moved, zero)."""
    J = _frame_jacobian(m, arm, tool)
    for j in m.arm_q_indices[arm]:
        moved = [k for k in range(3) if abs(J[k, j]) > 1e-6]
        zero = [k for k in range(3) if J[k, j] == 0.0]
        if moved and zero:
            return int(j), moved[0], zero[-1]
    raise AssertionError(f"{arm}: no joint moves {tool} along one axis and not at all along another")


def test_a_frame_the_source_does_not_move_is_skipped_but_the_others_are_kept(robot):
    w, m, cfg = _walls(robot)
    tools = _tools(m)
    pos = np.array([[_box(cfg, a)[1][0] - 0.02, 0.0, 0.1] for a in m.arms])
    assert all(_near_faces(cfg, a, p) == ["x+"] for a, p in zip(m.arms, pos, strict=True))
    for i, arm in enumerate(m.arms):                     # the other arms' tools are not moved by the group
        group = _mask(m, arm)
        rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
        J = _frame_jacobian(m, arm, tools[i])
        assert len(rows) == 1 and np.allclose(rows[0], np.where(group, J[0], 0.0)), arm
    # a face the group cannot move the frame toward (ours: the turret turns about z, no z row) is skipped alone
    for i, arm in enumerate(m.arms):
        j, moved, zero = _joint_with_a_zero_axis(m, arm, tools[i])
        if _ours(m) and arm == "long_arm":
            assert (j, moved, zero) == (m.arm_q_indices["long_arm"][0], 0, 2)     # the turret: x+ kept, z- not
        only_j = np.zeros(m.nq, dtype=bool)
        only_j[j] = True
        lo, hi = _box(cfg, arm)
        p = np.array(INSIDE)
        p[moved], p[zero] = hi[moved] - 0.02, lo[zero] + 0.02
        pos2 = _centres(cfg, m)
        pos2[i] = p
        assert _near_faces(cfg, arm, p) == sorted([FACES[3 + moved], FACES[zero]], key=FACES.index), arm
        rows, b, _ = _rows(w, m, pos2, np.zeros(m.nq), only_j)
        J = _frame_jacobian(m, arm, tools[i])
        assert J[zero, j] == 0.0 and J[moved, j] != 0.0
        assert len(rows) == 1 and np.allclose(rows[0], np.where(only_j, J[moved], 0.0)), arm   # the moved face only
        assert b == [pytest.approx(_step(cfg, 0.02), abs=1e-15)], arm


def test_inside_the_buffer_a_requested_motion_gives_the_margin_back_and_only_then(robot):
    w, m, cfg = _walls(robot)
    gap = 0.5 * WALL_BUFFER_M
    dq = np.zeros(m.nq)
    for i, arm in enumerate(m.arms):
        pos = _tool_at_x_plus(cfg, m, i, -gap)
        group = _mask(m, arm)
        st = SupervisorStatus()
        rows, b = w.constraints(pos, dq, group, st)      # default: no restore
        assert b == [0.0], arm
        rows, b, _ = _rows(w, m, pos, dq, group, restore=True)
        assert b == [pytest.approx(gap - WALL_BUFFER_M, abs=1e-15)] and b[0] < 0.0, arm


def test_outside_a_wall_a_requested_motion_comes_back_by_the_buffer_per_tick_never_at_once(robot):
    """A frame outside its wall (a setpoint re-seeded from a measurement up to its tolerance out): without a
    request nothing is asked of it (bound 0: it may not go farther); a requested motion must bring it back in by
    WALL_BUFFER_M per tick, not by its whole excess at once (3.2 mm in one 5 ms step would be a jump the joint
    gate cuts, leaving the final check to hold the arm), whatever the excess."""
    w, m, cfg = _walls(robot)
    dq = np.zeros(m.nq)
    for i, arm in enumerate(m.arms):
        for excess in (0.5 * WALL_BUFFER_M, 0.003, 0.02):
            pos = _tool_at_x_plus(cfg, m, i, excess)
            group = _mask(m, arm)
            rows, b, _ = _rows(w, m, pos, dq, group)                 # no request: it may not go farther
            assert b == [0.0], (arm, excess)
            rows, b, _ = _rows(w, m, pos, dq, group, restore=True)
            assert b == [-WALL_BUFFER_M], (arm, excess)


def test_constraints_report_the_pushed_faces_exactly_beyond_the_allowed_step(robot):
    w, m, cfg = _walls(robot)
    gap = 0.004
    for i, arm in enumerate(m.arms):
        pos = _tool_at_x_plus(cfg, m, i, -gap)
        group = _mask(m, arm)
        rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
        assert len(rows) == 1, arm
        row, allowed = rows[0], b[0]
        j = int(np.argmax(np.abs(row) * (np.abs(row) < 1.0)))   # a joint with 0 < |row| < 1: every product reachable
        assert 0.0 < abs(row[j]) < 1.0, arm

        def dq_with_out(target: float, row=row, j=j, group=group) -> np.ndarray:
            t = target / row[j]
            for _ in range(100):
                if row[j] * t == target:
                    break
                t = np.nextafter(t, np.inf if (row[j] * t < target) == (row[j] > 0) else -np.inf)
            dq = np.zeros(m.nq)
            dq[j] = t
            assert float(np.where(group, row, 0.0) @ dq) == target
            return dq

        for target in (allowed, allowed + 1e-12):            # at the allowed step (+ 1e-12): not reported
            _, _, st = _rows(w, m, pos, dq_with_out(target), group)
            assert _codes(st) == set(), (arm, target)
        push = dq_with_out(allowed + 1e-6)
        _, _, st = _rows(w, m, pos, push, group)
        assert _codes(st) == {"DECELERATE_FOR_WALL"}, arm
        _, _, st = _rows(w, m, pos, push, group, report=False)
        assert _codes(st) == set(), arm                  # report=False: rows only


def test_a_box_off_the_base_origin_still_limits_a_frame_near_its_lower_face(robot):
    m = robot[0]
    base = robot_safety(m)
    for i, (arm, tool) in enumerate(zip(m.arms, _tools(m), strict=True)):
        cfg = _with_boxes(base, {arm: ((0.1, 0.1, 0.1), base.wall_box(arm)[1])})   # ours, long arm: as ever
        w, m, _ = _walls(robot, cfg)
        pos = _centres(cfg, m)
        pos[i] = [0.12, 0.3, 0.3]                        # 20 mm above the lower x face (x = +0.1)
        assert all(_near_faces(cfg, a, p) == ([] if a != arm else ["x-"])
                   for a, p in zip(m.arms, pos, strict=True)), arm
        group = _mask(m, arm)
        rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
        J = _frame_jacobian(m, arm, tool)
        assert len(rows) == 1 and np.allclose(rows[0], np.where(group, -J[0], 0.0)), arm
        assert b[0] == pytest.approx(_step(cfg, 0.02), abs=1e-15), arm
