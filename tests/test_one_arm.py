"""One arm (issue 15 item 2: any number of arms from one to four): the one-arm test robot (``models/onearm``,
written by ``tools/make_onearm.py``: a wheeled chassis with one six-joint arm near the front of its deck and a
two-jaw gripper whose second jaw is a ``<mimic>`` of the first) passes the setup assistant's check, its committed
description is what its tools write, the teleop's arm button keeps the one arm, a Cartesian push moves its six
joints alone and holds the tool's orientation, the arm pushed into its own chassis, into the ground and out to
its wall stops there as the independent oracle measures it on the URDF (and the same push with that stage's
input taken away does go through, so each check can fail), a planned switch between its two presets is clean,
and the whole service runs it on the twin (the stick, the wheels, a planned switch, ``onboard log check``)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from onboard.cli import main as onboard_main
from onboard.config import REPO_ROOT
from onboard.model.description import RobotDescription
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.planning import PlannerConfig, SwitchPlanner, SwitchRequest
from onboard.record.oracle import srdf_arms
from onboard.safety.config import SafetyConfig, WallBox
from onboard.service.config import load_config
from tests._loop_helpers import Loop
from tests.oracle import Oracle
from tests.robots import load_robot, robot_safety

CONFIG = REPO_ROOT / "models" / "onearm" / "robot.toml"
SRDF = REPO_ROOT / "models" / "onearm" / "onearm.srdf"
URDF = REPO_ROOT / "models" / "onearm" / "onearm.urdf"
ARM = "arm"
JOINTS = ("arm_yaw", "arm_shoulder", "arm_elbow", "arm_wrist_pitch", "arm_wrist_yaw", "arm_wrist_roll")
COLLISION_CODES = {"DECELERATE_FOR_COLLISION", "HALT_FOR_COLLISION"}


def _oracle(m: RobotModel) -> Oracle:
    """The oracle on the URDF: every pair of collision objects two moving joints apart or more, except the pair
    the SRDF's maker says touches by design (the two jaws, reason "Gripper"; never a computed pair)."""
    a = m.description.arm(ARM)
    _, _, given = srdf_arms(SRDF.read_text(), [ARM])
    return Oracle(
        m.joint_names,
        urdf_path=m.urdf_path,
        arm_base_links={ARM: a.base_frame},
        tool_frames={ARM: a.tool_frame},
        excluded_link_pairs=given,
    )


def _codes(out) -> set[str]:
    return {str(getattr(c, "value", c)) for c in out.status.codes}


# ---------------------------------------------------------------------------------------------- 1. description
def test_the_one_arm_robot_passes_the_setup_assistants_check(tmp_path, capsys):
    code = onboard_main(["robot", "check", "--config", str(CONFIG), "--png", str(tmp_path / "check.png")])
    out = capsys.readouterr().out
    assert code == 0 and out.rstrip().endswith("no problems"), out
    assert "base wheeled, ground at z = -0.11 m" in out  # base_link on the wheels' axle
    assert f"{ARM}: joints {', '.join(JOINTS)}; base frame arm_base, tool frame arm_tool; gripper arm_gripper" in out, (
        out
    )
    assert "joint arm_gripper_mimic mimics arm_gripper (x 1 + 0)" in out
    assert f"preset {ARM}.stowed" in out and f"preset {ARM}.ready" in out
    assert "drives: 9 on buses arm, base" in out  # six arm joints, the lead jaw, two wheels
    assert "extension fields" not in out  # one arm: nothing beyond the status messages' two
    assert (tmp_path / "check.png").stat().st_size > 0


