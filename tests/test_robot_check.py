"""``onboard robot check`` (issue 15 item 4): our description passes and is summarised with a picture; each
kind of broken description is named, with exit status 1."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from onboard.cli import main as onboard_main
from onboard.config import MODELS_DIR

URDF, SRDF, PRESETS = (MODELS_DIR / n for n in ("dualarm.urdf", "dualarm.srdf", "presets.toml"))


def _config(tmp_path: Path, urdf: Path = URDF, srdf: Path = SRDF, presets: Path = PRESETS, extra: str = "") -> Path:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'[model]\nurdf = "{urdf}"\nsrdf = "{srdf}"\npresets = "{presets}"\n{extra}')
    return cfg


def _run(capsys, cfg: Path, *more: str) -> tuple[int, str]:
    code = onboard_main(["robot", "check", "--config", str(cfg), *more])
    return code, capsys.readouterr().out


def test_our_description_passes_with_a_summary_and_a_picture(tmp_path, capsys):
    png = tmp_path / "check.png"
    code, out = _run(capsys, _config(tmp_path), "--png", str(png))
    assert code == 0 and out.rstrip().endswith("no problems"), out
    for text in ("long_arm: joints long_arm_turret", "short_arm: joints short_arm_yaw", "preset long_arm.folded",
                 "long_arm walls (in long_arm_base)", "drives: 18"):
        assert text in out
    assert png.stat().st_size > 20_000


def test_a_collision_element_the_parser_drops_is_named(tmp_path, capsys):
    text = URDF.read_text()
    # the short arm's forearm: its first collision shape becomes a <capsule>, which urdfdom rejects
    m = re.search(r'<link name="short_arm_forearm_link">.*?<collision>.*?<geometry>(.*?)</geometry>', text, re.S)
    assert m, "the URDF's short arm forearm has no collision geometry to break"
    broken = text[:m.start(1)] + '<capsule radius="0.04" length="0.3"/>' + text[m.end(1):]
    urdf = tmp_path / "capsule.urdf"
    urdf.write_text(broken)
    code, out = _run(capsys, _config(tmp_path, urdf=urdf))
    assert code == 1
    # named by the model itself (a link left without geometry does not load) or by the check (fewer elements)
    assert re.search(r"urdf: .*short_arm_forearm_link.* after loading.*<capsule>", out), out


def test_a_missing_arm_group_and_an_unknown_link_in_the_srdf_are_named(tmp_path, capsys):
    text = SRDF.read_text()
    text = re.sub(r'\s*<group name="short_arm">.*?</group>', "", text, flags=re.S)
    text = text.replace("</robot>", '  <disable_collisions link1="base_link" link2="no_such_link" reason="Never"/>\n'
                                    "</robot>")
    srdf = tmp_path / "broken.srdf"
    srdf.write_text(text)
    code, out = _run(capsys, _config(tmp_path, srdf=srdf))
    assert code == 1
    assert "srdf: [robot].arms names 'short_arm', which is not an SRDF group" in out, out
    assert "'no_such_link', not a link of" in out, out


def test_a_preset_in_collision_is_named(tmp_path, capsys):
    presets = tmp_path / "presets.toml"
    # the short arm's hand in the chassis
    presets.write_text(PRESETS.read_text().replace("folded = [-0.50, 0.66, 1.74, 0.89, 0.16, 0.11]",
                                                   "folded = [-0.50, 0.30, 2.60, 0.89, 0.16, 0.11]"))
    assert presets.read_text() != PRESETS.read_text()
    code, out = _run(capsys, _config(tmp_path, presets=presets))
    assert code == 1
    assert re.search(r"presets: short_arm\.folded: .* (mm apart, below d0|mm above the ground, below)", out), out


def test_an_unreachable_wall_box_is_named(tmp_path, capsys):
    extra = "[safety]\nlong_arm_wall_lower_m = [5.0, 5.0, 5.0]\nlong_arm_wall_upper_m = [6.0, 6.0, 6.0]\n"
    code, out = _run(capsys, _config(tmp_path, extra=extra))
    assert code == 1
    assert "walls: long_arm: no sampled configuration puts long_arm_tool inside its wall box" in out, out
    assert re.search(r"presets: long_arm\.folded: long_arm_tool \d+ mm outside the long_arm walls", out), out
    assert "short_arm" not in " ".join(line for line in out.splitlines() if line.startswith("  - walls")), out


@pytest.mark.parametrize("node", ["spare_joint"])
def test_a_drive_for_a_joint_the_model_does_not_have_is_named(tmp_path, capsys, node):
    extra = (f'[motors.nodes]\n{node} = {{ bus = "arm_long", node_id = 12, drive = "gs402", mode = "csp", '
             'gear_ratio = 50.0, encoder_counts = 131072, direction = 1, zero_offset_counts = 0 }\n')
    code, out = _run(capsys, _config(tmp_path, extra=extra))
    assert code == 1
    # the configuration itself refuses it (the joint list of [motors.nodes] is checked on loading)
    assert f"configuration: motors.nodes: unknown joint(s) {node}" in out, out
