"""``onboard robot srdf``: the disabled collision pairs of any URDF (onboard/model/srdf_pairs.py), on a small
robot written here whose answer follows from its geometry by hand: a base box with a far mast, a bumper and a
sleeve around the arm's first link fixed to it, a two-link arm and a jaw behind a frame-only tool link."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from onboard.cli import main as onboard_main
from onboard.model import srdf_pairs as sp

URDF = """<?xml version="1.0"?>
<robot name="probe">
  <link name="world"/>
  <link name="base"><collision><origin xyz="0 0 0"/><geometry><box size="0.6 0.6 0.3"/></geometry></collision></link>
  <link name="mast"><collision><geometry><cylinder radius="0.05" length="1.0"/></geometry></collision></link>
  <link name="bumper"><collision><geometry><box size="0.1 0.6 0.1"/></geometry></collision></link>
  <link name="sleeve"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <link name="l1"><collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision></link>
  <link name="l2"><collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision></link>
  <link name="tool"/>
  <link name="jaw"><collision><geometry><box size="0.02 0.02 0.05"/></geometry></collision></link>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="mast_mount" type="fixed"><parent link="base"/><child link="mast"/><origin xyz="2.5 0 0.5"/></joint>
  <joint name="bumper_mount" type="fixed"><parent link="base"/><child link="bumper"/><origin xyz="0.35 0 0"/>
  </joint>
  <joint name="sleeve_mount" type="fixed"><parent link="base"/><child link="sleeve"/><origin xyz="0 0 0.15"/>
  </joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.15"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2.2" upper="2.2" effort="10" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0 0 0.3"/></joint>
  <joint name="grip" type="prismatic"><parent link="tool"/><child link="jaw"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="5" velocity="0.1"/></joint>
</robot>
"""

SRDF_IN = """<?xml version="1.0"?>
<robot name="probe">
  <group name="arm"><chain base_link="base" tip_link="tool"/></group>
  <disable_collisions link1="l1" link2="jaw" reason="Shielded"/>
  <disable_collisions link1="base" link2="l2" reason="Never"/>