def test_the_committed_description_is_what_its_tools_write(tmp_path):
    """The URDF is ``tools/make_onearm.py``'s output and the SRDF's disabled pairs are what ``onboard robot
    srdf`` computes for it (seeded), the maker's jaw pair kept: an edit of one without the other fails here."""
    import tools.make_onearm as make

    assert make.urdf() == URDF.read_text()
    out = tmp_path / "onearm.srdf"
    assert onboard_main(["robot", "srdf", "--config", str(CONFIG), "-o", str(out)]) == 0

    def pairs(text: str) -> set[tuple[str, str, str]]:
        return set(re.findall(r'<disable_collisions link1="([^"]+)" link2="([^"]+)" reason="([^"]+)"', text))

    committed = SRDF.read_text()
    assert pairs(out.read_text()) == pairs(committed) and len(pairs(committed)) > 10
    assert ("arm_jaw_lower", "arm_jaw_upper", "Gripper") in pairs(committed)
    # every link pair of the arm against the chassis is watched (none disabled but the turret's, adjacent)
    base_pairs = {(a, b, r) for a, b, r in pairs(committed) if "base_link" in (a, b) and ("arm_" in a + b)}
    assert base_pairs == {("arm_turret", "base_link", "Adjacent")}, base_pairs


def test_the_description_reads_as_one_arm_on_a_wheeled_base():
    m, p = load_robot("onearm")
    d = m.description
    assert m.arms == (ARM,) and d.arm_names == (ARM,)
    a = d.arm(ARM)
    assert (a.joints, a.base_frame, a.tool_frame, a.gripper_joint) == (JOINTS, "arm_base", "arm_tool", "arm_gripper")
    assert (d.base, d.flippers, d.tracks) == ("wheeled", (), ("left_wheel", "right_wheel"))
    assert m.joint_names == (*JOINTS, "arm_gripper", "arm_gripper_mimic")  # the wheels are velocity-only
    assert m.mimic == {"arm_gripper_mimic": ("arm_gripper", 1.0, 0.0)}
    assert p.in_order(ARM) == ["stowed", "ready"] and p.start(ARM) == "stowed"
    assert len(m.planning_q_indices) == 6
    # the floor: [robot].ground_z_m is where the oracle finds it on the URDF alone (the casters' lowest point)
    assert m.ground_z_m == pytest.approx(-0.11) and _oracle(m).ground_z == pytest.approx(m.ground_z_m, abs=1e-9)


# ---------------------------------------------------------------------------------------------- 2. teleop
def _tool_pose(m: RobotModel, q: np.ndarray) -> pin.SE3:
    a = m.description.arm(ARM)
    m.forward(q)
    return m.data.oMf[m.frame_ids[a.base_frame]].inverse() * m.data.oMf[m.frame_ids[a.tool_frame]]


def test_the_arm_button_keeps_the_one_arm_and_a_cartesian_push_moves_its_six_joints_and_holds_the_tool():
    """The stick sideways (the tool's -y, 0.8 s at 0.25 m/s) from "ready": the tool moves 0.17 m on a straight
    line, every one of the six joints takes part, nothing else moves, and the tool's orientation stays within
    1 mrad of where it was (a six-joint arm's task is the tool's position and orientation, ``cartesian_ik.py``;
    measured 1e-5 rad)."""
    m, p = load_robot("onearm")
    q0 = p.full_configuration({ARM: "ready"})
    loop = Loop(q0, robot=(m, p))
    assert loop.tel.arm == ARM
    for _ in range(3):
        loop.step(loop.inp(pressed=frozenset({"select_other_arm"})))
        assert loop.tel.arm == ARM
    start = _tool_pose(m, q0)
    turned, off_line = 0.0, 0.0
    for _ in range(80):
        out = loop.step(loop.inp(y=1.0))
        assert not out.status.codes, out.status.codes  # nothing limited the request
        pose = _tool_pose(m, loop.sup.q_setpoint)
        turned = max(turned, float(np.linalg.norm(pin.log3(start.rotation.T @ pose.rotation))))
        off_line = max(off_line, float(np.max(np.abs((pose.translation - start.translation)[[0, 2]]))))
    moved_by = start.translation[1] - pose.translation[1]
    assert moved_by > 0.15, f"the tool moved {moved_by * 1000:.0f} mm"
    assert off_line < 0.002, f"the tool left its straight line by {off_line * 1000:.1f} mm"
    assert turned < 1e-3, f"the tool turned by {turned:.4f} rad while it moved"
    moved = {j for j, x in zip(m.joint_names, np.abs(loop.sup.q_setpoint - q0) > 1e-6, strict=True) if x}
    assert moved == set(JOINTS), moved


