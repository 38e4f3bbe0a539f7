"""``onboard robot check`` (issue 15 item 4), on each robot the suite runs on (``robot``: ours, Baxter as
published, the four-arm robot): its description passes and is summarised with a picture; each kind of broken
description is named, with exit status 1. Each broken description is a modified copy of that robot's own files
(its configuration, URDF, SRDF, presets) written into the test's folder, the modification found on the robot's
own model (a preset in collision by a seeded search, a wall face between one preset's tool and the others', a
wall box beyond the arm's reach, a link of the arm to break)."""

from __future__ import annotations

import itertools
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from onboard.cli import main as onboard_main
from onboard.config import DEFAULT_CONFIG_PATH, MODELS_DIR, read_toml
from onboard.model.description import RobotDescription
from onboard.safety.config import OWN_ARMS
from onboard.safety.walls import Walls
from onboard.service.config import load_config
from tests.robots import ROBOTS, load_robot, robot_fixtures, robot_safety

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

PRIMITIVES = ("box", "cylinder", "sphere")


def _source(model) -> Path:
    """The robot's configuration file: ours is ``models/default.toml``, another robot's ``models/<name>/robot.toml``."""
    name = next(n for n in ROBOTS if load_robot(n)[0] is model)
    return DEFAULT_CONFIG_PATH if name == "dualarm" else MODELS_DIR / name / "robot.toml"


def _files(model) -> tuple[Path, Path, Path]:
    """The robot's URDF, SRDF and presets file, as its configuration names them."""
    cfg = load_config(_source(model))
    return tuple(cfg.model.path(getattr(cfg.model, k)) for k in ("urdf", "srdf", "presets"))


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML for {v!r}")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml(data: dict, prefix: tuple[str, ...] = ()) -> list[str]:
    """``data`` as TOML lines: scalars and arrays under their table's header, every sub-table its own header."""
    lines = [f"[{'.'.join(_toml_key(k) for k in prefix)}]"] if prefix else []
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", *_toml(v, (*prefix, k))]
    return lines


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _config(model, tmp_path: Path, urdf: Path | None = None, srdf: Path | None = None,
            presets: Path | None = None, changes: dict | None = None, drop_drive: str | None = None) -> Path:
    """A copy of the robot's configuration in ``tmp_path``: its own file's keys, its description's paths made
    absolute (or these replacements), ``changes`` merged in, ``drop_drive``'s [motors.nodes] entry removed."""
    data = read_toml(_source(model))
    own = dict(zip(("urdf", "srdf", "presets"), _files(model), strict=True))
    for key, path in (("urdf", urdf), ("srdf", srdf), ("presets", presets)):
        data.setdefault("model", {})[key] = str(path or own[key])
    data = _merge(data, changes or {})
    if drop_drive is not None:
        del data["motors"]["nodes"][drop_drive]
    cfg = tmp_path / "robot.toml"
    cfg.write_text("\n".join(_toml(data)) + "\n")
    return cfg


def _run(capsys, cfg: Path, *more: str) -> tuple[int, str]:
    code = onboard_main(["robot", "check", "--config", str(cfg), *more])
    return code, capsys.readouterr().out


def _problems(out: str) -> list[str]:
    return [line[4:] for line in out.splitlines() if line.startswith("  - ")]


def _wall_changes(arm: str, lower, upper) -> dict:
    """The configuration keys of ``arm``'s wall box: ours are ``<arm>_wall_*_m`` (MAVLink parameters), another
    robot's ``[safety.arm_walls.<arm>]``."""
    lower, upper = [float(x) for x in lower], [float(x) for x in upper]
    if arm in OWN_ARMS:
        return {"safety": {f"{arm}_wall_lower_m": lower, f"{arm}_wall_upper_m": upper}}
    return {"safety": {"arm_walls": {arm: {"lower_m": lower, "upper_m": upper}}}}


