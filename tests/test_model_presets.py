"""Every preset is within limits and collision-free with the 0.05 m margin, in every combination.

On each robot the suite runs on (``robot``: ours, Baxter as published, the four-arm robot; issue 15), its arms,
presets and gripper joints read from its own description; the checks of our preset names and of where ours
reach are kept beside the generic ones."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from onboard.config import ConfigError
from onboard.model import ARMS, Presets, UnknownPresetError
from onboard.model.presets import DIALECT_PRESETS
from onboard.model.robot_model import URDF_PATH
from tests.robots import preset_combinations

THRESHOLD_M = 0.05
GROUND_MARGIN_M = 0.04


def _ours(m) -> bool:
    return m.urdf_path == URDF_PATH


def test_each_arm_has_at_least_the_dialects_two_presets_and_starts_in_one(robot):
    """Every arm has two presets or more (the dialect's preset numbers 0 and 1), in the files' order, and starts
    in its "folded" preset or else its first (ours: folded and extended)."""
    m, presets = robot
    assert set(presets.by_arm) == set(m.arms)
    for arm in m.arms:
        own = presets.in_order(arm)
        assert len(own) >= len(DIALECT_PRESETS) and sorted(own) == presets.names(arm), arm
        assert presets.start(arm) == ("folded" if "folded" in own else own[0])
        if _ours(m):
            assert {"folded", "extended"} <= set(presets.names(arm))
    if _ours(m):
        assert m.arms == ARMS


@pytest.mark.parametrize("gripper", ["open", "half", "closed"])
def test_every_preset_combination_is_within_limits_and_clear_by_the_margin(robot, gripper):
    """Every combination of the arms' presets, each gripper open, half closed or closed over its joint's range
    (a mimic finger where its lead puts it)."""
    m, presets = robot
    grippers = [m.q_index(j) for j in m.gripper_joints.values()]
    assert len(grippers) == sum(a.gripper_joint is not None for a in m.description.arms)
    combos = preset_combinations(m, presets)
    assert len(combos) == int(np.prod([len(presets.names(a)) for a in m.arms]))
    for q in combos:
        for k in grippers:
            q[k] = {"open": m.lower[k], "half": 0.5 * (m.lower[k] + m.upper[k]), "closed": m.upper[k]}[gripper]
        q = m.apply_mimic(q)
        where = {
            a: next(n for n in presets.names(a) if np.array_equal(presets.get(a, n), q[m.arm_q_indices[a]]))
            for a in m.arms
        }
        assert m.within_limits(q), where
        for arm in m.arms:
            r = m.min_distance(q, arm)
            assert r.distance_m >= THRESHOLD_M, f"{where}: {r.pair} at {r.distance_m:.3f} m"
            g = m.min_distance(q, arm, ground=True)
            assert g.distance_m >= GROUND_MARGIN_M, f"{where}: {g.pair} at {g.distance_m:.3f}"


def test_extended_long_arm_reaches_down_in_front(model, presets):
    """Ours only: where our "extended" preset puts the long arm's tool (paper 4.4)."""
    q = presets.configuration("extended", "extended")
    tool = model.frame_position("long_arm_tool", q)
    assert tool[0] > 1.0 and tool[2] < 0.15


def test_unknown_preset_is_a_named_error(robot):
    """The arm and every preset it has, by name (sorted)."""
    m, presets = robot
    for arm in m.arms:
        with pytest.raises(UnknownPresetError) as e:
            presets.get(arm, "nope")
        assert e.value.args == (f"no preset 'nope' for {arm}; known: {', '.join(sorted(presets.by_arm[arm]))}",)
    with pytest.raises(UnknownPresetError) as e:
        presets.get("no_such_arm", "nope")
    assert e.value.args == ("no preset 'nope' for no_such_arm; known: ",)
    if _ours(m):
        with pytest.raises(UnknownPresetError, match="no preset 'nope' for long_arm; known: extended, folded"):
            presets.get("long_arm", "nope")


def _presets_file(m, tmp_path, arm: str, joint: int, value: float):
    """A presets file with a preset "ok" for every arm, each joint mid-range, and ``arm``'s "bad": the same
    but ``joint`` (its index in the arm's joints) at ``value``."""
    lines = []
    for a in m.arms:
        idx = m.arm_q_indices[a]
        v = [float(x) for x in 0.5 * (m.lower[idx] + m.upper[idx])]
        lines.append(f"[{a}]\nok = [{', '.join(map(repr, v))}]")
        if a == arm:
            v[joint] = value
            lines.append(f"bad = [{', '.join(map(repr, v))}]")
    path = tmp_path / "presets.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("side", ["above", "below"])
def test_a_preset_outside_the_limits_is_refused_at_load(robot, tmp_path, side):
    """Each arm's middle joint one radian (or metre) and a bit beyond its URDF limit, the others mid-range: the
    load names the file, the arm, the preset, the joint and its value (ours: the hand-written case too)."""
    m, _ = robot
    for arm in m.arms:
        idx = m.arm_q_indices[arm]
        k = len(idx) // 2
        joint = m.description.arm(arm).joints[k]
        value = float(np.ceil(m.upper[idx[k]]) + 1.0) if side == "above" else float(np.floor(m.lower[idx[k]]) - 1.0)
        path = _presets_file(m, tmp_path, arm, k, value)
        with pytest.raises(ConfigError, match=f"^presets.toml: {arm}.bad: {joint} = {value} outside "):
            Presets(m, path)
        # the same values with the joint back inside its limits load
        inside = _presets_file(m, tmp_path, arm, k, float(0.5 * (m.lower[idx[k]] + m.upper[idx[k]])))
        assert np.allclose(Presets(m, inside).get(arm, "bad")[k], 0.5 * (m.lower[idx[k]] + m.upper[idx[k]]))
    if _ours(m):
        bad = tmp_path / "presets.toml"
        bad.write_text("[long_arm]\nfolded = [0, 0, 9.0, 0, 0, 0]\n[short_arm]\nfolded = [0, 0, 0, 0, 0, 0]\n")
        with pytest.raises(ConfigError, match="long_arm.folded: long_arm_elbow = 9.0 outside"):
            Presets(m, bad)


def test_a_dialect_button_selects_each_arms_preset_of_that_number(robot):
    """``Presets.for_button`` on each robot: a button named for the dialect's presets (0 folded, 1 extended)
    selects that name where the arm has it, else the arm's preset of the same number in its files' order."""
    m, presets = robot
    for arm in m.arms:
        own = presets.in_order(arm)
        for number, name in enumerate(DIALECT_PRESETS):
            assert presets.for_button(arm, name) == (name if name in own else own[number]), (arm, name)
        for name in own:
            assert presets.for_button(arm, name) == name
        assert presets.for_button(arm, "nope") is None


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


def _mimic(m) -> dict[int, tuple[int, float, float]]:
    """follower -> (lead, multiplier, offset), q indices, of each URDF ``<mimic>`` joint (read here)."""
    out = {}
    for j in ET.parse(m.urdf_path).getroot().findall("joint"):
        mim = j.find("mimic")
        if mim is not None and j.get("name") in m.joint_names:
            out[m.q_index(j.get("name"))] = (
                m.q_index(mim.get("joint")),
                float(mim.get("multiplier", 1.0)),
                float(mim.get("offset", 0.0)),
            )
    return out


def test_the_preset_combinations_cover_every_arm_in_every_preset(robot):
    """``full_configuration`` puts each arm named in its preset and only there; the other joints stay at
    ``base``; the grippers open (their ``[gripper] open`` within the joint's limits)."""
    m, presets = robot
    rng = np.random.default_rng(11)
    base = m.random_q(rng)
    for names in itertools.product(*(presets.names(a) for a in m.arms)):
        q = presets.full_configuration(dict(zip(m.arms, names, strict=True)), base=base)
        arm_idx = set()
        for a, n in zip(m.arms, names, strict=True):
            assert np.array_equal(q[m.arm_q_indices[a]], presets.get(a, n))
            arm_idx |= set(m.arm_q_indices[a].tolist())
        for j in m.gripper_joints.values():
            k = m.q_index(j)
            assert q[k] == presets.gripper_open(k) and m.lower[k] <= q[k] <= m.upper[k]
            arm_idx.add(k)
        followers = _mimic(m)
        for k in set(range(m.nq)) - arm_idx - set(followers):
            assert q[k] == base[k], m.joint_names[k]
        for k, (lead, mult, off) in followers.items():  # a second finger where its lead puts it
            assert q[k] == pytest.approx(min(max(mult * q[lead] + off, m.lower[k]), m.upper[k]), abs=1e-12)