def test_the_gripper_button_closes_both_jaws_the_mimic_following_its_lead():
    m, p = load_robot("onearm")
    q0 = p.full_configuration({ARM: "ready"})
    loop = Loop(q0, robot=(m, p))
    loop.run(100, held=frozenset({"gripper_close"}))
    q = loop.sup.q_setpoint
    lead, mimic = m.q_index("arm_gripper"), m.q_index("arm_gripper_mimic")
    assert q[lead] > 0.01, "the jaw did not close"  # open at 0 (presets.toml), closing toward 0.03 m
    assert q[mimic] == pytest.approx(q[lead], abs=1e-12)
    assert np.allclose(q[m.arm_q_indices[ARM]], q0[m.arm_q_indices[ARM]]), "the gripper button moved the arm"


def test_the_supervisor_puts_the_mimic_jaw_where_its_lead_puts_it_whatever_the_request_says():
    """The second jaw has no drive: a request that moves the lead jaw alone (a source that forgot the follower)
    still ends with both jaws together, so the configuration the final check judges is the robot's."""
    from onboard.safety.motion_request import MotionRequest

    m, p = load_robot("onearm")
    loop = Loop(p.full_configuration({ARM: "ready"}), robot=(m, p))
    lead, mimic = m.q_index("arm_gripper"), m.q_index("arm_gripper_mimic")
    for _ in range(100):
        loop.t += loop.dt
        q_des = loop.sup.q_setpoint.copy()
        q_des[lead] = min(q_des[lead] + 0.0002, 0.03)
        loop.sup.tick(MotionRequest(source="joint", q_desired=q_des, arm=ARM, group=(lead,)), loop.inp(), loop.t, 0.1)
    q = loop.sup.q_setpoint
    assert q[lead] > 0.01 and q[mimic] == pytest.approx(q[lead], abs=1e-12), (q[lead], q[mimic])


# ---------------------------------------------------------------------------------------------- 3. pushes
@dataclasses.dataclass
class Push:
    robot_m: float = math.inf  # the oracle's smallest distance over every pair
    robot_pair: tuple[str, str] = ("", "")
    ground_m: float = math.inf  # the oracle's lowest arm object above the ground
    tool_max: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, -math.inf))  # in arm_base
    motion: float = 0.0  # the largest arm joint motion (rad)
    codes: set[str] = dataclasses.field(default_factory=set)


def _push(m: RobotModel, p: Presets, preset: str, safety: SafetyConfig, ticks: int = 400, **axes: float) -> Push:
    """The Cartesian stick held from ``preset`` through the teleop and the supervisor (of ``m`` and ``safety``),
    each setpoint measured by the oracle on the URDF."""
    o = _oracle(m)
    q0 = p.full_configuration({ARM: preset})
    loop = Loop(q0, robot=(m, p), safety=safety)
    r = Push()
    tool = m.description.arm(ARM).tool_frame
    for _ in range(ticks):
        out = loop.step(loop.inp(**axes))
        r.codes |= _codes(out)
        fq = o.full_q(loop.sup.q_setpoint)
        d, k = o.closest_pair(fq)
        if d < r.robot_m:
            r.robot_m, r.robot_pair = d, o.pair_links(k)
        r.ground_m = min(r.ground_m, o.ground_distances(fq)[ARM].distance_m)
        r.tool_max = np.maximum(r.tool_max, o.walled_points(fq)[tool])
    r.motion = float(np.max(np.abs((loop.sup.q_setpoint - q0)[m.arm_q_indices[ARM]])))
    return r


