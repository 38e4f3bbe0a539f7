"""The safety supervisor on a robot that is not ours: Baxter, as published (example-robot-data), with its
hand-written configuration (models/baxter/robot.toml). The supervisor reads the arms, their frames, grippers
and walls from the description; these tests drive it with joint requests that would put an arm through its
wall and into the other arm, and judge what it let through with coal on the *published* geometry (the meshes
as triangle BVHs, the URDF's own cylinders), not with the model the supervisor measures with."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pinocchio as pin
import pytest

from onboard.config import REPO_ROOT
from onboard.model.description import RobotDescription
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from onboard.service.config import load_config
from onboard.teleop.operator_input import OperatorInput

DT = 0.005


@lru_cache(maxsize=1)
def _baxter():
    cfg = load_config(REPO_ROOT / "models/baxter/robot.toml")
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    m = RobotModel(urdf, srdf, description=RobotDescription.load(urdf, srdf, cfg.robot))
    return cfg, m, Presets(m, cfg.model.path(cfg.model.presets))


def published_oracle_arguments(m: RobotModel) -> dict:
    """:class:`GeometryOracle`'s arguments for Baxter as published (:class:`_Published`)."""
    import xml.etree.ElementTree as ET

    desc = m.description
    published = ET.parse(m.urdf_path.parents[1] / "srdf" / "baxter_manipulation.srdf").getroot()
    ours = ET.parse(REPO_ROOT / "models/baxter/baxter.srdf").getroot()
    given = [(dc.get("link1"), dc.get("link2")) for dc in published.iter("disable_collisions")
             if dc.get("reason") in ("Adjacent", "Default", "User")]
    given += [(dc.get("link1"), dc.get("link2")) for dc in ours.iter("disable_collisions")
              if dc.get("reason") == "Gripper"]
    return {"urdf_path": m.urdf_path, "arm_base_links": {a.name: a.base_frame for a in desc.arms},
            "tool_frames": {a.name: a.tool_frame for a in desc.arms}, "excluded_link_pairs": given}


class _Published:
    """The independent oracle (``onboard/record/oracle.py``) on the published URDF and its meshes: every pair
    not rigidly attached or adjacent in the tree is measured, except those the published SRDF
    (``baxter_manipulation.srdf``, the makers') says touch by design (reasons Adjacent, Default: in contact at
    the default pose, User: hand-given) and our "Gripper" pairs (two fingers of one gripper). Not ours: the
    pairs our SRDF computed (Never, Always, ...) are claims this oracle tests. The smallest distance over both
    arms at q."""

    def __init__(self, m: RobotModel) -> None:
        from onboard.record.oracle import GeometryOracle

        self.oracle = GeometryOracle(**published_oracle_arguments(m))

    def min_distance(self, q: np.ndarray) -> tuple[float, tuple[str, str]]:
        best = min(self.oracle.arm_distances(q).values(), key=lambda r: r.distance_m)
        return best.distance_m, best.pair


def _armed(sup: Supervisor) -> tuple[float, int]:
    """Armed with neutral sticks, then the deadman pressed: the state in which motion may pass."""
    t, seq = 0.0, 1
    assert sup.operator.arm(255, OperatorInput(stamp_s=t, seq=seq)).ok
    return t, seq


def _drive(sup: Supervisor, m: RobotModel, arm: str, target: np.ndarray, ticks: int) -> list[np.ndarray]:
    """``ticks`` joint requests for ``target`` on ``arm``'s joints, deadman held; the setpoints let through."""
    t, seq = _armed(sup)
    group = tuple(int(i) for i in m.arm_q_indices[arm])
    out = []
    for n in range(ticks):
        t += DT
        seq += 1
        held = frozenset({"deadman"}) if n > 0 else frozenset()     # a fresh press after one tick up
        inp = OperatorInput(stamp_s=t, held=held, seq=seq)
        q_des = sup.q_setpoint.copy()
        q_des[list(group)] = target[list(group)]
        res = sup.tick(MotionRequest("joint", q_des, arm=arm, group=group), inp, t, 0.1)
        out.append(res.q_setpoint.copy())
    return out


def test_an_arm_driven_through_its_wall_stops_at_it():
    """untucked -> level on the left arm carries its gripper 0.9 m ahead of the shoulder; with the box's front
    face at 0.8 m it stops there (the published geometry's tool frame, computed by Pinocchio on the URDF)."""
    cfg, m, presets = _baxter()
    box = cfg.safety.arm_walls["left_arm"]
    upper = (0.8, box.upper_m[1], box.upper_m[2])
    safety = dataclasses.replace(cfg.safety, arm_walls={**cfg.safety.arm_walls,
                                                        "left_arm": dataclasses.replace(box, upper_m=upper)})
    sup = Supervisor(m, safety, DT)
    q0 = presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"})
    target = presets.full_configuration({"left_arm": "level", "right_arm": "untucked"})
    sup.seed(q0)
    path = _drive(sup, m, "left_arm", target, 600)
    full = pin.buildModelFromUrdf(str(m.urdf_path))
    data = full.createData()
    base, tool = full.getFrameId("left_arm_mount"), full.getFrameId("left_gripper")

    def x_of(q):
        pin.framesForwardKinematics(full, data, q)
        return float(data.oMf[base].actInv(data.oMf[tool].translation)[0])

    xs = [x_of(q) for q in path]
    assert x_of(q0) < 0.4 and max(xs) > 0.75, "the arm moved toward the wall"     # not vacuous
    assert max(xs) <= 0.8 + safety.wall_tolerance_m, max(xs)
    assert xs[-1] >= 0.8 - 0.005                 # held against the wall (the wrist may still roll: it stays put)
    # and without the wall it goes on to the preset (the wall is what stopped it)
    free = Supervisor(m, cfg.safety, DT)
    free.seed(q0)
    assert max(x_of(q) for q in _drive(free, m, "left_arm", target, 600)) > 0.85


