"""Every preset is within limits and collision-free with the 0.05 m margin, in every combination."""

from __future__ import annotations

import itertools

import pytest

from onboard.config import ConfigError
from onboard.model import ARMS, Presets, UnknownPresetError

THRESHOLD_M = 0.05
GROUND_MARGIN_M = 0.04


def test_each_arm_has_folded_and_extended(presets):
    for arm in ARMS:
        assert {"folded", "extended"} <= set(presets.names(arm))


@pytest.mark.parametrize("gripper", ["open", "half", "closed"])
def test_every_preset_combination_is_within_limits_and_clear_by_the_margin(model, presets, gripper):
    for long_name, short_name in itertools.product(presets.names("long_arm"), presets.names("short_arm")):
        q = presets.configuration(long_name, short_name)
        for j in ("long_arm_gripper", "short_arm_gripper"):
            k = model.q_index(j)
            q[k] = {"open": 0.0, "half": 0.5 * model.upper[k], "closed": model.upper[k]}[gripper]
        assert model.within_limits(q), (long_name, short_name)
        for arm in ARMS:
            r = model.min_distance(q, arm)
            assert r.distance_m >= THRESHOLD_M, f"{long_name}/{short_name}: {r.pair} at {r.distance_m:.3f} m"
            g = model.min_distance(q, arm, ground=True)
            assert g.distance_m >= GROUND_MARGIN_M, f"{long_name}/{short_name}: {g.pair} at {g.distance_m:.3f}"


def test_extended_long_arm_reaches_down_in_front(model, presets):
    q = presets.configuration("extended", "extended")
    tool = model.frame_position("long_arm_tool", q)
    assert tool[0] > 1.0 and tool[2] < 0.15


def test_unknown_preset_is_a_named_error(presets):
    with pytest.raises(UnknownPresetError, match="no preset 'nope' for long_arm; known: extended, folded"):
        presets.get("long_arm", "nope")


def test_a_preset_outside_the_limits_is_refused_at_load(model, tmp_path):
    bad = tmp_path / "presets.toml"
    bad.write_text("[long_arm]\nfolded = [0, 0, 9.0, 0, 0, 0]\n[short_arm]\nfolded = [0, 0, 0, 0, 0, 0]\n")
    with pytest.raises(ConfigError, match="long_arm.folded: long_arm_elbow = 9.0 outside"):
        Presets(model, bad)


def test_a_button_named_for_our_presets_selects_the_same_number_on_another_robot(presets):
    """``Presets.for_button``: the one answer of the teleop's joint-mode buttons and the planned switch's
    buttons: ours by name; Baxter's arms their first and second presets; an arm with fewer presets none (the
    button does nothing: it used to take the arm's last preset in joint mode and the name itself elsewhere)."""
    from onboard.config import REPO_ROOT
    from onboard.model.robot_model import RobotModel
    from onboard.service.config import load_config

    assert presets.for_button("long_arm", "extended") == "extended"
    cfg = load_config(REPO_ROOT / "models/baxter/robot.toml")
    baxter = Presets(RobotModel.from_config(cfg), cfg.model.path(cfg.model.presets))
    assert [baxter.for_button("right_arm", n) for n in ("folded", "extended")] == ["untucked", "neutral"]
    assert baxter.for_button("left_arm", "level") == "level" and baxter.for_button("left_arm", "nope") is None
    baxter.by_arm["left_arm"] = {"untucked": baxter.by_arm["left_arm"]["untucked"]}
    assert baxter.for_button("left_arm", "extended") is None