def _with_preset(model, presets, tmp_path: Path, arm: str, name: str, values: np.ndarray) -> dict:
    """Copies of the robot's files with ``arm``'s preset ``name`` set to ``values``: in its presets file if it
    is defined there (ours), else in the SRDF's ``<group_state>`` (Baxter, the four-arm robot). The
    :func:`_config` arguments naming them."""
    _, srdf, presets_path = _files(model)
    data = read_toml(presets_path) if presets_path.exists() else {}
    values = [float(v) for v in values]
    if name in data.get(arm, {}):
        data[arm][name] = values
        out = tmp_path / "presets.toml"
        out.write_text("\n".join(_toml(data)) + "\n")
        assert read_toml(out)[arm][name] == values
        return {"presets": out}
    text = srdf.read_text()
    m = re.search(rf'<group_state name="{name}" group="{arm}"\s*>(.*?)</group_state>', text, re.S)
    assert m, f"no group_state {name} of {arm} in {srdf}"
    block = m.group(1)
    for joint, v in zip(model.description.arm(arm).joints, values, strict=True):
        block, n = re.subn(rf'(<joint name="{joint}" value=")[^"]*(")', rf"\g<1>{v!r}\g<2>", block)
        assert n == 1, f"group_state {name} of {arm}: joint {joint}"
    out = tmp_path / srdf.name
    out.write_text(text[:m.start(1)] + block + text[m.end(1):])
    urdf = _files(model)[0]
    written = RobotDescription.load(urdf, out, load_config(_source(model)).robot).presets[arm][name]
    assert list(written) == values
    return {"srdf": out}


def _arm_links(model, urdf_text: str, arm: str, has: str) -> list[str]:
    """``arm``'s links (the subtree its first joint moves) in URDF order whose first ``<collision>`` is a
    primitive (``has`` "primitive"), or that have both a ``<visual>`` and a ``<collision>`` (``has`` "both")."""
    out = []
    for link in ET.fromstring(urdf_text).findall("link"):
        if model.arm_of_link(link.get("name")) != arm or link.find("collision") is None:
            continue
        geometry = link.find("collision").find("geometry")
        if has == "primitive" and any(geometry.find(k) is not None for k in PRIMITIVES):
            out.append(link.get("name"))
        elif has == "both" and link.find("visual") is not None:
            out.append(link.get("name"))
    return out


def test_each_robots_description_passes_with_a_summary_and_a_picture(model, presets, tmp_path, capsys):
    """The unmodified copy (what every test below breaks) passes: every arm's joints and frames, every preset,
    every wall box and the drives are in the summary, and the picture is drawn."""
    png = tmp_path / "check.png"
    cfg = _config(model, tmp_path)
    code, out = _run(capsys, cfg, "--png", str(png))
    assert code == 0 and out.rstrip().endswith("no problems"), out
    for a in model.description.arms:
        assert f"{a.name}: joints {', '.join(a.joints)}; base frame {a.base_frame}, tool frame {a.tool_frame}" in out
        assert f"{a.name} walls (in {a.base_frame})" in out
        for n in presets.names(a.name):
            assert f"preset {a.name}.{n}: closest" in out
    motors = load_config(cfg).motors
    assert f"drives: {len(motors.nodes)} on buses {', '.join(sorted(motors.buses))}" in out
    assert png.stat().st_size > 20_000


def test_our_description_is_summarised_with_our_names(capsys):
    """Ours only: the summary of the default configuration (no file) names our arms' first joints and drives."""
    code, out = onboard_main(["robot", "check"]), capsys.readouterr().out
    assert code == 0, out
    for text in ("long_arm: joints long_arm_turret", "short_arm: joints short_arm_yaw", "preset long_arm.folded",
                 "long_arm walls (in long_arm_base)", "drives: 18"):
        assert text in out