def test_an_arm_driven_into_the_other_arm_never_comes_closer_than_d0_on_the_published_geometry():
    """The left arm driven toward a configuration 2 cm or more inside the right arm (seeded): whatever it meets
    first on the way (the right arm, the torso, its own links), every watched pair stays at d0 or more on the
    published geometry, and it stops there rather than short of it."""
    cfg, m, presets = _baxter()
    sup = Supervisor(m, cfg.safety, DT)
    q0 = presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"})
    oracle = _Published(m)
    # the target: the first seeded left-arm configuration whose left arm is inside the right arm (published
    # geometry, at least 2 cm deep)
    rng = np.random.default_rng(20261220)
    idx = m.arm_q_indices["left_arm"]
    for _ in range(2000):
        target = q0.copy()
        target[idx] = rng.uniform(m.lower[idx], m.upper[idx])
        d_target, target_pair = oracle.min_distance(target)
        if d_target < -0.02 and any(ln.startswith(("right_", "r_gripper")) for ln in target_pair):
            break
    else:
        pytest.fail("no seeded configuration puts the left arm into the right one")
    sup.seed(q0)
    path = _drive(sup, m, "left_arm", target, 800)
    d = [oracle.min_distance(q) for q in path[::4]]
    moved = np.abs(path[-1] - q0).max()
    assert moved > 0.3, "the arm moved toward the other"
    worst, pair = min(d)
    assert worst >= cfg.safety.d0_m - 1e-4, (worst, pair)
    assert min(m.min_distance(path[-1], a).distance_m for a in m.arms) < cfg.safety.threshold_m, \
        "it stopped at the other arm, not short of it"
    print(f"target {-1e3 * d_target:.0f} mm deep ({target_pair}); closest let through {1e3 * worst:.1f} mm on the "
          f"published geometry ({pair}; d0 {1e3 * cfg.safety.d0_m:.0f} mm)")


@pytest.mark.parametrize("joint", ["left_s1", "left_e1"])
def test_each_joint_stops_inside_its_published_limit(joint):
    cfg, m, presets = _baxter()
    sup = Supervisor(m, cfg.safety, DT)
    q0 = presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"})
    sup.seed(q0)
    i = m.q_index(joint)
    target = q0.copy()
    target[i] = m.upper[i] + 1.0
    full = pin.buildModelFromUrdf(str(m.urdf_path))
    hi = float(full.upperPositionLimit[full.joints[full.getJointId(joint)].idx_q])
    path = _drive(sup, m, "left_arm", target, 400)
    reached = max(q[i] for q in path)
    assert reached > q0[i] + 0.1, "the joint moved toward its limit"
    assert reached <= hi - cfg.safety.joint_margin_rad + 1e-9, (reached, hi)


def test_the_teleop_drives_either_arm_in_cartesian_mode_and_the_wall_holds():
    """The operator's stick on Baxter: Cartesian mode pushes the left gripper forward (its base frame's x)
    until the 0.6 m wall holds it (without it the arm reaches 0.73 m, where it halts for the singularity);
    'select other arm' at rest switches to the right arm, which then moves while the left stays put. The teleop
    takes the arms, tool frames and grippers from the description."""
    from onboard.teleop.config import TeleopConfig
    from onboard.teleop.controller import TeleopController

    cfg, m, presets = _baxter()
    box = cfg.safety.arm_walls["left_arm"]
    safety = dataclasses.replace(cfg.safety, arm_walls={
        **cfg.safety.arm_walls, "left_arm": dataclasses.replace(box, upper_m=(0.6, box.upper_m[1], box.upper_m[2]))})
    sup = Supervisor(m, safety, DT)
    tel = TeleopController(m, presets, TeleopConfig(initial_arm="left_arm"), DT)
    q0 = presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"})
    sup.seed(q0)
    t, seq = _armed(sup)

    def step(held=frozenset({"deadman"}), pressed=frozenset(), **axes):
        nonlocal t, seq
        t += DT
        seq += 1
        inp = OperatorInput(stamp_s=t, held=held, pressed=pressed, seq=seq, **axes)
        return sup.tick(tel.step(inp, sup.q_setpoint), inp, t, 0.1)

    def tool_x(arm, q):
        m.forward(q)
        d = m.description.arm(arm)
        base, tool = m.data.oMf[m.frame_ids[d.base_frame]], m.data.oMf[m.frame_ids[d.tool_frame]]
        return float(base.actInv(tool.translation)[0])

    step(held=frozenset())                                   # deadman up once: the next press is fresh
    outs = [step(x=1.0) for _ in range(500)]
    xs = [tool_x("left_arm", o.q_setpoint) for o in outs]
    assert xs[-1] > 0.595 and max(xs) <= 0.6 + safety.wall_tolerance_m, (xs[-1], max(xs))
    assert "WALL_CONTACT" in outs[-1].status.codes, outs[-1].status.codes
    q_left = sup.q_setpoint.copy()
    for _ in range(20):                                      # sticks released, at rest
        step()
    step(pressed=frozenset({"select_other_arm"}))
    for _ in range(5):
        step()
    assert tel.state.arm == "right_arm"
    r0 = tool_x("right_arm", sup.q_setpoint)
    for _ in range(200):
        out = step(x=1.0)
    assert tool_x("right_arm", out.q_setpoint) > r0 + 0.1
    left = m.arm_q_indices["left_arm"]
    assert np.abs(out.q_setpoint[left] - q_left[left]).max() < 1e-3   # the left arm stayed (its wrist may settle)


