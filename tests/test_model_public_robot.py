"""A public robot description, taken as published: Baxter (Rethink Robotics) from the ``example-robot-data``
package, a fixed-base dual-arm robot whose torso and pedestal collide as COLLADA meshes, with the hand-written
configuration ``models/baxter/robot.toml`` (issue 15 items 3, 4 and 6).

What is proved: ``package://`` finds the description where the package installed it; every ``<collision>``
element is a collision object after loading (its meshes included); each mesh's convex cover contains the
published mesh; our distances are never above the exact mesh distances (coal on the meshes themselves) over
seeded configurations; ``onboard robot check`` reads its arms, frames, presets and walls from the description and
names what stops it from being driven, the torso hull among them."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from onboard.config import ConfigError, mesh_package_dirs, resolve_package_url
from onboard.model import meshes
from onboard.model.description import RobotDescription
from onboard.model.robot_check import check
from onboard.model.robot_model import RobotModel
from onboard.service.config import load_config

CONFIG = "models/baxter/robot.toml"


@pytest.fixture(scope="module")
def baxter():
    from onboard.config import REPO_ROOT

    cfg = load_config(REPO_ROOT / CONFIG)
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    return cfg, RobotModel(urdf, srdf, description=RobotDescription.load(urdf, srdf, cfg.robot))


def _exact(urdf):
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=mesh_package_dirs(urdf))
    return model, geom


def test_package_urls_resolve_to_the_installed_package_and_a_missing_one_is_named():
    p = resolve_package_url("package://example-robot-data/robots/baxter_description/urdf/baxter.urdf")
    assert p.exists() and p.parts[-5:] == ("example-robot-data", "robots", "baxter_description", "urdf",
                                           "baxter.urdf")
    with pytest.raises(ConfigError, match=r"package://no-such-package/x\.urdf: not found in .*models"):
        resolve_package_url("package://no-such-package/x.urdf")


def test_every_collision_element_of_the_published_urdf_is_loaded_meshes_included(baxter):
    cfg, m = baxter
    root = ET.parse(m.urdf_path).getroot()
    n_elems = sum(len(ln.findall("collision")) for ln in root.findall("link"))
    parts = [n for n in m.mesh_covers if n.startswith("torso_0p")]
    assert len(parts) >= 2                                    # the concave torso: convex parts (meshes.py)
    assert len(m.geom.geometryObjects) == n_elems + len(parts) + 1          # + the ground plane
    assert {"torso_0", "pedestal_0"} <= set(m.mesh_covers)    # the two <mesh> collision elements
    assert {m.geom_link[k] for k, g in enumerate(m.geom.geometryObjects) if g.name in parts} == {"torso"}
    assert m.arms == ("left_arm", "right_arm") and m.description.base == "fixed"
    assert m.description.arm("left_arm").joints == tuple(f"left_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1",
                                                                               "w2"))
    # drawn but not collided: the display and the hand's sensors (the robot check names those on an arm)
    assert {"display", "left_hand_camera_link"} <= set(m.visual_only_links)
    # the ground is the floor under the pedestal: its lowest point touches it
    assert m.ground_z_m == pytest.approx(-0.9242)
    # the second finger mimics the first (URDF <mimic multiplier="-1">)
    assert m.mimic["l_gripper_r_finger_joint"] == ("l_gripper_l_finger_joint", -1.0, 0.0)
    q = m.neutral()
    q[m.q_index("l_gripper_l_finger_joint")] = 0.015
    assert m.apply_mimic(q)[m.q_index("l_gripper_r_finger_joint")] == pytest.approx(-0.015)


def test_each_cover_contains_the_published_mesh_and_the_parts_contain_every_triangle(baxter):
    import coal

    _, m = baxter
    _, geom = _exact(m.urdf_path)

    def planes(shape):
        return (np.array([np.asarray(n) for n in shape.normals()]).reshape(-1, 3),
                np.array([float(o) for o in shape.offsets()]))

    for g in geom.geometryObjects:
        if g.name not in m.mesh_covers:
            continue
        pts = meshes.mesh_vertices(g.geometry)
        covers = [m.geom.geometryObjects[k].geometry for k, o in enumerate(m.geom.geometryObjects)
                  if o.name == g.name or o.name.startswith(f"{g.name}p")]
        assert all(isinstance(c, coal.ConvexBase) for c in covers)
        if len(covers) == 1:                       # a hull: every vertex inside
            n, o = planes(covers[0])
            assert (pts @ n.T + o[None, :] <= 1e-7).all(), g.name
            continue
        # convex parts: each triangle wholly inside one part (its three vertices in the same hull)
        tris = meshes.mesh_triangles(g.geometry)
        inside = np.zeros(len(tris), dtype=bool)
        for c in covers:
            n, o = planes(c)
            ok = (pts @ n.T + o[None, :] <= 1e-7).all(axis=1)
            inside |= ok[tris].all(axis=1)
        assert inside.all(), f"{g.name}: {np.count_nonzero(~inside)} triangles in no part"


def _against_exact(m: RobotModel, configurations: int = 150) -> tuple[int, list[float]]:
    """Per link pair the supervisor watches, at seeded configurations: assert ours <= the independent oracle's
    (``onboard/record/oracle.py`` on the published geometry: meshes as triangle BVHs, the URDF's cylinders);
    return the number of distances compared and, per configuration, how much closer than the mesh our torso is
    (its worst pair within 0.3 m)."""
    from onboard.record.oracle import GeometryOracle

    oracle = GeometryOracle(urdf_path=m.urdf_path, arm_base_links={a.name: a.base_frame for a in m.description.arms},
                            tool_frames={a.name: a.tool_frame for a in m.description.arms})
    watched = {frozenset(m.pair_links[k]) for a in m.arms for k in m.group_pairs[a]
               if "ground" not in m.pair_links[k]}
    rng = np.random.default_rng(15)
    checked, torso_gaps = 0, []
    for _ in range(configurations):
        q = m.random_q(rng)
        ours: dict[frozenset, float] = {}
        for arm in m.arms:
            for k, d in zip(m.group_pairs[arm], m.group_distances(q, arm), strict=True):
                key = frozenset(m.pair_links[k])
                if key in watched:
                    ours[key] = min(ours.get(key, np.inf), d)
        exact: dict[frozenset, float] = {}
        for d, li, lj, _ in oracle.pair_distances(q):
            exact[frozenset((li, lj))] = min(exact.get(frozenset((li, lj)), np.inf), d)
        gap = 0.0
        for key, d in ours.items():
            if not np.isfinite(d) or key not in exact:   # not evaluated exactly (far), or adjacent in the tree
                continue
            # 10 um: coal's GJK on cylinders converges to ~1 um (the oracle runs it to 1 nm). Penetrating pairs:
            # both must say so (a penetration depth is EPA's estimate, to 1 nm in the oracle, coarser in ours)
            if exact[key] < 0.0:
                assert d < 1e-5, (sorted(key), d, exact[key])
            else:
                assert d <= exact[key] + 1e-5, (sorted(key), d, exact[key])
            checked += 1
            if "torso" in key and exact[key] < 0.3:     # near the torso, where it matters
                gap = max(gap, exact[key] - d)
        torso_gaps.append(gap)
    return checked, torso_gaps


def test_distances_never_exceed_the_exact_mesh_distances_and_the_parts_are_closer_to_the_mesh(baxter):
    """Ours (hulls, convex parts, the published cylinders) are never above the published geometry's distances;
    near the torso, its convex parts overstate its size far less than its single hull does."""
    import dataclasses

    cfg, m = baxter
    checked, parts_gap = _against_exact(m)
    assert checked > 150 * 20
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    hull = RobotModel(urdf, srdf, description=dataclasses.replace(m.description, decompose_meshes=()))
    _, hull_gap = _against_exact(hull)
    print(f"torso, worst pair within 0.3 m: median overstatement {1e3 * np.median(parts_gap):.0f} mm as parts, "
          f"{1e3 * np.median(hull_gap):.0f} mm as one hull")
    assert np.median(parts_gap) < 0.5 * np.median(hull_gap)


def test_the_robot_check_reads_the_description_and_names_what_stops_it(baxter, tmp_path):
    cfg, _ = baxter
    report = check(cfg)
    text = "\n".join(report.summary)
    assert "left_arm: joints left_s0, left_s1" in text and "tool frame left_gripper" in text
    assert "preset left_arm.level" in text and "preset right_arm.untucked" in text
    assert "left_arm walls (in left_arm_mount)" in text and "mesh torso_0: cut into" in text
    assert "joint l_gripper_r_finger_joint mimics l_gripper_l_finger_joint" in text
    assert "drives: 17 on buses left, right" in text      # one per joint, none for the mimic fingers
    # the description, geometry, presets, walls and drives pass, and the service drives and reports two arms
    assert report.problems == [], report.problems


def test_its_drives_replace_ours_and_a_drive_for_a_joint_it_lacks_is_named(tmp_path):
    from onboard.config import REPO_ROOT

    cfg = load_config(REPO_ROOT / CONFIG)
    assert set(cfg.motors.buses) == {"left", "right"} and "long_arm_turret" not in cfg.motors.nodes
    assert cfg.motors.joint_names[:2] == ("head_pan", "left_s0")        # the configuration's order
    bad = tmp_path / "baxter_typo.toml"
    text = (REPO_ROOT / CONFIG).read_text().replace('\nleft_e1 = {', '\nleft_elbow = {')
    text = text.replace('srdf = "baxter/baxter.srdf"', f'srdf = "{REPO_ROOT / "models/baxter/baxter.srdf"}"')
    text = text.replace('presets = "baxter/presets.toml"', f'presets = "{REPO_ROOT / "models/baxter/presets.toml"}"')
    text = text.replace('mesh_parts = "baxter/mesh_parts"', f'mesh_parts = "{REPO_ROOT / "models/baxter/mesh_parts"}"')
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r"motors.nodes: unknown joint\(s\) left_elbow; known: head_pan, right_s0"):
        load_config(bad)


def test_the_torso_as_one_hull_puts_the_presets_in_collision(baxter, tmp_path):
    """Why the torso is decomposed: as one hull it overlaps both shoulders in the presets (the exact mesh is
    more than 14 cm away from them in 'untucked')."""
    import dataclasses

    cfg, _ = baxter
    whole = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, decompose_meshes=()))
    problems = [p for p in check(whole).problems if p.where == "presets"]
    assert problems and all("lower_shoulder - torso" in p.what and "below d0" in p.what for p in problems), problems


def test_a_robot_without_a_wall_box_for_its_arm_is_refused_by_name(baxter):
    from onboard.safety.config import SafetyConfig
    from onboard.safety.walls import Walls

    _, m = baxter
    with pytest.raises(ConfigError, match=r"no wall box for arm 'left_arm': give \[safety.arm_walls.left_arm\]"):
        Walls(m, SafetyConfig(), 0.005)
    with pytest.raises(ConfigError, match=r"arm_walls.left_arm.lower_m\[1\] = 0.5 \(y\) must be below"):
        load_config(overrides={"safety": {"arm_walls": {"left_arm": {"lower_m": [0, 0.5, 0],
                                                                     "upper_m": [1, 0.4, 1]}}}})
    with pytest.raises(ConfigError, match="this arm's walls are safety.long_arm_wall_lower_m"):
        load_config(overrides={"safety": {"arm_walls": {"long_arm": {}}}})
