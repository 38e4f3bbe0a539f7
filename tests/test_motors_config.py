"""The [motors] section: defaults cover the robot, bad values are refused naming the key."""

from __future__ import annotations

import pytest

from onboard.config import ConfigError, load_section
from onboard.motors.config import MotorsConfig, default_joint_names


def test_defaults_list_all_18_joints_on_two_1_mbit_buses_with_unique_node_ids():
    """The defaults are the project robot's drive table (models/default.toml), in its order."""
    JOINT_NAMES = default_joint_names()
    cfg = load_section(MotorsConfig, None, "motors")
    assert set(cfg.nodes) == set(JOINT_NAMES) and len(JOINT_NAMES) == 18
    assert {n: b.bitrate for n, b in cfg.buses.items()} == {
        "arm_long": 1_000_000,
        "arm_short_base": 1_000_000,
    }
    assert {j for j, n in cfg.nodes.items() if n.bus == "arm_long"} == {
        j for j in JOINT_NAMES if j.startswith("long")
    }
    ids = [(n.bus, n.node_id) for n in cfg.nodes.values()]
    assert len(set(ids)) == len(ids)
    assert {j for j, n in cfg.nodes.items() if n.mode == "csv"} == {"left_track", "right_track"}
    assert cfg.cycle_hz == 200.0 and cfg.joint_names == JOINT_NAMES


def _nodes_with(joint: str, **over):
    base = {j: {"bus": n.bus, "node_id": n.node_id, "mode": n.mode} for j, n in MotorsConfig().nodes.items()}
    base[joint].update(over)
    return base


@pytest.mark.parametrize(
    "section, message",
    [
        (
            {"nodes": _nodes_with("long_arm_elbow", node_id=2)},
            "long_arm_elbow.node_id = 2: already used by long_arm_shoulder",
        ),
        ({"nodes": _nodes_with("long_arm_elbow", bus="can9")}, "long_arm_elbow.bus = 'can9': no such bus"),
        ({"nodes": _nodes_with("long_arm_elbow", node_id=127)}, "taken by motors.master_node_id"),
        ({"nodes": _nodes_with("long_arm_elbow", node_id=0)}, r"node_id = 0: must be in \[1, 127\]"),
        ({"nodes": _nodes_with("long_arm_elbow", mode="cst")}, "mode = 'cst': must be one of csp, csv"),
        # our robot's nodes plus one it does not have (another robot's nodes are checked against its URDF by
        # load_config: tests/test_model_public_robot.py)
        ({"nodes": {**_nodes_with("long_arm_elbow"), "tail_rotor": {"bus": "arm_long", "node_id": 19}}},
         "unknown joint"),
        ({"nodes": _nodes_with("left_track", heartbeat_timeout_s=0.01)}, "heartbeat_timeout_s must exceed"),
        (
            {"buses": {"arm_long": {"interface": "pcan"}}},
            "interface = 'pcan': must be one of virtual, socketcan",
        ),
        ({"cycle_hz": 5}, r"cycle_hz = 5.0: must be in \[10, 1000\]"),
        ({"bogus": 1}, "unknown key"),
    ],
)
def test_bad_configuration_is_refused_naming_the_key(section, message):
    with pytest.raises(ConfigError, match=message):
        load_section(MotorsConfig, section, "motors")


def test_channels_can_be_renamed_for_isolated_tests():
    cfg = MotorsConfig().with_channels("t1")
    assert {b.channel for b in cfg.buses.values()} == {"t1-arm_long", "t1-arm_short_base"}
