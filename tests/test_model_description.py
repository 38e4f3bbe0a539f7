"""The robot description as data (``onboard/model/description.py``, issue 15 item 1): our robot read from its SRDF
and ``[robot]`` gives exactly the arms, joints, frames and grippers the code was written for; a different robot
(one arm on a fixed base, presets in the SRDF) reads as itself; every inconsistency is named."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from onboard.config import ConfigError, RobotConfig
from onboard.model.description import DescriptionError, RobotDescription
from onboard.model.robot_model import DEFAULT_DESCRIPTION, SRDF_PATH, URDF_PATH
from onboard.service.config import load_config


def test_our_robot_reads_as_the_two_arms_the_code_was_written_for():
    d = RobotDescription.load(URDF_PATH, SRDF_PATH, load_config().robot)
    assert d == DEFAULT_DESCRIPTION
    assert d.arm_names == ("long_arm", "short_arm")
    assert d.arm("long_arm").joints == ("long_arm_turret", "long_arm_shoulder", "long_arm_elbow",
                                        "long_arm_wrist1", "long_arm_wrist2", "long_arm_wrist3")
    assert d.arm("short_arm").joints == ("short_arm_yaw", "short_arm_shoulder", "short_arm_elbow",
                                         "short_arm_wrist1", "short_arm_wrist2", "short_arm_wrist3")
    assert [(a.base_frame, a.tool_frame, a.gripper_joint) for a in d.arms] == [
        ("long_arm_base", "long_arm_tool", "long_arm_gripper"),
        ("short_arm_base", "short_arm_tool", "short_arm_gripper")]
    assert (d.base, d.flippers, d.tracks) == ("tracked", ("front_flipper", "rear_flipper"),
                                              ("left_track", "right_track"))


URDF_ONE_ARM = """<?xml version="1.0"?>
<robot name="torso">
  <link name="world"/>
  <link name="arm_base"/>
  <link name="l1"><collision><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision></link>
  <link name="l2"><collision><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision></link>
  <link name="l3"><collision><geometry><box size="0.05 0.05 0.1"/></geometry></collision></link>
  <link name="tool"/>
  <link name="jaw"><collision><geometry><box size="0.02 0.02 0.05"/></geometry></collision></link>
  <joint name="mount" type="fixed"><parent link="world"/><child link="arm_base"/><origin xyz="0 0 0.5"/></joint>
  <joint name="j1" type="revolute"><parent link="arm_base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="flange" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
  <joint name="grip" type="prismatic"><parent link="tool"/><child link="jaw"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="5" velocity="0.1"/></joint>
</robot>
"""

SRDF_ONE_ARM = """<?xml version="1.0"?>
<robot name="torso">
  <group name="arm"><chain base_link="arm_base" tip_link="tool"/></group>
  <group name="hand"><joint name="grip"/></group>
  <end_effector name="hand" parent_link="tool" group="hand" parent_group="arm"/>
  <group_state name="home" group="arm"><joint name="j1" value="0"/><joint name="j2" value="0.5"/>
    <joint name="j3" value="-1"/></group_state>
