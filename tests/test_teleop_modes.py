"""Teleop: Cartesian DLS straight lines and singularity statuses, joint mode eq. 1 (time scaling, reaching
presets), base mode limits, mode switching only at rest."""

import math

import numpy as np
import pytest

from onboard.teleop.base_drive import BaseDrive
from onboard.teleop.cartesian_ik import CartesianIk
from onboard.teleop.config import TeleopConfig
from onboard.teleop.input_filter import shape_axis
from onboard.teleop.joint_mode import at_target, joint_mode_step
from onboard.teleop.mode_state import ModeState
from tests._loop_helpers import Loop, model_and_presets
from tests.robots import robot_safety, start_configuration


def test_deadband_is_continuous_and_rejects_nan():
    assert shape_axis(0.04, 0.05) == 0.0 and shape_axis(1.0, 0.05) == 1.0
    assert abs(shape_axis(0.0501, 0.05)) < 1e-3 and shape_axis(float("nan"), 0.05) == 0.0
    assert shape_axis(-7.0, 0.05) == -1.0


def _first_arm_loop(robot) -> tuple[Loop, str, str]:
    """A loop on ``robot`` from its start presets, its first arm selected: (loop, arm, tool frame)."""
    m, p = robot
    arm = m.arms[0]
    loop = Loop(start_configuration(p, m), robot=robot)
    return loop, arm, m.description.arm(arm).tool_frame


def test_cartesian_stick_moves_the_tool_on_a_straight_line_holding_orientation(robot):
    """On each robot the suite runs on (``robot``): its first arm from its start preset, stick up. An arm of
    six joints or more holds its tool's orientation; one of fewer moves its position alone (the four-arm
    robot's three: its orientation follows from the joints, ``cartesian_ik.py``)."""
    loop, arm, tool = _first_arm_loop(robot)
    m = loop.model
    loop.run(3)
    R0 = m.frame_pose(tool, loop.sup.q_setpoint).rotation.copy()
    p0 = m.tool_position_in_arm_base(arm, loop.sup.q_setpoint)
    loop.run(60, z=1.0)
    p1 = m.tool_position_in_arm_base(arm, loop.sup.q_setpoint)
    d = p1 - p0
    assert d[2] > 0.08 and np.linalg.norm(d[:2]) < 0.01 * d[2] + 1e-3
    R1 = m.frame_pose(tool, loop.sup.q_setpoint).rotation
    angle = np.arccos(np.clip((np.trace(R0.T @ R1) - 1) / 2, -1, 1))
    if len(m.arm_q_indices[arm]) >= 6:
        assert angle < 0.02


def test_speed_is_capped_at_the_configured_tool_speed(robot):
    loop, arm, _ = _first_arm_loop(robot)
    m = loop.model
    loop.run(3)
    loop.run(40, z=1.0, y=1.0)
    a = m.tool_position_in_arm_base(arm, loop.sup.q_setpoint)
    loop.run(1, z=1.0, y=1.0)
    b = m.tool_position_in_arm_base(arm, loop.sup.q_setpoint)
    speed = np.linalg.norm(b - a) / loop.dt
    assert speed <= np.sqrt(2) * loop.tel.cfg.max_tool_speed_m_s * 1.02


def _near_singular(p, m, elbow_rad: float) -> np.ndarray:
    """Long arm almost straight (elbow ``elbow_rad`` from the stretched singularity), wrist pitched."""
    q = p.configuration("folded", "folded")
    q[m.arm_q_indices["long_arm"]] = [0.0, 0.3, elbow_rad, 0.0, 0.3, 0.0]
    return q