def test_the_arm_pushed_down_onto_its_own_chassis_stops_at_d0_by_the_oracle():
    """From "stowed" (turned back over the deck, the jaws 0.15 m above it) the stick down: the jaws approach the
    chassis, the approach is scaled and stops at d0 or more on the URDF's own geometry (the arm may slide along
    the deck, as the direction-aware scaling allows)."""
    m, p = load_robot("onearm")
    cfg = robot_safety(m)
    r = _push(m, p, "stowed", cfg, z=-1.0)
    assert r.motion > 0.2, "the arm hardly moved: the push tested nothing"
    assert "base_link" in r.robot_pair, f"the closest approach was {r.robot_pair}, not the chassis"
    assert r.robot_m >= cfg.d0_m - 1e-6, f"oracle distance {r.robot_m * 1000:.1f} mm below d0"
    assert r.robot_m < cfg.threshold_m + 0.005, f"stopped {r.robot_m * 1000:.1f} mm away: it never came near"
    assert r.codes & COLLISION_CODES, r.codes


def _pruned_model(tmp_path: Path) -> tuple[RobotModel, Presets]:
    """The product's model with every arm link against the chassis disabled in the SRDF (a wrong 'Never' of a
    pair computation): the supervisor does not watch the chassis."""
    cfg = load_config(CONFIG)
    links = ("arm_upper", "arm_fore", "arm_wrist1", "arm_wrist2", "arm_hand", "arm_jaw_upper", "arm_jaw_lower")
    extra = "".join(f'  <disable_collisions link1="{a}" link2="base_link" reason="Never" />\n' for a in links)
    pruned = tmp_path / "pruned.srdf"
    pruned.write_text(SRDF.read_text().replace("</robot>", extra + "</robot>"))
    urdf = cfg.model.path(cfg.model.urdf)
    m = RobotModel(urdf, pruned, description=RobotDescription.load(urdf, pruned, cfg.robot))
    return m, Presets(m, cfg.model.path(cfg.model.presets))


def test_the_same_push_goes_into_the_chassis_when_its_pairs_are_pruned_from_the_products_query(tmp_path):
    m, p = _pruned_model(tmp_path)
    cfg = load_config(CONFIG).safety
    r = _push(m, p, "stowed", cfg, z=-1.0)
    assert r.motion > 0.2 and r.robot_m < cfg.d0_m, f"{r.robot_m * 1000:.1f} mm ({r.robot_pair})"
    assert "base_link" in r.robot_pair, r.robot_pair


def test_the_arm_pushed_down_to_the_ground_ahead_of_the_chassis_stops_at_ground_d0_by_the_oracle():
    """From "ready" (the gripper down, 0.21 m above the floor ahead of the chassis) the stick down: the jaws stop
    at ``ground_d0`` or more above the floor the oracle takes from the chassis's casters."""
    m, p = load_robot("onearm")
    cfg = robot_safety(m)
    r = _push(m, p, "ready", cfg, z=-1.0)
    assert r.motion > 0.2, "the arm hardly moved"
    assert r.ground_m >= cfg.ground_d0_m - 1e-6, f"oracle ground distance {r.ground_m * 1000:.1f} mm"
    assert r.ground_m < cfg.ground_threshold_m + 0.005, f"stopped {r.ground_m * 1000:.1f} mm above the ground"
    assert r.robot_m >= cfg.d0_m - 1e-6, f"oracle robot distance {r.robot_m * 1000:.1f} mm"
    assert r.codes & COLLISION_CODES, r.codes


def test_the_same_push_goes_into_the_ground_when_the_product_takes_the_floor_lower():
    """The product's ground plane 0.3 m too low ([robot].ground_z_m 0.3 m below the casters): the supervisor lets
    the jaws down through the floor the oracle measures (the walls' lower face, 0.18 m below it, stops the tool)."""
    cfg = load_config(CONFIG)
    robot = dataclasses.replace(cfg.robot, ground_z_m=cfg.robot.ground_z_m - 0.3)
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    m = RobotModel(urdf, srdf, description=RobotDescription.load(urdf, srdf, robot))
    p = Presets(m, cfg.model.path(cfg.model.presets))
    r = _push(m, p, "ready", cfg.safety, z=-1.0)
    assert r.ground_m < 0.0, f"the jaws stayed {r.ground_m * 1000:.1f} mm above the floor"