def test_a_collision_element_the_parser_drops_is_named(model, tmp_path, capsys):
    """The last arm's last link with a primitive collision shape gets a ``<capsule>`` instead, which urdfdom
    rejects: the link is named (by the model, which refuses a dropped shape, or by the check's count)."""
    urdf, _, _ = _files(model)
    text = urdf.read_text()
    arm = model.arms[-1]
    link = _arm_links(model, text, arm, "primitive")[-1]
    m = re.search(rf'<link name="{link}"\s*>.*?<collision[^>]*>.*?<geometry\s*>(.*?)</geometry>', text, re.S)
    assert m and "</link>" not in text[m.start():m.start(1)], f"{link}: no collision geometry to break"
    broken = tmp_path / urdf.name
    broken.write_text(text[:m.start(1)] + '<capsule radius="0.04" length="0.3"/>' + text[m.end(1):])
    code, out = _run(capsys, _config(model, tmp_path, urdf=broken))
    assert code == 1
    assert re.search(rf"urdf: .*\b{link}\b.* after loading.*<capsule>", out), out


def test_an_arm_link_left_without_collision_geometry_is_named(model, tmp_path, capsys):
    """The last arm's first link drawn and collided loses its ``<collision>`` elements: the check names it
    among the links that move with that arm, drawn but not collided (a warning: published descriptions have such
    links, e.g. Baxter's hand sensors, which must lie inside a link that collides), and no other arm's."""
    urdf, _, _ = _files(model)
    text = urdf.read_text()
    arm = model.arms[-1]
    link = _arm_links(model, text, arm, "both")[0]
    m = re.search(rf'<link name="{link}"\s*>(.*?)</link>', text, re.S)
    assert m
    body, n = re.subn(r"\s*<collision\b.*?</collision>", "", m.group(1), flags=re.S)
    assert n >= 1 and "<visual" in body
    broken = tmp_path / urdf.name
    broken.write_text(text[:m.start(1)] + body + text[m.end(1):])
    _, out = _run(capsys, _config(model, tmp_path, urdf=broken))
    warned = {w.group(2): w.group(1).split(", ") for w in
              re.finditer(r"^  warning: (.*) move with (\S+), drawn but not collided", out, re.M)}
    assert link in warned.get(arm, []), out
    assert all(link not in links for a, links in warned.items() if a != arm), warned


def test_a_missing_arm_group_and_an_unknown_link_in_the_srdf_are_named(model, tmp_path, capsys):
    _, srdf, _ = _files(model)
    arm = model.arms[-1]
    text, n = re.subn(rf'\s*<group name="{arm}"\s*>.*?</group>', "", srdf.read_text(), flags=re.S)
    assert n == 1
    base = model.description.arm(model.arms[0]).base_frame
    text = text.replace("</robot>", f'  <disable_collisions link1="{base}" link2="no_such_link" reason="Never"/>\n'
                                    "</robot>")
    broken = tmp_path / "broken.srdf"
    broken.write_text(text)
    code, out = _run(capsys, _config(model, tmp_path, srdf=broken))
    assert code == 1
    assert f"  - srdf: broken.srdf: [robot].arms names '{arm}', which is not an SRDF group" in out, out
    assert "'no_such_link', not a link of" in out, out


def _search_collision(model, presets, arm: str, d0: float) -> tuple[np.ndarray, float]:
    """Seeded: ``arm``'s joints, within its limits by more than the gate's margin, with every other arm in its
    start preset, at which ``arm`` is closer than ``d0 - 10 mm`` to the robot, clear of the ground and with its
    walled frames inside its walls (so that the collision is the preset's one problem)."""
    sc = robot_safety(model)
    walls = Walls(model, sc, 0.005)
    rows = [i for i, (a, _) in enumerate(walls.frames) if a == arm]
    margin = sc.joint_margin_rad + 0.01
    idx = model.arm_q_indices[arm]
    q0 = presets.full_configuration({a: presets.start(a) for a in model.arms})
    rng = np.random.default_rng(15)
    for _ in range(5000):
        q = q0.copy()
        q[idx] = rng.uniform(model.lower[idx] + margin, model.upper[idx] - margin)
        q = model.apply_mimic(q)
        d = model.min_distance(q, arm).distance_m
        if d >= d0 - 0.01 or model.min_distance(q, arm, ground=True).distance_m <= sc.ground_d0_m:
            continue
        model.forward(q)
        if np.all(walls.excess(walls.positions())[rows] <= 0.0):
            return q[idx], d
    raise AssertionError(f"{arm}: no configuration in collision found")