</robot>
"""

def _pair(a: str, b: str) -> frozenset[str]:
    return frozenset((a, b))


def _write(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "probe.urdf").write_text(URDF)
    (tmp_path / "probe.srdf").write_text(SRDF_IN)
    return tmp_path / "probe.urdf", tmp_path / "probe.srdf"


def test_each_reason_follows_from_the_geometry(tmp_path):
    urdf, srdf = _write(tmp_path)
    reasons = sp.compute(urdf, sp._parse(srdf), samples=1500, seed=1)
    adjacent = {p for p, r in reasons.items() if r == "Adjacent"}
    # the jaw's parent is the frame-only tool link: its solid ancestor l2
    assert adjacent == {_pair("base", x) for x in ("mast", "bumper", "sleeve", "l1")} | {
        _pair("l1", "l2"), _pair("l2", "jaw")}
    assert reasons[_pair("sleeve", "l1")] == "Always"      # the sphere around l1's foot, whatever j1 does
    for a, b in (("mast", "bumper"), ("mast", "sleeve"), ("bumper", "sleeve")):
        assert reasons[_pair(a, b)] == "Rigid"              # all fixed to the base: one constant distance
    # l1 is a cylinder on j1's axis: turning it changes no distance to anything fixed to the base
    assert reasons[_pair("mast", "l1")] == reasons[_pair("bumper", "l1")] == "Rigid"
    for x in ("l2", "jaw"):
        assert reasons[_pair("mast", x)] == "Never"         # 2.5 m away, the arm reaches 0.75 m
    assert reasons[_pair("l1", "jaw")] == "Shielded"        # a person's reason: kept as given
    # the stale "Never" of the input is recomputed: l2 swings down to about 0.09 m above the base's top (j2 at
    # 2.2 rad: its tip's axis point 0.45 + 0.3 cos 2.2 = 0.274 m high, radius 0.04 m, the box's top at 0.15 m),
    # inside the 0.1 m margin; the bumper's top is 0.1 m lower, so that pair is Never
    for p in (_pair("base", "l2"), _pair("base", "jaw")):
        assert p not in reasons, (p, reasons.get(p))
    assert reasons[_pair("bumper", "l2")] == "Never"


def test_no_pair_called_never_comes_near_in_other_samples_and_every_kept_pair_does(tmp_path):
    """The sampler's claim checked with another seed and an independent configuration draw (Pinocchio's own
    randomConfiguration): a Never pair stays beyond the margin, each pair left enabled was seen inside it."""
    urdf, srdf = _write(tmp_path)
    reasons = sp.compute(urdf, sp._parse(srdf), samples=1500, seed=1)
    stats = sp.sample_pair_distances(urdf, set(), samples=1, seed=0)   # every pair, for the names
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION)
    geom.addAllCollisionPairs()
    link = [model.frames[g.parentFrame].name for g in geom.geometryObjects]
    data, gdata = model.createData(), pin.GeometryData(geom)
    pin.seed(7)
    closest = {}
    for _ in range(1500):
        pin.computeDistances(model, data, geom, gdata, pin.randomConfiguration(model))
        for cp, r in zip(geom.collisionPairs, gdata.distanceResults, strict=True):
            key = _pair(link[cp.first], link[cp.second])
            closest[key] = min(closest.get(key, np.inf), r.min_distance)
    for key, reason in reasons.items():
        if reason == "Never":
            assert closest[key] > sp.DEFAULT_NEVER_MARGIN_M, (key, closest[key])
    enabled = set(stats) - set(reasons)
    assert enabled, "the probe robot has pairs that can touch"
    for key in enabled:
        assert closest[key] < sp.DEFAULT_NEVER_MARGIN_M, (key, closest[key])


def test_the_command_writes_a_deterministic_srdf_that_keeps_the_input_groups_and_checks_it(tmp_path, capsys):
    urdf, srdf = _write(tmp_path)
    cfg = tmp_path / "probe.toml"
    cfg.write_text(f'[model]\nurdf = "{urdf}"\nsrdf = "{srdf}"\n')
    out = tmp_path / "out.srdf"
    args = ["robot", "srdf", "--config", str(cfg), "--samples", "400", "-o", str(out)]
    assert onboard_main(args) == 0
    text = out.read_text()
    assert '<group name="arm">' in text and 'reason="Shielded"' in text
    assert 'link1="base" link2="l2"' not in text
    assert "disabled pairs" in capsys.readouterr().out
    assert onboard_main(args + ["--check"]) == 0                      # the same again: up to date
    out.write_text(text.replace('reason="Rigid"', 'reason="Never"', 1))
    assert onboard_main(args + ["--check"]) == 1
    assert srdf.read_text() == SRDF_IN                                 # the input is never overwritten


def test_a_urdf_that_does_not_load_is_named(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    cfg.write_text(f'[model]\nurdf = "{tmp_path / "bad.urdf"}"\nsrdf = "{tmp_path / "none.srdf"}"\n')
    assert onboard_main(["robot", "srdf", "--config", str(cfg), "--samples", "10"]) == 1
    assert "bad.urdf" in capsys.readouterr().err


def test_on_our_robot_it_disables_exactly_the_arm_pairs_of_the_committed_srdf():
    """models/dualarm/dualarm.srdf was made by tools/make_srdf.py (20,000 samples, pairs with an arm link only); the
    generic command with 3,000 samples disables every pair that file does (two as Rigid where it says Never),
    the same pairs with an arm link, and adds only pairs of the base with itself (tracks, sprockets, flippers),
    which the supervisor never checks."""
    import xml.etree.ElementTree as ET

    from onboard.model.robot_model import SRDF_PATH, URDF_PATH

    root = ET.parse(SRDF_PATH).getroot()
    committed = {frozenset((d.get("link1"), d.get("link2"))) for d in root.iter("disable_collisions")}
    generic = sp.compute(Path(URDF_PATH), root, samples=3000)

    def arm_pairs(pairs):
        return {p for p in pairs if any(x.startswith(("long_arm_", "short_arm_")) for x in p)}

    assert arm_pairs(generic) == arm_pairs(committed)
    assert committed <= set(generic)
