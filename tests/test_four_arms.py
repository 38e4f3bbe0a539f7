"""Four arms (issue 15 item 2: any number of arms from one to four): the four-arm test robot
(``models/quadarm``, written by ``tools/make_quadarm.py``: a pedestal with a three-joint arm on each side, each
0.37 m from its two neighbours and able to swing over their side) passes the setup assistant's check, its
committed description is what its tools write, the teleop selects each of the four arms in turn, the supervisor
keeps an arm pushed into its neighbour at d0 or more as the independent oracle measures it on the URDF (and the
same push with the pairs pruned from the product's query does collide, so the check can fail), and a planned
switch of every arm moves in the union of the four arms' joints. The whole service on this robot:
``tests/test_service_four_arms.py``."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from onboard.cli import main as onboard_main
from onboard.config import REPO_ROOT
from onboard.model.description import RobotDescription
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.planning import PlannerConfig, SwitchPlanner, SwitchRequest
from onboard.service.config import load_config
from tests._loop_helpers import Loop
from tests.oracle import Oracle
from tests.robots import load_robot, robot_safety

CONFIG = REPO_ROOT / "models" / "quadarm" / "robot.toml"
ARMS = ("front_arm", "left_arm", "rear_arm", "right_arm")


def _oracle(m: RobotModel) -> Oracle:
    arms = m.description.arms
    return Oracle(m.joint_names, urdf_path=m.urdf_path, arm_base_links={a.name: a.base_frame for a in arms},
                  tool_frames={a.name: a.tool_frame for a in arms})


def test_the_four_arm_robot_passes_the_setup_assistants_check(tmp_path, capsys):
    code = onboard_main(["robot", "check", "--config", str(CONFIG), "--png", str(tmp_path / "check.png")])
    out = capsys.readouterr().out
    assert code == 0 and out.rstrip().endswith("no problems"), out
    for arm in ARMS:
        assert f"{arm}: joints {arm}_yaw, {arm}_shoulder, {arm}_elbow" in out
        assert f"preset {arm}.stowed" in out and f"preset {arm}.work" in out
    assert "drives: 16 on buses a, b" in out
    assert "rear_arm, right_arm reported in the status messages' extension fields" in out


def test_the_committed_description_is_what_its_tools_write(tmp_path, monkeypatch):
    """The URDF is ``tools/make_quadarm.py``'s output and the SRDF's disabled pairs are what ``onboard robot
    srdf`` computes for it (seeded): an edit of one without the other fails here."""
    import tools.make_quadarm as make

    assert make.urdf() == (REPO_ROOT / "models/quadarm/quadarm.urdf").read_text()
    out = tmp_path / "quadarm.srdf"
    assert onboard_main(["robot", "srdf", "--config", str(CONFIG), "-o", str(out)]) == 0

    def pairs(text: str) -> set[tuple[str, str, str]]:
        return {(a, b, r) for a, b, r in re.findall(
            r'<disable_collisions link1="([^"]+)" link2="([^"]+)" reason="([^"]+)"', text)}
    committed = (REPO_ROOT / "models/quadarm/quadarm.srdf").read_text()
    assert pairs(out.read_text()) == pairs(committed) and len(pairs(committed)) > 50


def test_the_teleop_selects_each_of_the_four_arms_in_turn_and_moves_only_the_selected_one():
    m, p = load_robot("quadarm")
    assert m.arms == ARMS and len(m.planning_q_indices) == 12
    q0 = p.full_configuration({a: "stowed" for a in m.arms})
    loop = Loop(q0, robot=(m, p))
    seen = [loop.tel.arm]
    for _ in range(4):
        loop.step(loop.inp(pressed=frozenset({"select_other_arm"})))
        seen.append(loop.tel.arm)
    assert seen == [*ARMS, "front_arm"]
    for _ in range(3):
        loop.step(loop.inp(pressed=frozenset({"select_other_arm"})))
    assert loop.tel.arm == "right_arm"
    loop.run(150, z=1.0)          # the tool up (Cartesian mode)
    moved = np.abs(loop.sup.q_setpoint - q0) > 1e-6
    names = [j for j, x in zip(m.joint_names, moved, strict=True) if x]
    assert names and all(j.startswith("right_arm_") for j in names), names


def _push_into_neighbour(m: RobotModel, p: Presets, ticks: int = 1500) -> tuple[float, float, set[str]]:
    """The left arm's tool pushed (Cartesian stick) along the line to the front arm's tool, both stowed: (the
    oracle's smallest distance over every pair during the push, the left arm's largest joint motion, every
    status code seen)."""
    o = _oracle(m)
    q0 = p.full_configuration({a: "stowed" for a in m.arms})
    loop = Loop(q0, robot=(m, p), safety=robot_safety(load_robot("quadarm")[0]))
    loop.step(loop.inp(pressed=frozenset({"select_other_arm"})))
    assert loop.tel.arm == "left_arm"
    m.forward(q0)
    left, front = m.description.arm("left_arm"), m.description.arm("front_arm")
    base = m.data.oMf[m.frame_ids[left.base_frame]]
    d = base.inverse().act(m.data.oMf[m.frame_ids[front.tool_frame]].translation) - \
        base.inverse().act(m.data.oMf[m.frame_ids[left.tool_frame]].translation)
    d = d / np.abs(d).max()
    axes = {"x": float(d[0]), "y": float(-d[1]), "z": float(d[2])}   # the stick's y is the tool's -y
    smallest, codes = np.inf, set()
    for _ in range(ticks):
        out = loop.step(loop.inp(**axes))
        codes |= set(out.status.codes)
        smallest = min(smallest, o.closest_pair(o.full_q(loop.sup.q_setpoint))[0])
    motion = float(np.max(np.abs((loop.sup.q_setpoint - q0)[m.arm_q_indices["left_arm"]])))
    return smallest, motion, codes


def test_an_arm_pushed_into_its_neighbour_stops_at_d0_by_the_oracle_on_the_urdf():
    m, p = load_robot("quadarm")
    cfg = robot_safety(m)
    smallest, motion, codes = _push_into_neighbour(m, p)
    assert motion > 0.2, "the left arm hardly moved: the push tested nothing"
    assert smallest >= cfg.d0_m - 1e-6, f"oracle distance {smallest * 1000:.1f} mm below d0"
    assert smallest < cfg.threshold_m + 0.005, f"stopped {smallest * 1000:.1f} mm away: it never came near"
    assert codes & {"DECELERATE_FOR_COLLISION", "HALT_FOR_COLLISION"}, codes


def test_the_same_push_collides_when_the_neighbours_pairs_are_pruned_from_the_products_query(tmp_path):
    """The check above can fail: with the front and left arms' link pairs disabled in the SRDF (a wrong
    'Never' of a pair computation), the product does not watch them, and the oracle, which measures every pair
    of the URDF, sees the left arm go through the front arm."""
    cfg = load_config(CONFIG)
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    links = [f"{a}_{k}" for a in ("front_arm", "left_arm") for k in ("turret", "upper", "fore", "hand", "jaw")]
    extra = "".join(f'  <disable_collisions link1="{a}" link2="{b}" reason="Never" />\n'
                    for a in links if a.startswith("front") for b in links if b.startswith("left"))
    pruned = tmp_path / "pruned.srdf"
    pruned.write_text(Path(srdf).read_text().replace("</robot>", extra + "</robot>"))
    m = RobotModel(urdf, pruned, description=RobotDescription.load(urdf, pruned, cfg.robot))
    p = Presets(m, cfg.model.path(cfg.model.presets))
    smallest, motion, _ = _push_into_neighbour(m, p)
    assert motion > 0.2 and smallest < cfg.safety.d0_m, f"{smallest * 1000:.1f} mm"


def test_a_planned_switch_of_every_arm_moves_in_the_union_of_the_four_arms_joints():
    m, p = load_robot("quadarm")
    cfg = robot_safety(m)
    planner = SwitchPlanner(m, p, PlannerConfig(roadmap_nodes=0, retries=0), cfg.threshold_m,
                            cfg.ground_threshold_m, cfg)
    start = p.full_configuration({a: "stowed" for a in m.arms})
    path = planner.plan(start, SwitchRequest(presets={a: "work" for a in m.arms}))
    assert path.dense.ok
    goal = p.full_configuration({a: "work" for a in m.arms})
    np.testing.assert_allclose(path.waypoints[-1], goal, atol=1e-9)
    assert len(m.planning_q_indices) == 12   # the search space: every arm's three joints
    moved = np.ptp(path.waypoints, axis=0) > 1e-6
    for a in m.arms:
        assert np.any(moved[m.arm_q_indices[a]]), f"{a} did not move"
    assert not np.any(moved[np.setdiff1d(np.arange(m.nq), m.planning_q_indices)]), "a gripper moved"
    o = _oracle(m)
    cfg_d0 = cfg.d0_m
    dense = np.concatenate([np.linspace(a, b, 20, endpoint=False) for a, b in
                            zip(path.waypoints[:-1], path.waypoints[1:], strict=True)] + [path.waypoints[-1:]])
    worst = min(o.closest_pair(o.full_q(q))[0] for q in dense)
    assert worst >= cfg_d0, f"the path passes {worst * 1000:.1f} mm from a collision (oracle)"


def test_the_cartesian_stick_moves_a_three_joint_arms_tool_on_a_straight_line():
    """An arm of three joints cannot hold its tool's orientation while the tool moves: the teleop's task is the
    tool's position alone there (``cartesian_ik.py``). The stick forward moves the tool 0.2 m forward, level and
    straight (until the stretching arm's joints reach their velocity limits, beyond this test); weighing an
    orientation hold against it bent the path (here by 47 mm)."""
    m, p = load_robot("quadarm")
    q0 = p.full_configuration({a: "stowed" for a in m.arms})
    loop = Loop(q0, robot=(m, p))
    arm = m.description.arm("front_arm")

    def tool() -> np.ndarray:
        m.forward(loop.sup.q_setpoint)
        base = m.data.oMf[m.frame_ids[arm.base_frame]]
        return base.inverse().act(m.data.oMf[m.frame_ids[arm.tool_frame]].translation)
    start, path = tool(), []
    for _ in range(90):
        out = loop.step(loop.inp(x=1.0))
        assert not out.status.codes, out.status.codes   # nothing limited the request
        path.append(tool())
    path = np.array(path)
    assert path[-1, 0] - start[0] > 0.1, "the tool hardly moved forward"
    off_line = np.max(np.abs(path[:, 1:] - start[1:]))
    assert off_line < 0.002, f"the tool left its straight line by {off_line * 1000:.1f} mm"


def test_the_roadmap_of_another_robot_is_built_in_a_child_process_not_in_the_services():
    """``build_roadmap(in_process=True)`` builds in a child process so that the build does not contend with the
    control loop for the GIL. The child loaded our default SRDF whatever the robot, found another key and exited
    3, and the parent built in-process (Baxter's loop ran 128 ticks in 30 s meanwhile): now the child loads the
    robot's own SRDF and description and returns the roadmap."""
    import dataclasses

    m, p = load_robot("quadarm")
    cfg = robot_safety(m)
    planner = SwitchPlanner(m, p, PlannerConfig(roadmap_nodes=40, retries=0), cfg.threshold_m,
                            cfg.ground_threshold_m, cfg)
    planner.roadmap_settings = dataclasses.replace(planner.roadmap_settings, nodes=40)
    rm = planner._build_in_child(planner.roadmap_key(), lambda: False)
    assert rm is not None, "the child did not build this robot's roadmap"