def _below_d0(model, presets, arm: str, name: str, values: np.ndarray, d0: float) -> set[tuple[str, str]]:
    """Every (arm, preset) closer than d0 to the robot with the other arms in some combination of their presets,
    once ``arm``'s preset ``name`` is ``values``: what the check must name (the model's own distances)."""
    idx = model.arm_q_indices[arm]
    out = set()
    for combo in itertools.product(*(presets.names(a) for a in model.arms)):
        names = dict(zip(model.arms, combo, strict=True))
        q = presets.full_configuration(names)
        if names[arm] == name:
            q[idx] = values
            q = model.apply_mimic(q)
        out |= {(a, names[a]) for a in model.arms if model.min_distance(q, a).distance_m < d0}
    return out


def test_a_preset_in_collision_is_named(model, presets, tmp_path, capsys):
    """The last arm's last preset moved to a configuration (seeded search) closer than d0 to the rest of the
    robot: named with its pair and a distance no larger than the search's (the check takes the worst over the
    other arms' presets). Every other arm's preset that it meets in some combination of the others' presets is
    named as well, with a pair that has a link of the moved arm; no other."""
    arm = model.arms[-1]
    name = presets.in_order(arm)[-1]
    d0 = robot_safety(model).d0_m
    values, found = _search_collision(model, presets, arm, d0)
    files = _with_preset(model, presets, tmp_path, arm, name, values)
    code, out = _run(capsys, _config(model, tmp_path, **files))
    assert code == 1
    m = re.search(rf"^  - presets: {arm}\.{name}: \S+ - \S+ (-?[\d.]+) mm apart, below d0", out, re.M)
    assert m, out
    assert float(m.group(1)) <= 1e3 * found + 0.05, (m.group(1), found)
    named = set()
    for p in _problems(out):
        pair = re.fullmatch(r"presets: (\S+)\.(\S+): (\S+) - (\S+) -?[\d.]+ mm apart, below d0 = \d+ mm", p)
        assert pair, p
        assert pair.group(1) == arm or arm in {model.arm_of_link(pair.group(3)), model.arm_of_link(pair.group(4))}, p
        named.add((pair.group(1), pair.group(2)))
    assert named == _below_d0(model, presets, arm, name, values, d0), out


def test_a_preset_outside_its_walls_is_named(model, presets, tmp_path, capsys):
    """One face of the last arm's wall box moved in between its last preset's tool and every walled frame of
    its other presets: that preset is named with how far its tool is out, the others are not, and the box is
    still reachable."""
    arm = model.arms[-1]
    name = presets.in_order(arm)[-1]
    sc = robot_safety(model)
    walls = Walls(model, sc, 0.005)
    rows = [i for i, (a, _) in enumerate(walls.frames) if a == arm]
    tool = next(i for i in rows if walls.frames[i][1] == model.description.arm(arm).tool_frame)

    def positions(n: str) -> np.ndarray:
        model.forward(presets.full_configuration({**{a: presets.start(a) for a in model.arms}, arm: n}))
        return walls.positions()

    p = positions(name)[tool]
    others = np.array([positions(n)[rows] for n in presets.names(arm) if n != name]).reshape(-1, 3)
    lo, hi = (np.array(v, dtype=float) for v in sc.wall_box(arm))
    # (gap between this preset's tool and the others' frames, axis, side): the face with the widest gap
    gap, axis, side = max([(p[i] - others[:, i].max(), i, +1) for i in range(3)]
                          + [(others[:, i].min() - p[i], i, -1) for i in range(3)])
    assert gap > 0.02, f"{arm}.{name}: its tool is not beyond the other presets' frames on any axis"
    out_m = min(0.05, gap / 2)
    if side > 0:
        hi[axis] = p[axis] - out_m
    else:
        lo[axis] = p[axis] + out_m
    assert lo[axis] < hi[axis]
    code, out = _run(capsys, _config(model, tmp_path, changes=_wall_changes(arm, lo, hi)))
    assert code == 1
    tool_frame = walls.frames[tool][1]
    m = re.search(rf"^  - presets: {arm}\.{name}: {tool_frame} (\d+) mm outside the {arm} walls", out, re.M)
    assert m, out
    assert int(m.group(1)) >= round(1e3 * out_m) - 1, (m.group(1), out_m)
    assert [line for line in _problems(out) if not line.startswith(f"presets: {arm}.{name}:")] == [], out