def test_the_arm_pushed_forward_stops_at_its_wall_by_the_oracle():
    m, p = load_robot("onearm")
    cfg = robot_safety(m)
    lo, hi = cfg.wall_box(ARM)
    r = _push(m, p, "ready", cfg, ticks=300, x=1.0)
    assert r.tool_max[0] <= hi[0] + cfg.wall_tolerance_m, f"the tool {r.tool_max[0] - hi[0]:.4f} m past the wall"
    assert r.tool_max[0] > hi[0] - 0.005, f"the tool stopped {hi[0] - r.tool_max[0]:.3f} m short of the wall"
    assert "WALL_CONTACT" in r.codes or "DECELERATE_FOR_WALL" in r.codes, r.codes
    assert r.robot_m >= cfg.d0_m - 1e-6 and r.ground_m >= cfg.ground_d0_m - 1e-6


def test_the_same_push_goes_through_the_wall_when_the_supervisor_has_a_wider_box():
    m, p = load_robot("onearm")
    cfg = robot_safety(m)
    lo, hi = cfg.wall_box(ARM)
    wide = dataclasses.replace(cfg, arm_walls={ARM: WallBox(lower_m=lo, upper_m=(2.0, hi[1], hi[2]))})
    r = _push(m, p, "ready", wide, ticks=300, x=1.0)
    assert r.tool_max[0] > hi[0] + 0.02, f"the tool reached x = {r.tool_max[0]:.3f} m (wall at {hi[0]} m)"


# ---------------------------------------------------------------------------------------------- 4. planning
@pytest.mark.parametrize(("start", "goal"), [("stowed", "ready"), ("ready", "stowed")])
def test_a_planned_switch_between_the_two_presets_is_clean_by_the_dense_check_and_the_oracle(start, goal):
    m, p = load_robot("onearm")
    cfg = robot_safety(m)
    planner = SwitchPlanner(
        m, p, PlannerConfig(roadmap_nodes=0, retries=0), cfg.threshold_m, cfg.ground_threshold_m, cfg
    )
    path = planner.plan(p.full_configuration({ARM: start}), SwitchRequest(presets={ARM: goal}))
    assert path.dense.ok, path.dense
    np.testing.assert_allclose(path.waypoints[-1], p.full_configuration({ARM: goal}), atol=1e-9)
    moved = np.ptp(path.waypoints, axis=0) > 1e-6
    assert np.all(moved[m.arm_q_indices[ARM][:4]]), "a joint that differs between the presets did not move"
    assert not np.any(moved[np.setdiff1d(np.arange(m.nq), m.planning_q_indices)]), "a jaw moved"
    o = _oracle(m)
    lo, hi = (np.array(v) for v in cfg.wall_box(ARM))
    dense = np.concatenate(
        [np.linspace(a, b, 40, endpoint=False) for a, b in zip(path.waypoints[:-1], path.waypoints[1:], strict=True)]
        + [path.waypoints[-1:]]
    )
    worst, lowest, outside = math.inf, math.inf, 0.0
    for q in dense:
        fq = o.full_q(q)
        worst = min(worst, o.closest_pair(fq)[0])
        lowest = min(lowest, o.ground_distances(fq)[ARM].distance_m)
        t = o.walled_points(fq)["arm_tool"]
        outside = max(outside, float(np.max(np.maximum(lo - t, t - hi))))
    assert worst >= cfg.d0_m, f"the path passes {worst * 1000:.1f} mm from a collision (oracle)"
    assert lowest >= cfg.ground_d0_m, f"the path passes {lowest * 1000:.1f} mm above the ground (oracle)"
    assert outside <= cfg.wall_tolerance_m, f"the tool leaves its walls by {outside * 1000:.1f} mm"


