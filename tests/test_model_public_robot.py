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
    assert len(m.geom.geometryObjects) == n_elems + 1          # + the ground plane
    assert set(m.mesh_covers) == {"torso_0", "pedestal_0"}    # the two <mesh> collision elements
    assert m.arms == ("left_arm", "right_arm") and m.description.base == "fixed"
    assert m.description.arm("left_arm").joints == tuple(f"left_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1",
                                                                               "w2"))
    # drawn but not collided: the display and the hand's sensors (the robot check names those on an arm)
    assert {"display", "left_hand_camera_link"} <= set(m.visual_only_links)
    # the ground is the floor under the pedestal: its lowest point touches it
    assert m.ground_z_m == pytest.approx(-0.9242)


def test_each_mesh_cover_contains_the_published_mesh(baxter):
    import coal

    _, m = baxter
    _, geom = _exact(m.urdf_path)
    for k, g in enumerate(geom.geometryObjects):
        if g.name not in m.mesh_covers:
            continue
        shape = m.geom.geometryObjects[k].geometry
        assert isinstance(shape, coal.ConvexBase)
        pts = meshes.mesh_vertices(g.geometry)
        normals = np.array([np.asarray(n) for n in shape.normals()]).reshape(-1, 3)
        offsets = np.array([float(o) for o in shape.offsets()])
        assert (pts @ normals.T + offsets[None, :] <= 1e-7).all(), g.name
        assert m.mesh_covers[g.name].mesh_vertices == len(pts)


def test_distances_never_exceed_the_exact_mesh_distances(baxter):
    """Every pair the supervisor would watch, at 150 seeded configurations: ours (hulls, capsules) <= coal on the
    published geometry. The torso's hull is far more conservative than its mesh where the shoulders sit (the
    robot check reports the presets it puts below d0): the test also measures that gap."""
    _, m = baxter
    model, geom = _exact(m.urdf_path)
    pairs = [k for k, p in enumerate(m.geom.collisionPairs) if "ground" not in (m.geom_link[p.first],
                                                                              m.geom_link[p.second])]
    for k in pairs:
        p = m.geom.collisionPairs[k]
        geom.addCollisionPair(pin.CollisionPair(p.first, p.second))
    data, gdata = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(15)
    checked, torso_gap = 0, 0.0
    for _ in range(150):
        q = m.random_q(rng)
        ours = {}
        for arm in m.arms:
            ours.update(zip(m.group_pairs[arm], m.group_distances(q, arm), strict=True))
        pin.computeDistances(model, data, geom, gdata, q)
        for n, k in enumerate(pairs):
            exact = gdata.distanceResults[n].min_distance
            if k in ours and np.isfinite(ours[k]):
                # 10 um: coal's GJK on the published cylinders converges to ~1 um (ours are analytic capsules)
                assert ours[k] <= exact + 1e-5, (m.pair_links[k], ours[k], exact)
                checked += 1
                if "torso" in m.pair_links[k]:
                    torso_gap = max(torso_gap, exact - ours[k])
    assert checked > 150 * 20
    assert torso_gap > 0.1      # the hull fills the torso's concavities by more than 10 cm somewhere


def test_the_robot_check_reads_the_description_and_names_what_stops_it(baxter, tmp_path):
    cfg, _ = baxter
    report = check(cfg)
    text = "\n".join(report.summary)
    assert "left_arm: joints left_s0, left_s1" in text and "tool frame left_gripper" in text
    assert "preset left_arm.tucked" in text and "preset right_arm.untucked" in text
    assert "left_arm walls (in left_arm_mount)" in text and "mesh torso_0: 5056 vertices" in text
    where = sorted({p.where for p in report.problems})
    assert where == ["drives", "presets", "service"], report.problems
    # the presets' problem is the torso hull (the exact mesh is 9.7 cm away in the tucked pose)
    assert all("lower_shoulder - torso" in p.what for p in report.problems if p.where == "presets")
    # walls: both presets inside; the boxes reachable
    assert not any("walls" in p.what for p in report.problems)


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
