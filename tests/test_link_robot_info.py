"""The vehicle says what robot it is (issue 15): DUALARM_ROBOT_INFO names its arms, its joint list and each arm's
presets; DUALARM_JOINT_STATE pages a joint list longer than its 18 slots; the commands that take a joint, an
arm or a preset number are checked against the vehicle's lists; the ground station's HUD state and its
actions take the names from those messages. Over UDP loopback against the real endpoint, with Baxter's lists
(19 joints, two arms of three presets) and ours."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import wait_for  # noqa: E402

from groundstation.actions import AnyName, UnknownActionError, action_command  # noqa: E402
from groundstation.hud_state import HudState  # noqa: E402
from onboard.link import endpoint as ep_mod  # noqa: E402
from onboard.link.modes import ARM_ALL, CMD_HOME, CMD_PRESET_SWITCH  # noqa: E402
from onboard.link.telemetry import (  # noqa: E402
    ITEM_ARM,
    ITEM_JOINT,
    ITEM_PRESET,
    JOINT_NAMES,
    NO_ARM,
    RobotInfo,
    TelemetrySnapshot,
)

ARMS = ("left_arm", "right_arm")
LEFT = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2", "l_gripper_l_finger_joint")
RIGHT = tuple(j.replace("left_", "right_").replace("l_gripper_l", "r_gripper_l") for j in LEFT)
JOINTS = (*LEFT, *RIGHT, "head_pan", "l_gripper_r_finger_joint", "r_gripper_r_finger_joint")
BAXTER = RobotInfo(ARMS, JOINTS, (0,) * 8 + (1,) * 8 + (NO_ARM, 0, 1),
                   (("untucked", "neutral", "level"), ("untucked", "neutral", "level")))


def _hud_from(gcs, n: int, mtype: str = "DUALARM_ROBOT_INFO") -> HudState:
    hud = HudState()
    for _ in range(n):
        hud.update(gcs.wait(mtype), 0.0)
    return hud


def test_robot_info_is_streamed_item_by_item_and_names_every_arm_joint_and_preset(ep, gcs):
    ep.set_robot_info(BAXTER)
    ep.send_telemetry(TelemetrySnapshot(joint_names=JOINTS))
    n = len(BAXTER.items())
    assert n == 2 + 19 + 6
    seen = [gcs.wait("DUALARM_ROBOT_INFO", timeout_s=10.0) for _ in range(n)]   # 15 Hz: one item each
    kinds = {(m.item, m.arm, m.index): m.name for m in seen}
    assert len(kinds) == n, "an item came twice before every item came once"
    assert [kinds[(ITEM_ARM, NO_ARM, i)] for i in range(2)] == list(ARMS)
    assert [kinds[(ITEM_JOINT, BAXTER.joint_arms[i], i)] for i in range(19)] == list(JOINTS)
    assert [kinds[(ITEM_PRESET, 1, i)] for i in range(3)] == ["untucked", "neutral", "level"]
    hud = HudState()
    for m in seen:
        hud.update(m, 0.0)
    assert hud.arm_names == ARMS and hud.joint_names == JOINTS
    assert hud.preset_names(1) == ("untucked", "neutral", "level")


def test_robot_info_comes_all_at_once_on_request_and_a_vehicle_without_it_says_unsupported(ep, gcs):
    d = gcs.d
    gcs.command(512, d.MAVLINK_MSG_ID_DUALARM_ROBOT_INFO)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 512).result == ep_mod.UNSUPPORTED
    ep.set_robot_info(BAXTER)
    gcs.backlog.clear()
    gcs.command(512, d.MAVLINK_MSG_ID_DUALARM_ROBOT_INFO)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 512).result == ep_mod.ACCEPTED
    hud = _hud_from(gcs, len(BAXTER.items()))
    assert hud.joint_names == JOINTS and hud.arm_names == ARMS


def test_a_joint_list_longer_than_18_slots_is_paged_and_the_hud_reads_every_joint(ep, gcs):
    ep.set_robot_info(BAXTER)
    values = {j: k / 8 for k, j in enumerate(JOINTS)}   # exact in float32
    ep.send_telemetry(TelemetrySnapshot(joint_names=JOINTS, joint_positions=values,
                                        unreferenced_joints=frozenset({"head_pan", "right_w2"})))
    pages = {}
    wait_for(lambda: [pages.setdefault(m.first_index, m) for m in [gcs.wait("DUALARM_JOINT_STATE")]]
             and len(pages) == 2, timeout_s=5.0)
    assert {(p.first_index, p.joint_count) for p in pages.values()} == {(0, 19), (18, 19)}
    assert pages[18].position[0] == values["r_gripper_r_finger_joint"]
    assert all(math.isnan(v) for v in pages[18].position[1:])
    hud = HudState()
    for m in [gcs.wait("DUALARM_ROBOT_INFO", timeout_s=10.0) for _ in range(len(BAXTER.items()))]:
        hud.update(m, 0.0)
    for first in (0, 18):
        hud.update(pages[first], 0.0)
    assert hud.joints == values
    hud.update(gcs.wait("DUALARM_SYSTEM_STATUS"), 0.0)
    assert set(hud.unreferenced) == {"head_pan", "right_w2"}


def test_our_robot_keeps_its_18_slots_in_one_message(ep, gcs):
    ep.send_telemetry(TelemetrySnapshot(joint_positions={"front_flipper": 0.25}))
    m = gcs.wait("DUALARM_JOINT_STATE")
    assert (m.first_index, m.joint_count) == (0, 18)
    hud = HudState()
    hud.update(m, 0.0)
    assert hud.joint_names == JOINT_NAMES and hud.joints["front_flipper"] == 0.25


def test_home_and_preset_numbers_are_checked_against_the_vehicles_lists(ep, gcs):
    ep.set_robot_info(BAXTER)
    gcs.command(CMD_HOME, 18)                      # Baxter's 19th joint: slot 18 exists here, not on ours
    gcs.command(CMD_PRESET_SWITCH, ARM_ALL, 2)     # every arm to its third preset
    gcs.command(CMD_PRESET_SWITCH, 1, 2)
    cmds = []
    wait_for(lambda: cmds.extend(ep.take_commands()) or len(cmds) >= 3)
    assert [(c.kind, c.joint, c.arm, c.preset) for c in cmds] == [
        ("home", "r_gripper_r_finger_joint", None, None), ("preset", None, ARM_ALL, 2), ("preset", None, 1, 2)]
    for bad in ((CMD_HOME, 19), (CMD_PRESET_SWITCH, 4, 0)):
        gcs.command(*bad)
        assert gcs.wait("COMMAND_ACK", pred=lambda m, c=bad[0]: m.command == c).result == ep_mod.DENIED, bad
    assert ep.take_commands() == []


def test_the_ground_stations_actions_take_the_vehicles_names():
    hud = HudState()
    for item in BAXTER.items():
        kind, index, count, arm, name = item
        hud.update(_Info(kind, index, count, arm, name), 0.0)
    assert action_command("home head_pan", hud)[2] == (16.0,)
    assert action_command("preset right_arm level", hud)[1:] == (CMD_PRESET_SWITCH, (1.0, 2.0))
    assert action_command("preset all neutral", hud)[2] == (float(ARM_ALL), 1.0)
    assert action_command("preset both untucked", hud)[0] == "preset both 0"
    try:
        action_command("home long_arm_turret", hud)
    except UnknownActionError as e:
        assert "head_pan" in str(e)
    else:
        raise AssertionError("our joint's name was taken for Baxter")
    # before the vehicle has named itself (or from one that never does): the project robot's names
    assert action_command("home front_flipper", HudState())[2] == (14.0,)
    assert action_command("preset long extended", None)[2] == (0.0, 1.0)
    # a script is checked before any vehicle is heard: every name passes, the lookup waits for the vehicle
    assert action_command("home left_w2", AnyName())[1] == CMD_HOME


class _Info:
    """A DUALARM_ROBOT_INFO as HudState reads it (source system 1)."""

    def __init__(self, item: int, index: int, count: int, arm: int, name: str) -> None:
        self.item, self.index, self.count, self.arm, self.name = item, index, count, arm, name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return 1

    def get_seq(self) -> int:
        return 0

    def get_type(self) -> str:
        return "DUALARM_ROBOT_INFO"


def test_the_ground_station_sets_a_parameter_by_name_and_records_what_the_vehicle_took(ep):
    """A script's ``param NAME VALUE`` (e.g. another robot's WALL_<n>_* wall parameters) is a PARAM_SET; the
    vehicle's echo is what it took: the value, or the old one when it refused."""
    import time

    from groundstation.actions import param_action
    from groundstation.gcs_link import GcsLink

    ep.params.register("SC_THRESH", 0.05, minimum=0.01, maximum=0.5)
    link = GcsLink(url=f"udpout:127.0.0.1:{ep.local_address[1]}", record=True)
    try:
        link.send_heartbeat()
        assert link.command("param SC_THRESH 0.25") is None
        link.command({"name": "param", "id": "SC_THRESH", "value": 0.9})   # out of range: refused

        def echoes():
            link.poll()
            return [m["fields"]["param_value"] for m in link.messages
                    if m["type"] == "PARAM_VALUE" and m["fields"]["param_id"] == "SC_THRESH"]
        deadline = time.monotonic() + 3.0
        while len(echoes()) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert [round(v, 6) for v in echoes()[:2]] == [0.25, 0.25] and ep.params.get("SC_THRESH") == 0.25
    finally:
        link.close()
    for bad in ("param SC_THRESH", "param SC_THRESH nan", {"name": "param", "id": "X" * 17, "value": 1.0}):
        try:
            param_action(bad)
        except UnknownActionError:
            continue
        raise AssertionError(f"{bad!r} was taken")
    assert param_action("arm") is None