</robot>
"""


@dataclass
class Robot:
    arms: tuple = ()
    base: str = "fixed"
    flippers: tuple = ()
    tracks: tuple = ()


def _files(tmp_path: Path, urdf: str = URDF_ONE_ARM, srdf: str = SRDF_ONE_ARM) -> tuple[Path, Path]:
    (tmp_path / "r.urdf").write_text(urdf)
    (tmp_path / "r.srdf").write_text(srdf)
    return tmp_path / "r.urdf", tmp_path / "r.srdf"


def test_a_one_arm_robot_on_a_fixed_base_reads_as_itself(tmp_path):
    d = RobotDescription.load(*_files(tmp_path), Robot())
    assert d.arm_names == ("arm",)    # [robot].arms empty: every group with a chain
    a = d.arm("arm")
    assert (a.joints, a.base_frame, a.tool_frame, a.gripper_joint) == (("j1", "j2", "j3"), "arm_base", "tool", "grip")
    assert d.presets == {"arm": {"home": (0.0, 0.5, -1.0)}}
    assert (d.base, d.flippers, d.tracks) == ("fixed", (), ())


@pytest.mark.parametrize(("srdf_edit", "robot", "message"), [
    (None, Robot(arms=("left",)), "names 'left', which is not an SRDF group"),
    (("tip_link=\"tool\"", "tip_link=\"nowhere\""), Robot(), "tip_link 'nowhere' is not a link of r.urdf"),
    (("base_link=\"arm_base\"", "base_link=\"jaw\""), Robot(), "jaw is not an ancestor of tool"),
    (("<joint name=\"grip\"/>", "<joint name=\"finger\"/>"), Robot(), "group hand must list one joint of r.urdf"),
    (("<joint name=\"j3\" value=\"-1\"/>", ""), Robot(), "group_state home of arm lacks j3"),
    (None, Robot(base="tracked"), "needs its two track joints"),
    (None, Robot(flippers=("front_flipper",)), "[robot].flippers: 'front_flipper' is not a joint of r.urdf"),
    (None, Robot(arms=("arm",) * 5), "5 arms"),
])
def test_an_inconsistent_description_is_named(tmp_path, srdf_edit, robot, message):
    srdf = SRDF_ONE_ARM if srdf_edit is None else SRDF_ONE_ARM.replace(*srdf_edit)
    with pytest.raises(DescriptionError) as e:
        RobotDescription.load(*_files(tmp_path, srdf=srdf), robot)
    assert message in str(e.value)


def test_the_robot_table_refuses_an_unknown_base_kind():
    with pytest.raises(ConfigError, match="robot.base"):
        load_config(overrides={"robot": {"base": "hovercraft"}})
    assert load_config().robot == RobotConfig()


def test_the_model_of_a_one_arm_torso_answers_for_its_arm(tmp_path):
    """``RobotModel`` takes its arms, joints, frames and link ownership from the description: the torso's one
    arm, no tracks to lock, its links found by the kinematic tree (not by a name prefix)."""
    import numpy as np

    from onboard.model.robot_model import ModelError, RobotModel

    srdf = SRDF_ONE_ARM.replace("</robot>", '  <disable_collisions link1="l1" link2="l2" reason="Adjacent"/>\n'
                                            '  <disable_collisions link1="l2" link2="l3" reason="Adjacent"/>\n'
                                            '  <disable_collisions link1="l3" link2="jaw" reason="Adjacent"/>\n'
                                            "</robot>")
    # the continuous joint is refused by name (it has two position values in Pinocchio), a revolute one is driven
    urdf_path, srdf_path = _files(tmp_path, srdf=srdf)
    with pytest.raises(ModelError, match=r"joint\(s\) j3 .* more than one position value"):
        RobotModel(urdf_path, srdf_path, description=RobotDescription.load(urdf_path, srdf_path, Robot()))
    urdf_path, srdf_path = _files(tmp_path, urdf=URDF_ONE_ARM.replace(
        '<joint name="j3" type="continuous">', '<joint name="j3" type="revolute">').replace(
        '<axis xyz="0 0 1"/></joint>\n  <joint name="flange"',
        '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>\n  <joint name="flange"'),
        srdf=srdf)
    d = RobotDescription.load(urdf_path, srdf_path, Robot())
    m = RobotModel(urdf_path, srdf_path, description=d)
    assert m.arms == ("arm",) and m.nq == 4 and m.joint_names == ("j1", "j2", "j3", "grip")
    assert m.arm_q_indices["arm"].tolist() == [0, 1, 2]
    assert {link for link in set(m.geom_link) if link != "ground"} == {"l1", "l2", "l3", "jaw"}
    assert all(m._link_arm[link] == "arm" for link in ("l1", "l2", "l3", "jaw"))
    q = np.array([0.0, 0.5, 0.0, 0.02])
    tool = m.tool_position_in_arm_base("arm", q)
    # j2 0.3 m above the arm base, the tool 0.4 m further along the link j2 tilts by 0.5 rad
    assert np.allclose(tool, [0.4 * np.sin(0.5), 0.0, 0.3 + 0.4 * np.cos(0.5)], atol=1e-9)
    g = m.min_distance(q, "arm", ground=True)    # the lowest: l1's capsule (0.15 + 0.04 m below the 0.5 m mount)
    assert g.body_arm == "l1" and g.body_other == "ground" and g.distance_m == pytest.approx(0.31, abs=1e-9)
    assert m.robot_pairs["arm"] == [] or all(m.pair_links[k][0] != m.pair_links[k][1] for k in m.robot_pairs["arm"])
    # presets from the SRDF's group_state (no presets file); one defined twice is refused
    from onboard.model.presets import Presets

    p = Presets(m, tmp_path / "no_presets.toml")
    assert p.names("arm") == ["home"] and np.allclose(p.get("arm", "home"), [0.0, 0.5, -1.0])
    (tmp_path / "presets.toml").write_text("[arm]\nhome = [0.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigError, match="home defined both in presets.toml and as SRDF group_state"):
        Presets(m, tmp_path / "presets.toml")


def test_the_teleop_drives_the_one_arm_of_a_torso(tmp_path):
    """The teleop takes its arms, flippers and grippers from the description: on the one-arm torso the
    'other arm' button keeps the one arm, a Cartesian push moves its three joints only, the flipper buttons
    (no flippers) move nothing and the gripper button moves its jaw."""
    import numpy as np

    from onboard.model.presets import Presets
    from onboard.model.robot_model import RobotModel
    from onboard.teleop.config import TeleopConfig
    from onboard.teleop.controller import TeleopController
    from onboard.teleop.operator_input import OperatorInput

    urdf = URDF_ONE_ARM.replace('<joint name="j3" type="continuous">', '<joint name="j3" type="revolute">').replace(
        '<axis xyz="0 0 1"/></joint>\n  <joint name="flange"',
        '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>\n  <joint name="flange"')
    urdf_path, srdf_path = _files(tmp_path, urdf=urdf)
    m = RobotModel(urdf_path, srdf_path, description=RobotDescription.load(urdf_path, srdf_path, Robot()))
    tel = TeleopController(m, Presets(m, tmp_path / "none.toml"), TeleopConfig(initial_arm="arm"), 0.005)
    q = np.array([0.0, 0.5, 0.3, 0.02])
    out = tel.step(OperatorInput(stamp_s=0.0, seq=1, pressed=frozenset({"select_other_arm"})), q)
    assert tel.arm == "arm" and tel.state.other_arm() == "arm"
    req = None
    for k in range(20):
        req = tel.step(OperatorInput(stamp_s=0.005 * k, seq=2 + k, x=1.0, held=frozenset(
            {"deadman", "flipper_front_up", "gripper_close"})), q)
    assert req.source == "cartesian" and req.arm == "arm"
    assert np.any(req.q_desired[:3] != q[:3]), "the push moved no arm joint"
    assert req.q_desired[3] > q[3] and sorted(req.group) == [0, 1, 2, 3]   # the jaw closes (its joint grows)
    assert out.source == "hold"
    with pytest.raises(ValueError, match="arm 'long_arm' is not one of arm"):
        TeleopController(m, Presets(m, tmp_path / "none.toml"), TeleopConfig(), 0.005)


def test_the_initial_arm_must_be_one_of_the_robot_table_arms():
    with pytest.raises(ConfigError, match=r"teleop.initial_arm = 'left' is not one of \[robot\].arms"):
        load_config(overrides={"teleop": {"initial_arm": "left"}})