def test_near_a_singularity_the_step_slows_and_says_so_without_a_jump():
    """Pushing up stretches the arm toward the elbow singularity: the step is scaled down (0 < scale < 1),
    named DECELERATE_FOR_SINGULARITY, and smaller than the same twist's step from farther away; pushing down
    (away from it) is neither scaled nor flagged, and its step stays small (no jump from the damping)."""
    m, p = model_and_presets()
    cfg = TeleopConfig()
    ik = CartesianIk(m, cfg)
    up, down = np.array([0.0, 0.0, 0.25, 0, 0, 0]), np.array([0.0, 0.0, -0.25, 0, 0, 0])
    q = _near_singular(p, m, 0.05)
    toward = ik.step("long_arm", q, up, 0.01)
    assert cfg.singularity_decelerate_condition < toward.condition_number < cfg.singularity_halt_condition
    assert toward.codes == ("DECELERATE_FOR_SINGULARITY",)
    assert 0.0 < toward.speed_scale < 1.0
    assert np.allclose(toward.twist, up * toward.speed_scale)
    away = ik.step("long_arm", q, down, 0.01)
    assert away.codes == () and away.speed_scale == 1.0
    q_next = q.copy()
    q_next[m.arm_q_indices["long_arm"]] += away.dq_arm
    assert ik.condition(ik.arm_jacobian("long_arm", q_next)[0]) < away.condition_number
    for st in (toward, away):
        assert np.max(np.abs(st.dq_arm)) < 0.05


def test_singularity_status_is_raised_when_the_step_approaches_it():
    """Closer still (condition number above the halt threshold) the step toward the singularity is halted
    and named HALT_FOR_SINGULARITY; the step away is still allowed (backing out is always possible)."""
    m, p = model_and_presets()
    cfg = TeleopConfig()
    ik = CartesianIk(m, cfg)
    q = _near_singular(p, m, 0.02)
    st = ik.step("long_arm", q, np.array([0.0, 0.0, 0.25, 0, 0, 0]), 0.01)
    assert st.condition_number > cfg.singularity_halt_condition
    assert st.codes == ("HALT_FOR_SINGULARITY",)
    assert st.speed_scale == 0.0 and not np.any(st.dq_arm)
    back = ik.step("long_arm", q, np.array([0.0, 0.0, -0.25, 0, 0, 0]), 0.01)
    assert back.codes == () and back.speed_scale == 1.0 and np.any(back.dq_arm)


@pytest.mark.xfail(strict=True, reason="cartesian_ik.py: with kappa = inf the 'kappa_next > kappa' test is never "
                   "true, so the damped step at an exact singularity carries no status (found by issue 16)")
def test_at_an_exact_singularity_the_damped_step_is_named():
    m, p = model_and_presets()
    ik = CartesianIk(m, TeleopConfig())
    q = p.configuration("folded", "folded")
    q[m.arm_q_indices["long_arm"]] = [0.0, 0.0, 0.02, 0.0, 0.0, 0.0]    # straight up, wrist axes aligned
    st = ik.step("long_arm", q, np.array([0.0, 0.0, 0.25, 0, 0, 0]), 0.01)
    assert not np.isfinite(st.condition_number)
    assert set(st.codes) & {"DECELERATE_FOR_SINGULARITY", "HALT_FOR_SINGULARITY"}


def _toward_stretched(m, p, arm: str, ik: CartesianIk, cfg: TeleopConfig) -> list[tuple[np.ndarray, float]]:
    """Configurations of ``arm`` on the straight joint-space line from its start preset to all zeros (stretched:
    a singularity of each arm of the suite), with their condition numbers, where kappa is finite and above the
    decelerate threshold."""
    q0 = start_configuration(p, m)
    idx = m.arm_q_indices[arm]
    out = []
    for t in np.linspace(0.0, 1.0, 101):
        q = q0.copy()
        q[idx] = (1.0 - t) * q0[idx]
        k = ik.condition(ik.arm_jacobian(arm, q)[0])
        if math.isfinite(k) and k > cfg.singularity_decelerate_condition:
            out.append((q, k))
    return out