def test_a_third_and_fourth_arm_are_reported_in_the_extension_fields(ep, gcs, tmp_path):
    """Four arms (1-4 are supported): the first two in the messages' original fields, the third and fourth
    in their MAVLink 2 extensions; the HUD state holds all four (a two-arm vehicle's extensions stay NaN)."""
    from onboard.link.telemetry import ArmTelemetry

    arms = ("a", "b", "c", "d")
    ep.set_robot_info(RobotInfo(arms, ("j0", "j1", "j2", "j3"), (0, 1, 2, 3), (("p",),) * 4))
    ep.send_telemetry(TelemetrySnapshot(
        joint_names=("j0", "j1", "j2", "j3"), long_tool_m=(0.0, 0.0, 0.5), short_tool_m=(1.0, 0.0, 0.5),
        min_distance_m=(0.25, 0.5), selected_arm=3,
        more_arms=(ArmTelemetry((2.0, 0.0, 0.5), frozenset({"x_max"}), 0.125, 1),
                   ArmTelemetry((3.0, 0.0, 0.5), frozenset({"z_min", "z_max"}), 0.75, 0))))
    gcs.command(512, gcs.d.MAVLINK_MSG_ID_DUALARM_ROBOT_INFO)
    hud = _hud_from(gcs, 4 + 4 + 4)
    assert hud.arm_names == arms
    tool, safety = gcs.wait("DUALARM_TOOL_STATE"), gcs.wait("DUALARM_SAFETY_STATUS")
    hud.update(tool, 0.0)
    hud.update(safety, 0.0)
    assert tool.selected_arm == 3 and [t[0] for t in hud.tools_m] == [0.0, 1.0, 2.0, 3.0]
    assert hud.min_distance_all_m == (0.25, 0.5, 0.125, 0.75)
    assert hud.walls_all[2:] == (2, 16 | 32) and tuple(safety.collision_state34) == (1, 0)
    assert hud.collision_state_all == (0, 0, 1, 0)
    assert hud.wall_names(2) == ["x_max"] and hud.wall_names(3) == ["z_min", "z_max"]
    # the HUD draws all four: per arm a row of its walls (lit: touching) and its distance
    import pygame

    from groundstation.hud import AMBER, render_png

    img = pygame.image.load(str(render_png(hud, tmp_path / "hud_four_arms.png", now_s=0.0)))
    lit = {(arm, w) for arm in range(4) for w in range(6)
           if img.get_at((740 + 56 * w + 2, 80 + 24 + 66 * arm + 18 + 2))[:3] == AMBER}
    assert lit == {(2, 1), (3, 4), (3, 5)}, lit
    ep.set_robot_info(BAXTER)
    ep.send_telemetry(TelemetrySnapshot(joint_names=JOINTS))
    gcs.wait("DUALARM_TOOL_STATE", pred=lambda m: all(math.isnan(v) for v in m.tool3_m))   # two arms: NaN