def _reach_bound(model, arm: str) -> float:
    """An upper bound on how far ``arm``'s tool gets from its base frame's origin: the distances base -> first
    joint -> ... -> last joint -> tool (each constant for revolute joints), by the triangle inequality."""
    a = model.description.arm(arm)
    pm = model.model
    assert all(pm.joints[pm.getJointId(j)].shortname().startswith("JointModelR") for j in a.joints), a.joints
    model.forward(model.neutral())
    pts = [model.data.oMf[model.frame_ids[a.base_frame]].translation]
    pts += [model.data.oMi[pm.getJointId(j)].translation for j in a.joints]
    pts.append(model.data.oMf[model.frame_ids[a.tool_frame]].translation)
    return float(sum(np.linalg.norm(np.asarray(p1) - np.asarray(p0)) for p0, p1 in itertools.pairwise(pts)))


def test_an_unreachable_wall_box_is_named(model, presets, tmp_path, capsys):
    """The first arm's box moved beyond its reach (its chain's length): the box is named as out of reach and
    each of that arm's presets as outside it; no other arm's walls are named."""
    arm = model.arms[0]
    r = _reach_bound(model, arm) + 0.5
    code, out = _run(capsys, _config(model, tmp_path, changes=_wall_changes(arm, [r] * 3, [r + 1.0] * 3)))
    assert code == 1
    tool = model.description.arm(arm).tool_frame
    assert f"walls: {arm}: no sampled configuration puts {tool} inside its wall box" in out, out
    for name in presets.names(arm):
        assert re.search(rf"presets: {arm}\.{name}: {tool} \d+ mm outside the {arm} walls", out), (name, out)
    assert all(p.startswith((f"walls: {arm}:", f"presets: {arm}.")) for p in _problems(out)), out


def test_a_drive_for_a_joint_the_model_does_not_have_is_named(model, tmp_path, capsys):
    motors = load_config(_source(model)).motors
    first = next(iter(motors.nodes))
    bus = motors.nodes[first].bus
    node_id = max(n.node_id for n in motors.nodes.values() if n.bus == bus) + 1
    entry = {**read_toml(_source(model))["motors"]["nodes"][first], "bus": bus, "node_id": node_id}
    code, out = _run(capsys, _config(model, tmp_path, changes={"motors": {"nodes": {"spare_joint": entry}}}))
    assert code == 1
    # the configuration itself refuses it (the joint list of [motors.nodes] is checked on loading)
    assert "configuration: motors.nodes: unknown joint(s) spare_joint" in out, out


def test_a_joint_without_a_drive_is_named(model, tmp_path, capsys):
    """The last arm's first joint loses its [motors.nodes] entry: named, and nothing else."""
    joint = model.description.arm(model.arms[-1]).joints[0]
    code, out = _run(capsys, _config(model, tmp_path, drop_drive=joint))
    assert code == 1
    assert _problems(out) == [f"drives: joint {joint} has no drive in [motors.nodes]"], out