def test_near_a_singularity_on_every_arm_only_a_step_away_from_it_moves_unscaled(robot):
    """On every arm of every robot, at configurations near its stretched singularity (decelerate and halt zones
    of the condition number), for a tool velocity of 0.25 m/s along each axis of the arm base, both ways: a step
    reported with no code never raises kappa; above the halt threshold a step either does not move (named
    HALT_FOR_SINGULARITY) or leads away from the singularity; a scaled step is named; there is always a way
    out (some direction moves and lowers kappa); and no step jumps (the damped least squares bound
    |dq| <= |t| dt / (2 lambda) at that kappa's damping). kappa of the next configuration is measured here, on
    the model, after the step the IK returned."""
    m, p = robot
    cfg = TeleopConfig()
    ik = CartesianIk(m, cfg)
    k_dec, k_halt = cfg.singularity_decelerate_condition, cfg.singularity_halt_condition
    zones = {"decelerate": 0, "halt": 0}
    for arm in m.arms:
        idx = m.arm_q_indices[arm]
        near = _toward_stretched(m, p, arm, ik, cfg)
        assert any(k < k_halt for _, k in near) and any(k >= k_halt for _, k in near), (arm, [k for _, k in near])
        for q, kappa in near:
            zones["halt" if kappa >= k_halt else "decelerate"] += 1
            ways_out = 0
            for axis in range(3):
                for sign in (1.0, -1.0):
                    tw = np.zeros(6)
                    tw[axis] = 0.25 * sign
                    st = ik.step(arm, q, tw, 0.01)
                    assert st.condition_number == pytest.approx(kappa, rel=1e-9)
                    # damped least squares: |dq| <= |W t| dt / (2 lambda), here |t| = 0.25 m/s, W <= 1, lambda
                    # rising from damping_min to damping_max between the thresholds (module docstring)
                    ramp = min((kappa - k_dec) / (k_halt - k_dec), 1.0)
                    lam = cfg.damping_min + (cfg.damping_max - cfg.damping_min) * ramp
                    assert np.linalg.norm(st.dq_arm) <= 0.25 * 0.01 / (2.0 * lam) + 1e-12, (arm, kappa)
                    q_next = q.copy()
                    q_next[idx] += st.dq_arm
                    k_next = ik.condition(ik.arm_jacobian(arm, q_next)[0])
                    if st.codes == ():
                        assert st.speed_scale == 1.0 and k_next <= kappa, (arm, kappa, k_next, tw)
                    elif st.speed_scale < 1.0:
                        assert st.codes == ("HALT_FOR_SINGULARITY",) if st.speed_scale == 0.0 else \
                            st.codes == ("DECELERATE_FOR_SINGULARITY",)
                    if kappa >= k_halt and np.any(st.dq_arm):
                        assert k_next <= kappa, (arm, kappa, k_next, tw, st.codes)
                    if kappa >= k_halt and not np.any(st.dq_arm):
                        assert st.codes == ("HALT_FOR_SINGULARITY",)
                    ways_out += bool(np.any(st.dq_arm)) and k_next < kappa
            assert ways_out, (arm, kappa)
    assert zones["decelerate"] and zones["halt"], zones


def test_joint_mode_matches_eq1_at_the_papers_period_and_in_time_at_other_rates():
    cfg = TeleopConfig()
    q0, target = np.array([0.0, 1.0]), np.array([1.0, -0.5])
    q = q0.copy()
    for _ in range(5):
        q = joint_mode_step(q, target, cfg, 0.05)
    ref = q0.copy()
    for _ in range(5):
        ref = ref + 0.1 * np.tanh(2 * (target - ref))
    assert np.allclose(q, ref)
    qf = q0.copy()
    for _ in range(25):                     # same 0.25 s at 100 Hz
        qf = joint_mode_step(qf, target, cfg, 0.01)
    assert np.allclose(qf, ref, atol=0.01)


def test_joint_mode_reaches_each_preset_from_random_states(robot):
    m, p = robot
    cfg = TeleopConfig()
    rng = np.random.default_rng(7)
    arm = m.arms[0]
    idx = m.arm_q_indices[arm]
    for name in p.in_order(arm)[:2]:
        target = p.get(arm, name)
        for _ in range(10):
            q = rng.uniform(m.lower[idx], m.upper[idx])
            for _ in range(4000):
                q = joint_mode_step(q, target, cfg, 0.01)
                if at_target(q, target, cfg):
                    break
            assert at_target(q, target, cfg)


