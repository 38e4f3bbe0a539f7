"""The robot model loads from the committed files with the geometry the safety layer relies on."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from onboard.config import REPO_ROOT
from onboard.model import ARM_JOINTS, ARMS, FLIPPER_JOINTS, GRIPPER_JOINTS, RobotModel
from onboard.model.robot_model import GROUND_NAME, URDF_PATH


def test_every_link_that_should_collide_has_collision_geometry_after_loading(model):
    urdf = ET.parse(URDF_PATH).getroot()
    solid = {ln.get("name") for ln in urdf.iter("link") if ln.find("visual") is not None}
    loaded = set(model.geom_link)
    assert solid - loaded == set(), "links dropped by the URDF parser"
    # the parser keeps every collision element: count them
    n_elems = sum(len(ln.findall("collision")) for ln in urdf.iter("link"))
    assert len(model.geom.geometryObjects) == n_elems + 1  # + the ground plane
    assert GROUND_NAME in loaded


def test_urdf_uses_only_primitives_that_pinocchio_keeps():
    urdf = ET.parse(URDF_PATH).getroot()
    kinds = {g[0].tag for g in urdf.iter("geometry")}
    assert kinds <= {"box", "cylinder", "sphere"}


def test_every_joint_has_position_velocity_and_effort_limits():
    urdf = ET.parse(URDF_PATH).getroot()
    for j in urdf.iter("joint"):
        if j.get("type") == "fixed":
            continue
        lim = j.find("limit")
        assert lim is not None and float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0, j.get("name")
        if j.get("type") != "continuous":
            assert float(lim.get("lower")) < float(lim.get("upper")), j.get("name")


def test_model_joint_set_is_both_arms_grippers_and_flippers(model):
    expected = set(FLIPPER_JOINTS) | set(GRIPPER_JOINTS.values())
    for arm in ARMS:
        expected |= set(ARM_JOINTS[arm])
    assert set(model.joint_names) == expected
    assert model.nq == 16


def test_dimensions_match_the_specification(model):
    q = model.neutral()
    # long arm points straight up at q = 0: reach from the shoulder about 1.5 m
    shoulder = model.data.oMi[model.model.getJointId("long_arm_shoulder")]
    model.forward(q)
    reach_long = np.linalg.norm(model.frame_position("long_arm_tool", q) - shoulder.translation)
    short_sh = model.data.oMi[model.model.getJointId("short_arm_shoulder")].translation
    reach_short = np.linalg.norm(model.frame_position("short_arm_tool", q) - short_sh)
    assert 1.4 < reach_long < 1.7
    assert 0.5 < reach_short < 0.75
    # the long arm reaches the ground all around: its reach exceeds the shoulder height + base half-diagonal
    assert reach_long > shoulder.translation[2] + 0.6


def test_min_distance_returns_witness_points_consistent_with_the_distance(model, presets):
    q = presets.configuration("extended", "extended")
    for arm in ARMS:
        r = model.min_distance(q, arm)
        assert r.body_arm.startswith(arm)
        assert np.linalg.norm(r.point_arm - r.point_other) == pytest.approx(r.distance_m, abs=1e-6)
        g = model.min_distance(q, arm, ground=True)
        assert g.body_other == GROUND_NAME
        assert g.point_other[2] == pytest.approx(0.0, abs=1e-9)
        assert g.distance_m == pytest.approx(g.point_arm[2], abs=1e-6)


def test_min_distance_sees_the_other_arm_and_reports_penetration(model, presets):
    # short arm straight up, long upper arm tipped forward through it (crosses x = 0.28 m at z ~ 0.8 m)
    q = model.neutral()
    q[model.q_index("long_arm_shoulder")] = 0.9
    r = model.min_distance(q, "long_arm")
    assert r.distance_m < 0.0
    assert model.in_collision(q)
    names = {r.body_other for r in model.closest_pairs(q)}
    assert any(n.startswith("short_arm") for n in names)


def test_point_jacobian_matches_finite_differences(model, presets):
    q = presets.configuration("extended", "extended")
    r = model.min_distance(q, "long_arm")
    point = r.point_arm
    J = model.point_jacobian(r.geom_arm, point)
    joint = model.geom.geometryObjects[r.geom_arm].parentJoint
    M0 = model.data.oMi[joint].copy()
    local = M0.actInv(point)
    eps = 1e-6
    for k in range(model.nq):
        dq = np.zeros(model.nq)
        dq[k] = eps
        model.forward(q + dq)
        p1 = model.data.oMi[joint].act(local)
        np.testing.assert_allclose((p1 - point) / eps, J[:, k], atol=1e-4)


@pytest.mark.timeout(660)
def test_srdf_regenerates_to_the_committed_file():
    # 20,000 samples: about a minute alone, over two beside a loaded parallel run (a clean-clone run hit 120 s);
    # the bound only ends a hung tool
    out = subprocess.run([sys.executable, "tools/make_srdf.py", "--check", "--samples", "20000"],
                         cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr


def test_urdf_regenerates_to_the_committed_file(tmp_path):
    sys.path.insert(0, str(REPO_ROOT / "tools"))
    import make_urdf

    assert make_urdf.build() == URDF_PATH.read_text()


def test_srdf_disables_adjacent_links_and_keeps_cross_arm_pairs():
    m = RobotModel()
    assert frozenset(("long_arm_upper_arm_link", "long_arm_forearm_link")) in m.disabled_pairs
    assert frozenset(("long_arm_hand_link", "short_arm_hand_link")) not in m.disabled_pairs
    assert frozenset(("long_arm_hand_link", "front_flippers_link")) not in m.disabled_pairs