# ---------------------------------------------------------------------------------------------- 5. service
@pytest.mark.serial
@pytest.mark.timeout(300)
def test_the_service_drives_the_one_arm_and_its_wheels_on_the_twin_switches_presets_and_the_log_checks_clean(tmp_path):
    """The real service (``--sim`` wiring: the twin behind nine emulated CiA 402 drives on two virtual buses, in
    lockstep with the loop) with a pymavlink operator: the vehicle names its one arm, its joints and presets; the
    arm button keeps the arm; the stick moves the arm's joints alone (read on the twin) and its tool in
    DUALARM_TOOL_STATE; the d-pad turns the wheels (CSV drives); a planned switch (DUALARM_CMD_PRESET_SWITCH,
    arm 0, preset 1) ends at "ready"; ``onboard log check`` finds no violation in the log."""
    from groundstation.hud_state import HudState
    from onboard.record.tools import main as log_main
    from tests.service_harness import Operator, ServiceRun, assert_arms_at_preset

    run = ServiceRun(tmp_path, config=CONFIG, overrides={"loop": {"sim_lockstep": True}})
    op = Operator(run.port).connect()
    try:
        svc, twin = run.svc, run.svc.sim_robot
        hud = HudState()
        arm_joints = set(JOINTS) | {"arm_gripper"}
        start = twin.joint_positions()
        q_stowed = svc.presets.full_configuration({ARM: "stowed"})
        for j in JOINTS:
            assert abs(start[j] - q_stowed[svc.model.q_index(j)]) < 0.02, (j, start[j])
        assert op.arm() == 0
        run.wait_for(lambda: svc.armed, 3.0, "armed")
        assert op.command(512, 53204.0)[-1].result == 0  # MAV_CMD_REQUEST_MESSAGE DUALARM_ROBOT_INFO

        def every_item() -> bool:
            for msg in op.messages("DUALARM_ROBOT_INFO"):
                hud.update(msg, 0.0)
            return bool(hud.info_arms) and len(hud.info_presets) >= 2 and len(hud.info_joints) >= len(arm_joints)

        run.wait_for(every_item, 3.0, "every DUALARM_ROBOT_INFO item")
        assert hud.arm_names == (ARM,), hud.arm_names
        assert set(JOINTS) <= set(hud.joint_names), hud.joint_names
        assert hud.preset_names(0) == ("stowed", "ready")
        op.press("RB")  # the arm button: still the one arm
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 20, 3.0, "the button seen")
        assert svc.teleop.arm == ARM
        for msg in op.messages("DUALARM_TOOL_STATE")[-4:]:
            hud.update(msg, 0.0)
        z_before = hud.tools_m[0][2]
        assert math.isfinite(z_before), hud.tools_m
        # the stick up (Cartesian) with the deadman: the arm's tool rises, the wheels stay
        op.hold("LB")
        op.stick(z=1.0)
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 10.0, "1 s of stick")
        op.neutral()
        op.release("LB")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 100, 5.0, "0.5 s to settle")
        now = twin.joint_positions()
        moved = {j: abs(now[j] - start[j]) for j in now}
        assert max(moved[j] for j in JOINTS) > 0.05, moved
        assert all(v < 0.01 for j, v in moved.items() if j not in JOINTS), moved

        def tool_z() -> float:
            for msg in op.messages("DUALARM_TOOL_STATE")[-4:]:
                hud.update(msg, 0.0)
            return hud.tools_m[0][2]

        run.wait_for(lambda: tool_z() > z_before + 0.05, 3.0, "the tool's height in DUALARM_TOOL_STATE to rise")
        # the d-pad forward with the deadman (base functions, every mode): both wheels turn forward
        before = twin.joint_positions()
        op.hold("LB", "DPAD_UP")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 10.0, "1 s of the d-pad")
        op.release("LB", "DPAD_UP")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 10.0, "1 s for the wheels to stop")
        now = twin.joint_positions()
        for w in ("left_wheel", "right_wheel"):
            assert now[w] - before[w] > 0.5, (w, before[w], now[w])
        assert all(abs(now[j] - before[j]) < 0.01 for j in arm_joints), "the d-pad moved the arm"
        # DUALARM_CMD_PRESET_SWITCH: arm 0 to preset 1 ("ready"), with the deadman held
        op.hold("LB")
        op.conn.mav.command_long_send(1, 1, 31010, 0, 0, 1, 0, 0, 0, 0, 0)
        run.wait_for(lambda: svc.switch.status().state == "done", 60.0, "the switch to ready")
        op.release("LB")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 5.0, "1 s held at ready")
        assert_arms_at_preset(run, "ready")
        assert "PROTECTIVE_STOP" not in run.codes() and svc.armed
    finally:
        op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"