def test_joint_mode_through_the_supervisor_reaches_each_preset_from_nearby_safe_states(robot):
    """The first arm, from safe states near each of its two button presets (``preset_folded`` / ``preset_extended``:
    the arm's first and second preset on another robot), reaches the preset with its button held, through the
    supervisor. At least two of the four states are tried."""
    m, p = robot
    s = robot_safety(m)
    arm = m.arms[0]
    rng = np.random.default_rng(11)
    idx = m.arm_q_indices[arm]
    tried = 0       # (the test before this one skipped every state on ours: its margins, 60 / 40 mm, were more
    #                 than the folded short arm's 55.8 mm, so it never ran the loop)
    for button in ("folded", "extended"):
        name = p.for_button(arm, button)
        assert name is not None
        for _ in range(2):
            q0 = p.full_configuration({**{a: p.start(a) for a in m.arms}, arm: name})
            q0[idx] += rng.uniform(-0.15, 0.15, len(idx))
            if np.any(q0[idx] < m.lower[idx]) or np.any(q0[idx] > m.upper[idx]):
                continue
            if m.in_collision(q0, s.threshold_m, s.ground_threshold_m):   # not in the limited zone
                continue
            tried += 1
            loop = Loop(q0, robot=robot)
            loop.step(loop.inp(pressed=frozenset({"mode_joint"})))
            loop.run(2)
            assert loop.tel.mode == "joint"
            hold = frozenset({f"preset_{button}"})
            for _ in range(400):
                if "JOINT_TARGET_REACHED" in loop.step(loop.inp(held=hold)).status.codes:
                    break
            assert np.allclose(loop.sup.q_setpoint[idx], p.get(arm, name), atol=0.01), (arm, name)
    assert tried >= 2


def test_joint_mode_moves_only_while_the_preset_button_is_held(robot):
    """The second preset's button (``preset_extended``: the arm's second preset on another robot) held in joint
    mode moves the selected arm toward it, and only while held."""
    m, p = robot
    arm = m.arms[0]
    idx = m.arm_q_indices[arm]
    loop = Loop(start_configuration(p, m), robot=robot)
    loop.step(loop.inp(pressed=frozenset({"mode_joint"})))
    loop.run(2)
    q0 = loop.sup.q_setpoint
    second = p.for_button(arm, "extended")
    assert second is not None and np.max(np.abs(p.get(arm, second) - q0[idx])) > 0.1
    hold = frozenset({"preset_extended"})
    out = loop.run(40, held=hold)
    assert out.status.source == "joint" and not np.allclose(out.q_setpoint[idx], q0[idx])
    others = np.setdiff1d(np.arange(m.nq), idx)
    assert np.array_equal(out.q_setpoint[others], q0[others])       # nothing but the selected arm
    outs = [loop.step(loop.inp()) for _ in range(200)]               # released: it stops (ramps down)
    assert np.array_equal(outs[-1].q_setpoint, outs[-2].q_setpoint)
    assert not np.allclose(outs[-1].q_setpoint[idx], p.get(arm, second), atol=0.05)


def test_a_blocked_joint_move_stops_with_a_named_collision_status():
    m, p = model_and_presets()
    # folded -> extended straight in joint space crosses the short arm
    loop = Loop(p.configuration("folded", "folded"))
    loop.step(loop.inp(pressed=frozenset({"mode_joint"})))
    loop.run(2)
    q0 = loop.sup.q_setpoint
    codes = set()
    for _ in range(400):
        codes |= set(loop.step(loop.inp(held=frozenset({"preset_extended"}))).status.codes)
    assert codes & {"HALT_FOR_COLLISION", "DECELERATE_FOR_COLLISION"}
    assert m.min_distance(loop.sup.q_setpoint, "long_arm").distance_m >= 0.04 - 1e-9
    others = np.setdiff1d(np.arange(m.nq), m.arm_q_indices["long_arm"])
    assert np.array_equal(loop.sup.q_setpoint[others], q0[others])   # the short arm was not pushed away


