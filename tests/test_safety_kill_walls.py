"""walls.py stage alone (docs/notes/mutation.md): the faces and distances of paper eq. 2-4 (box + radial bound),
the excess per frame, the Cartesian clip and the joint-step constraints, against the module docstring and an
independent computation. The supervisor's final exact check hides a wrong wall stage (it brakes or holds
instead), so the stage is checked by itself. Fast: synthetic positions, one forward pass."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import ARMS
from onboard.safety.config import SafetyConfig
from onboard.safety.status import SupervisorStatus
from onboard.safety.walls import CONTACT_M, WALL_BUFFER_M, Walls
from tests._loop_helpers import model_and_presets

DT = 0.005


def _walls(cfg: SafetyConfig | None = None) -> tuple[Walls, object, np.ndarray]:
    m, p = model_and_presets()
    q = p.configuration("folded", "folded")
    w = Walls(m, cfg or SafetyConfig(), DT)
    m.forward(q)
    pin.computeJointJacobians(m.model, m.data)
    return w, m, q


def _radius(cfg: SafetyConfig, arm: str) -> float:
    lo, hi = cfg.wall_box(arm)
    return max(float(np.linalg.norm(c)) for c in itertools.product(*zip(lo, hi, strict=True)))


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def _step(cfg: SafetyConfig, dist: float) -> float:
    d = max(dist - WALL_BUFFER_M, 0.0)
    return min(d, (2.0 * cfg.wall_brake_accel_m_s2 * d) ** 0.5 * DT)


# the default boxes, and boxes whose farthest corner is at the lower bounds (and one off the base origin)
BOXES = [{}, {"long_arm_wall_lower_m": (-1.6, -0.7, -0.8), "long_arm_wall_upper_m": (0.3, 0.2, 0.1),
              "short_arm_wall_lower_m": (-0.2, -0.9, -0.3), "short_arm_wall_upper_m": (0.1, 0.5, 0.2)},
         {"short_arm_wall_lower_m": (-0.3, -0.2, -1.1), "short_arm_wall_upper_m": (0.2, 0.1, 0.9),
          "long_arm_wall_lower_m": (0.1, 0.1, 0.1), "long_arm_wall_upper_m": (1.5, 0.65, 0.65)}]


@pytest.mark.parametrize("box", range(len(BOXES)))
def test_faces_are_the_six_box_faces_and_the_radial_bound_of_eq_4(box):
    cfg = dataclasses.replace(SafetyConfig(), **BOXES[box])
    w, m, _ = _walls(cfg)
    rng = np.random.default_rng(3)
    for arm in ARMS:
        lo, hi = map(np.array, cfg.wall_box(arm))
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


def test_excess_is_per_frame_the_worst_of_box_and_radial_bound():
    cfg = SafetyConfig(wall_extra_frames=("long_arm_wrist1", "short_arm_wrist1"))
    w, m, _ = _walls(cfg)
    arms = [a for a, _ in w.frames]
    assert arms == ["long_arm", "short_arm", "long_arm", "short_arm"]
    # one frame outside an upper face, one outside a lower face, one inside, one beyond the radial bound only
    lo_l, hi_l = map(np.array, cfg.wall_box("long_arm"))
    lo_s, hi_s = map(np.array, cfg.wall_box("short_arm"))
    R_s = _radius(cfg, "short_arm")
    corner = hi_s + 0.1                                  # diagonally beyond the corner: radial excess the larger
    pos = np.array([hi_l + np.array([0.03, 0.0, 0.0]) - np.array([0.0, 0.1, 0.1]),
                    lo_s + np.array([0.1, -0.02, 0.1]),
                    0.5 * (lo_l + hi_l),
                    corner])
    want = []
    for (arm, _), p in zip(w.frames, pos, strict=True):
        lo, hi = map(np.array, cfg.wall_box(arm))
        want.append(max(np.max(p - hi), np.max(lo - p), np.linalg.norm(p) - _radius(cfg, arm)))
    got = w.excess(pos)
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    assert got[0] == pytest.approx(0.03) and got[1] == pytest.approx(0.02) and got[2] < -0.1
    assert got[3] == pytest.approx(float(np.linalg.norm(corner)) - R_s) and got[3] > 0.1 + 1e-3
    assert w.excess(pos.tolist()) == pytest.approx(got)          # any sequence of positions


def test_clip_twist_removes_the_outward_speed_beyond_the_braking_law_and_names_the_face():
    cfg = SafetyConfig()
    w, m, _ = _walls(cfg)
    lo, hi = map(np.array, cfg.wall_box("short_arm"))
    p = np.array([hi[0] - 0.004, 0.0, 0.1])            # 4 mm from x+, far from the rest
    allowed = _step(cfg, 0.004) / DT
    st = SupervisorStatus()
    out = w.clip_twist("short_arm", p, [1, 0, 0, 0, 0, 3], st)   # any numeric sequence, ints too
    assert np.allclose(out, [allowed, 0.0, 0.0, 0.0, 0.0, 3.0], rtol=0, atol=1e-12)
    assert _codes(st) == {"DECELERATE_FOR_WALL"} and st.wall_contacts == []
    # in contact (within CONTACT_M): the face is named
    for gap in (0.9 * CONTACT_M, 0.5 * CONTACT_M):
        st = SupervisorStatus()
        w.clip_twist("short_arm", np.array([hi[0] - gap, 0.0, 0.1]), np.array([0.2, 0, 0, 0, 0, 0.0]), st)
        assert _codes(st) == {"WALL_CONTACT"} and st.wall_contacts == ["short_arm_tool:x+"]
    # exactly the allowed speed, or 1e-12 above it, is not clipped and not reported (the stage's own numbers)
    exact = float(w._allowed_step(w._faces("short_arm", p)[1])[3] / DT)
    assert exact == pytest.approx(allowed, abs=1e-12)
    for v in (exact, exact + 1e-12):
        st = SupervisorStatus()
        out = w.clip_twist("short_arm", p, np.array([v, 0, 0, 0, 0, 0.0]), st)
        assert out[0] == v and _codes(st) == set(), v
    # inward and along: free
    st = SupervisorStatus()
    out = w.clip_twist("short_arm", p, np.array([-0.3, 0.3, 0.3, 0, 0, 0.0]), st)
    assert np.array_equal(out, [-0.3, 0.3, 0.3, 0, 0, 0]) and _codes(st) == set()


def test_the_radial_bound_clips_the_radial_speed_where_it_binds():
    """Near the farthest corner the box faces each allow their own braking step, and a diagonal motion adds them
    up beyond what the radial bound allows (the braking law is concave): eq. 4 clips what remains."""
    cfg = SafetyConfig()
    w, m, _ = _walls(cfg)
    R = _radius(cfg, "short_arm")
    hi = np.array(cfg.wall_box("short_arm")[1])
    u = hi / np.linalg.norm(hi)                         # toward the farthest corner
    p = u * (R - 0.02)
    st = SupervisorStatus()
    out = w.clip_twist("short_arm", p, np.concatenate([2.0 * u, np.zeros(3)]), st)
    assert float(u @ out[:3]) == pytest.approx(_step(cfg, 0.02) / DT, abs=1e-9)
    n, dist = w._faces("short_arm", p)
    assert all(out[i] <= _step(cfg, dist[3 + i]) / DT + 1e-9 for i in range(3))
    assert _codes(st) == {"DECELERATE_FOR_WALL"} and st.wall_contacts == []


def test_reports_name_each_face_and_count_contact_within_contact_m():
    w, m, _ = _walls()
    names = ["x-", "y-", "z-", "x+", "y+", "z+", "radial"]
    for k, name in enumerate(names):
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


def _frame_jacobian(w, m, i):
    arm, frame = w.frames[i]
    Rb = m.data.oMf[w._bid[arm]].rotation
    return Rb.T @ pin.getFrameJacobian(m.model, m.data, w._fid[i], pin.LOCAL_WORLD_ALIGNED)[:3]


def test_constraints_are_the_near_faces_rows_on_the_group_only():
    cfg = SafetyConfig()
    w, m, q = _walls(cfg)
    lo_l, hi_l = map(np.array, cfg.wall_box("long_arm"))
    lo_s, hi_s = map(np.array, cfg.wall_box("short_arm"))
    pos = np.array([[hi_l[0] - 0.02, 0.0, 0.1],          # long tool 20 mm from x+
                    [0.3, 0.0, lo_s[2] + 0.01]])          # short tool 10 mm from z-
    group = np.zeros(m.nq, dtype=bool)
    group[m.arm_q_indices["short_arm"]] = True           # the short arm moves: only its frame's rows
    dq = np.zeros(m.nq)
    rows, b, st = _rows(w, m, pos, dq, group)
    J = _frame_jacobian(w, m, 1)
    want = np.where(group, -J[2], 0.0)                   # z- normal (0, 0, -1)
    assert len(rows) == 1 and np.allclose(rows[0], want, rtol=0, atol=1e-12)
    assert b == [pytest.approx(_step(cfg, 0.01), abs=1e-15)] and isinstance(b[0], float)
    assert _codes(st) == set()
    both = group.copy()
    both[m.arm_q_indices["long_arm"]] = True
    rows, b, st = _rows(w, m, pos, dq, both)
    assert len(rows) == 2
    assert np.allclose(rows[0], np.where(both, _frame_jacobian(w, m, 0)[0], 0.0), rtol=0, atol=1e-12)
    assert b[0] == pytest.approx(_step(cfg, 0.02), abs=1e-15)
    # nothing commanded: no rows; nothing near: no rows
    assert _rows(w, m, pos, dq, np.zeros(m.nq, dtype=bool))[:2] == ([], [])
    far = np.array([0.5 * (lo_l + hi_l), 0.5 * (lo_s + hi_s)])
    assert _rows(w, m, far, dq, both)[:2] == ([], [])


def test_a_face_exactly_0_05_m_away_adds_no_row():
    cfg = dataclasses.replace(SafetyConfig(), short_arm_wall_upper_m=(0.05, 0.5, 0.6))
    w, m, q = _walls(cfg)
    pos = np.array([[0.3, 0.0, 0.1], [0.0, 0.0, 0.1]])     # x+ exactly 0.05 - 0.0 = 0.05 m away
    group = np.ones(m.nq, dtype=bool)
    assert _rows(w, m, pos, np.zeros(m.nq), group)[:2] == ([], [])
    pos[1, 0] = 1e-12                                    # a hair nearer: its row
    assert len(_rows(w, m, pos, np.zeros(m.nq), group)[0]) == 1
    pos[1] = [0.0, 0.47, 0.1]                            # y+ 30 mm away, x+ still exactly 0.05 m: y+ alone
    rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
    assert len(rows) == 1 and np.allclose(rows[0], _frame_jacobian(w, m, 1)[1])


def test_a_frame_the_source_does_not_move_is_skipped_but_the_others_are_kept():
    cfg = SafetyConfig()
    w, m, q = _walls(cfg)
    lo_l, hi_l = map(np.array, cfg.wall_box("long_arm"))
    lo_s, hi_s = map(np.array, cfg.wall_box("short_arm"))
    pos = np.array([[hi_l[0] - 0.02, 0.0, 0.1], [hi_s[0] - 0.02, 0.0, 0.1]])
    group = np.zeros(m.nq, dtype=bool)
    group[m.arm_q_indices["short_arm"]] = True           # the long tool (first) is not moved by the group
    rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
    assert len(rows) == 1 and np.allclose(rows[0], np.where(group, _frame_jacobian(w, m, 1)[0], 0.0))
    # a face the group cannot move the frame toward (the turret turns about z: no z row) is skipped alone
    turret = np.zeros(m.nq, dtype=bool)
    turret[m.arm_q_indices["long_arm"][0]] = True
    pos2 = np.array([[hi_l[0] - 0.02, 0.0, lo_l[2] + 0.02], 0.5 * (lo_s + hi_s)])
    rows, b, _ = _rows(w, m, pos2, np.zeros(m.nq), turret)
    J = _frame_jacobian(w, m, 0)
    assert J[2, m.arm_q_indices["long_arm"][0]] == 0.0
    assert len(rows) == 1 and np.allclose(rows[0], np.where(turret, J[0], 0.0))   # x+ only


def test_inside_the_buffer_a_requested_motion_gives_the_margin_back_and_only_then():
    cfg = SafetyConfig()
    w, m, q = _walls(cfg)
    hi = np.array(cfg.wall_box("short_arm")[1])
    gap = 0.5 * WALL_BUFFER_M
    pos = np.array([[0.3, 0.0, 0.1], [hi[0] - gap, 0.0, 0.1]])
    group = np.zeros(m.nq, dtype=bool)
    group[m.arm_q_indices["short_arm"]] = True
    dq = np.zeros(m.nq)
    st = SupervisorStatus()
    rows, b = w.constraints(pos, dq, group, st)          # default: no restore
    assert b == [0.0]
    rows, b, _ = _rows(w, m, pos, dq, group, restore=True)
    assert b == [pytest.approx(gap - WALL_BUFFER_M, abs=1e-15)] and b[0] < 0.0


def test_constraints_report_the_pushed_faces_exactly_beyond_the_allowed_step():
    cfg = SafetyConfig()
    w, m, q = _walls(cfg)
    hi = np.array(cfg.wall_box("short_arm")[1])
    gap = 0.004
    pos = np.array([[0.3, 0.0, 0.1], [hi[0] - gap, 0.0, 0.1]])
    group = np.zeros(m.nq, dtype=bool)
    group[m.arm_q_indices["short_arm"]] = True
    rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
    row, allowed = rows[0], b[0]
    j = int(np.argmax(np.abs(row) * (np.abs(row) < 1.0)))   # a joint with 0 < |row| < 1: every product reachable
    assert 0.0 < abs(row[j]) < 1.0

    def dq_with_out(target: float) -> np.ndarray:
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
        assert _codes(st) == set(), target
    push = dq_with_out(allowed + 1e-6)
    _, _, st = _rows(w, m, pos, push, group)
    assert _codes(st) == {"DECELERATE_FOR_WALL"}
    _, _, st = _rows(w, m, pos, push, group, report=False)
    assert _codes(st) == set()                  # report=False: rows only


def test_a_box_off_the_base_origin_still_limits_a_frame_near_its_lower_face():
    cfg = dataclasses.replace(SafetyConfig(), long_arm_wall_lower_m=(0.1, 0.1, 0.1))
    w, m, q = _walls(cfg)
    lo_s, hi_s = map(np.array, cfg.wall_box("short_arm"))
    pos = np.array([[0.12, 0.3, 0.3], 0.5 * (lo_s + hi_s)])    # 20 mm above the lower x face (x = +0.1)
    group = np.zeros(m.nq, dtype=bool)
    group[m.arm_q_indices["long_arm"]] = True
    rows, b, _ = _rows(w, m, pos, np.zeros(m.nq), group)
    J = _frame_jacobian(w, m, 0)
    assert len(rows) == 1 and np.allclose(rows[0], np.where(group, -J[0], 0.0))
    assert b[0] == pytest.approx(_step(cfg, 0.02), abs=1e-15)