def test_the_gripper_button_moves_both_fingers_of_a_mimic_gripper():
    from onboard.teleop.config import TeleopConfig
    from onboard.teleop.controller import TeleopController

    cfg, m, presets = _baxter()
    sup = Supervisor(m, cfg.safety, DT)
    tel = TeleopController(m, presets, TeleopConfig(initial_arm="left_arm"), DT)
    sup.seed(presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"}))
    t, seq = _armed(sup)
    lead, follow = m.q_index("l_gripper_l_finger_joint"), m.q_index("l_gripper_r_finger_joint")
    q0 = sup.q_setpoint.copy()
    for n in range(200):
        t += DT
        seq += 1
        held = frozenset({"deadman", "gripper_close"}) if n > 0 else frozenset()   # from open (its upper limit)
        inp = OperatorInput(stamp_s=t, held=held, seq=seq)
        out = sup.tick(tel.step(inp, sup.q_setpoint), inp, t, 0.1)
    q = out.q_setpoint
    assert q0[lead] - q[lead] > 0.005, "the driven finger moved (closing: Baxter's finger value shrinks)"
    assert q[follow] == pytest.approx(-q[lead], abs=1e-9), (q[lead], q[follow], q0[lead], q0[follow])


def test_a_preset_switch_of_both_arms_is_planned_and_every_state_of_it_is_safe_on_the_published_geometry():
    """untucked -> neutral for both of Baxter's arms (the planner's space: the union of the arms it switches,
    14 joints), inside the walls; the executed path, sampled every 0.5 deg, keeps every watched pair at d0 or
    more on the published geometry and every walled frame inside its box."""
    from onboard.planning.config import PlannerConfig
    from onboard.planning.planner import SwitchPlanner
    from onboard.planning.request import SwitchRequest
    from onboard.planning.rrt_connect import seed_ompl

    cfg, m, presets = _baxter()
    seed_ompl(15)
    pl = SwitchPlanner(m, presets, dataclasses.replace(PlannerConfig(), budget_s=60.0, roadmap_nodes=0),
                       threshold_m=cfg.safety.threshold_m, ground_threshold_m=cfg.safety.ground_threshold_m,
                       safety=cfg.safety)
    pl.max_states = 200_000
    q0 = presets.full_configuration({"left_arm": "untucked", "right_arm": "untucked"})
    path = pl.plan(q0, SwitchRequest(presets={"left_arm": "neutral", "right_arm": "neutral"}))
    goal = presets.full_configuration({"left_arm": "neutral", "right_arm": "neutral"})
    assert np.abs(path.waypoints[-1] - goal).max() < 1e-9 and np.abs(path.waypoints[0] - q0).max() < 1e-9
    assert len(m.planning_q_indices) == 14
    oracle = _Published(m)
    walls = pl.validity.walls
    step = np.radians(0.5)
    # and a random safe configuration of both arms (paper 5.3), drawn where the start can reach
    random_path = pl.plan(q0, SwitchRequest(random_seed=7))
    for p in (path, random_path):
        worst = (np.inf, None)
        for a, b in zip(p.waypoints[:-1], p.waypoints[1:], strict=True):
            n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
            for s in np.linspace(0.0, 1.0, n + 1):
                q = m.apply_mimic(a + s * (b - a))
                d, pair = oracle.min_distance(q)
                worst = min(worst, (d, pair))
                m.forward(q)
                assert walls.excess(walls.positions()).max() <= cfg.safety.wall_tolerance_m
        print(f"planned in {p.search_time_s:.2f} s ({len(p.waypoints)} waypoints, {p.method}); closest on the "
              f"published geometry {1e3 * worst[0]:.1f} mm ({worst[1]})")
        assert worst[0] >= cfg.safety.d0_m, worst
    assert np.abs(random_path.waypoints[-1] - q0).max() > 0.3      # it went somewhere