def test_base_mode_respects_speed_and_acceleration_limits():
    cfg = TeleopConfig()
    bd = BaseDrive(cfg, 0.01)
    prev = bd.v_omega.copy()
    for k in range(400):
        bd.step(1.0 if k < 200 else -1.0, 1.0 if k % 50 < 25 else -1.0)
        dv = np.abs(bd.v_omega - prev)
        assert dv[0] <= cfg.base_accel_m_s2 * 0.01 + 1e-12 and dv[1] <= cfg.turn_accel_rad_s2 * 0.01 + 1e-12
        assert abs(bd.v_omega[0]) <= cfg.max_base_speed_m_s and abs(bd.v_omega[1]) <= cfg.max_turn_rate_rad_s
        prev = bd.v_omega.copy()
    w = bd.track_speeds(0.5, 0.0)
    assert np.allclose(w, 0.5 / cfg.sprocket_radius_m)


def test_mode_or_arm_switch_waits_until_the_arm_is_at_rest(robot):
    s = ModeState()
    s.request(mode="joint", arm="short_arm")
    assert not s.update(at_rest=False) and s.mode == "cartesian"
    assert s.update(at_rest=True) and (s.mode, s.arm) == ("joint", "short_arm")
    m, p = robot
    loop = Loop(start_configuration(p, m), robot=robot)
    loop.run(2)
    loop.run(30, x=1.0)
    out = loop.step(loop.inp(pressed=frozenset({"select_other_arm"}), x=1.0))
    assert loop.tel.arm == m.arms[0] and "MODE_SWITCH_PENDING" in out.status.codes
    for _ in range(50):
        loop.step(loop.inp(x=1.0))
    assert loop.tel.arm == m.arms[1]


def _jaw_opening(m, gripper: str):
    """The gripper's opening by the URDF's geometry alone, independent of the teleop's and presets' notion of
    open: the distance between the link the gripper joint moves and the other jaw (the child of the joint that
    mimics it: Baxter's second finger) or, with one moving jaw, the link it moves on (ours: finger to hand)."""
    import xml.etree.ElementTree as ET

    joints = {j.get("name"): j for j in ET.parse(m.urdf_path).getroot().findall("joint")}
    moving = joints[gripper].find("child").get("link")
    followers = [j for j, (lead, _, _) in m.mimic.items() if lead == gripper]
    other = joints[followers[0]].find("child").get("link") if followers else joints[gripper].find("parent").get(
        "link")

    def opening(q: np.ndarray) -> float:
        m.forward(m.apply_mimic(q.copy()))
        a, b = m.data.oMf[m.frame_ids[moving]], m.data.oMf[m.frame_ids[other]]
        return float(np.linalg.norm((b.inverse() * a).translation))
    return opening


def test_the_gripper_buttons_close_and_open_the_jaw(robot):
    """On every arm with a gripper: ``gripper_close`` narrows the jaw and ``gripper_open`` widens it, judged by
    the URDF's geometry (:func:`_jaw_opening`). Ours closes as the joint's value grows (models/dualarm/presets.toml: 0 =
    fully open; found inverted in round 3); Baxter's fingers open as theirs grows (baxter/presets.toml: open =
    the upper limit), so a fixed sign closed ours and opened Baxter's (found here, 2026-12-21)."""
    from onboard.teleop.controller import TeleopController
    from onboard.teleop.operator_input import OperatorInput

    m, p = robot
    arms = [a for a in m.description.arms if a.gripper_joint]
    assert arms or m.urdf_path != model_and_presets()[0].urdf_path
    if not arms:
        pytest.skip("no arm of this robot has a gripper")
    for a in arms:
        g = m.q_index(a.gripper_joint)
        opening = _jaw_opening(m, a.gripper_joint)
        q = start_configuration(p, m)
        q[g] = 0.5 * (m.lower[g] + m.upper[g])          # half way
        m.apply_mimic(q)
        tel = TeleopController(m, p, TeleopConfig(initial_arm=a.name), 0.005)
        for button, closer in (("gripper_close", True), ("gripper_open", False)):
            req = None
            for k in range(5):
                req = tel.step(OperatorInput(stamp_s=0.005 * k, seq=k + 1, held=frozenset({"deadman", button})), q)
            assert g in req.group
            assert req.q_desired[g] != q[g]
            assert (opening(req.q_desired) < opening(q)) == closer, f"{a.name}: {button} moved the jaw the wrong way"
