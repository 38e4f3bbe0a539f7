"""The robot model loads from the committed files with the geometry the safety layer relies on.

The loading and the distance queries are checked on each robot the suite runs on (``robot``: ours, Baxter as
published, the four-arm robot; issue 15), from its own URDF, SRDF and description; the poses a test needs are
found by seeded searches with the model's distance queries. Our robot's names, dimensions and generator tools
(``tools/make_urdf.py``, ``tools/make_srdf.py``) are checked beside them, on ours only."""

from __future__ import annotations

import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import coal
import numpy as np
import pinocchio as pin
import pytest

from onboard.config import REPO_ROOT
from onboard.model import ARM_JOINTS, ARMS, FLIPPER_JOINTS, GRIPPER_JOINTS, RobotModel
from onboard.model.robot_model import GROUND_NAME, URDF_PATH
from tests.robots import ROBOTS, load_robot, preset_combinations, robot_safety, start_configuration


def _ours(m) -> bool:
    return m.urdf_path == URDF_PATH


def _urdf(m) -> ET.Element:
    return ET.parse(m.urdf_path).getroot()


def _reaching(m, p) -> np.ndarray:
    """Every arm in the preset the dialect's "extended" button selects (ours: extended): reaching out."""
    return p.full_configuration({a: p.for_button(a, "extended") for a in m.arms})


def test_every_link_that_should_collide_has_collision_geometry_after_loading(robot):
    """Every link with a ``<collision>`` element is a collision object, one per element (a mesh cut into convex
    parts adds its parts, named ``<link>_<k>p<i>``), plus the ground; a link drawn without one is named in
    ``visual_only_links``."""
    m, _ = robot
    urdf = _urdf(m)
    colliding = {ln.get("name") for ln in urdf.iter("link") if ln.find("collision") is not None}
    drawn_only = {
        ln.get("name") for ln in urdf.iter("link") if ln.find("visual") is not None and ln.find("collision") is None
    }
    loaded = set(m.geom_link)
    assert loaded - {GROUND_NAME} == colliding, "links dropped by the URDF parser, or a link invented"
    assert set(m.visual_only_links) == drawn_only
    # the parser keeps every collision element: count them (the convex parts of a decomposed mesh apart)
    n_elems = sum(len(ln.findall("collision")) for ln in urdf.iter("link"))
    names = [g.name for g in m.geom.geometryObjects]
    parts = [n for n in names if re.fullmatch(r".+_\d+p\d+", n)]
    assert len(names) == n_elems + len(parts) + 1  # + the ground plane
    assert {n.rsplit("p", 1)[0] for n in parts} <= set(names)
    assert {m.geom_link[names.index(n)] for n in parts} == set(m.description.decompose_meshes)
    meshes = sum(g.tag == "mesh" for c in urdf.iter("collision") for g in c.find("geometry"))
    assert len(m.mesh_covers) == meshes + len(parts)  # each mesh and each part its convex cover
    assert GROUND_NAME in loaded and names.count(GROUND_NAME) == 1
    if _ours(m):
        solid = {ln.get("name") for ln in urdf.iter("link") if ln.find("visual") is not None}
        assert solid - loaded == set() and not parts and not m.visual_only_links


def test_urdf_uses_only_shapes_that_pinocchio_keeps(robot):
    """urdfdom drops a ``<capsule>`` (with a message on stderr only): every collision shape is one it reads;
    ours is made of primitives only."""
    m, _ = robot
    kinds = {g[0].tag for c in _urdf(m).iter("collision") for g in c.iter("geometry")}
    assert kinds <= {"box", "cylinder", "sphere", "mesh"}, kinds
    if _ours(m):
        assert kinds <= {"box", "cylinder", "sphere"}


def test_every_joint_has_position_velocity_and_effort_limits(robot):
    """Every URDF joint the model drives has its limits, and the model holds the URDF's values."""
    m, _ = robot
    urdf = {j.get("name"): j for j in _urdf(m).findall("joint")}
    for name in m.joint_names:
        j = urdf[name]
        assert j.get("type") in ("revolute", "prismatic"), name
        lim = j.find("limit")
        assert lim is not None and float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0, name
        assert float(lim.get("lower")) < float(lim.get("upper")), name
        k = m.q_index(name)
        assert (m.lower[k], m.upper[k]) == pytest.approx(
            (float(lim.get("lower")), float(lim.get("upper"))), abs=1e-12
        ), name
        assert m.velocity_limit[k] == pytest.approx(float(lim.get("velocity")), abs=1e-12), name
        assert m.effort_limit[k] == pytest.approx(float(lim.get("effort")), abs=1e-12), name
    if _ours(m):  # every joint of ours, the tracks (continuous, locked out of the model) included
        for j in urdf.values():
            if j.get("type") == "fixed":
                continue
            lim = j.find("limit")
            assert lim is not None and float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0
            if j.get("type") != "continuous":
                assert float(lim.get("lower")) < float(lim.get("upper")), j.get("name")


def test_model_joint_set_is_every_movable_urdf_joint_but_the_tracks(robot):
    """The model's joints: every movable URDF joint but the tracks (locked: velocity-only), among them every arm
    joint, gripper, flipper and mimic finger, one position value each (ours: both arms, grippers, flippers)."""
    m, _ = robot
    movable = {j.get("name") for j in _urdf(m).findall("joint") if j.get("type") != "fixed"}
    assert set(m.joint_names) == movable - set(m.description.tracks)
    described = set(m.description.flippers) | {a.gripper_joint for a in m.description.arms if a.gripper_joint}
    for a in m.description.arms:
        described |= set(a.joints)
    assert described | set(m.mimic) <= set(m.joint_names)
    assert m.nq == m.model.nv == len(m.joint_names) == len(set(m.joint_names))
    for a in m.description.arms:
        assert [m.joint_names[k] for k in m.arm_q_indices[a.name]] == list(a.joints)
    if _ours(m):
        expected = set(FLIPPER_JOINTS) | set(GRIPPER_JOINTS.values())
        for arm in ARMS:
            expected |= set(ARM_JOINTS[arm])
        assert set(m.joint_names) == expected
        assert m.nq == 16


def test_dimensions_match_the_specification(model):
    """Ours only: the reaches of our long and short arm (paper 2)."""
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


def test_min_distance_returns_witness_points_consistent_with_the_distance(robot):
    """At every combination of the presets: the closest pair of each arm is one of its links, the closest of
    every pair's exact distance, its witness points are the distance apart, and the ground's is on the ground
    plane (the robot's ``ground_z_m``)."""
    m, p = robot
    for q in preset_combinations(m, p):
        for arm in m.arms:
            r = m.min_distance(q, arm)
            assert m.arm_of_link(r.body_arm) == arm and r.body_other != GROUND_NAME
            assert np.linalg.norm(r.point_arm - r.point_other) == pytest.approx(r.distance_m, abs=1e-6)
            every = dict(zip(m.group_pairs[arm], m.group_distances(q, arm), strict=True))
            assert r.distance_m == pytest.approx(min(every[k] for k in m.robot_pairs[arm]), abs=1e-9)
            g = m.min_distance(q, arm, ground=True)
            assert m.arm_of_link(g.body_arm) == arm and g.body_other == GROUND_NAME
            assert g.point_other[2] == pytest.approx(m.ground_z_m, abs=1e-9)
            assert g.distance_m == pytest.approx(g.point_arm[2] - m.ground_z_m, abs=1e-6)
            assert g.distance_m == pytest.approx(min(every[k] for k in m.group_ground_pairs[arm]), abs=1e-9)
            if _ours(m):
                assert r.body_arm.startswith(arm)


def _cross_arm_contact(m, arm: str, rng: np.random.Generator, tries: int = 400) -> tuple[np.ndarray, int]:
    """A seeded random configuration where a watched pair of ``arm`` and another arm penetrates (by every pair's
    exact distance, ``group_distances``), and that pair's index; a robot of one arm: a pair of it and the rest of
    the robot (not the ground)."""
    robot_pairs = set(m.robot_pairs[arm])
    for _ in range(tries):
        q = m.random_q(rng)
        for k, d in zip(m.group_pairs[arm], m.group_distances(q, arm), strict=True):
            owners = {m.arm_of_link(x) for x in m.pair_links[k]}
            other = owners - {arm, None} if len(m.arms) > 1 else owners == {arm, None} and k in robot_pairs
            if d < -1e-3 and other:
                return q, k
    raise AssertionError(f"no configuration of {tries} puts {arm} into another arm")


def test_min_distance_sees_the_other_arm_and_reports_penetration(robot):
    """Each arm pushed into another (a seeded configuration where one of their pairs penetrates; one arm: into the
    rest of the robot): the closest pair is the closest of every pair, negative, and the robot is in collision
    with that arm among the pairs named (ours: also the long upper arm tipped forward through the short arm
    standing straight up)."""
    m, _ = robot
    rng = np.random.default_rng(20261221)
    for arm in m.arms:
        q, k = _cross_arm_contact(m, arm, rng)
        every = m.group_distances(q, arm)
        robot_pairs = [i for i, kk in enumerate(m.group_pairs[arm]) if kk in set(m.robot_pairs[arm])]
        r = m.min_distance(q, arm)
        assert r.distance_m < 0.0
        assert r.distance_m == pytest.approx(float(every[robot_pairs].min()), abs=1e-9)
        assert r.distance_m <= every[m.group_pairs[arm].index(k)] + 1e-9
        assert m.in_collision(q)
        named = {frozenset({m.arm_of_link(x.body_arm), m.arm_of_link(x.body_other)}) for x in m.closest_pairs(q)}
        first, second = m.pair_links[k]
        assert frozenset({m.arm_of_link(first), m.arm_of_link(second)}) in named
    if _ours(m):
        # short arm straight up, long upper arm tipped forward through it (crosses x = 0.28 m at z ~ 0.8 m)
        q = m.neutral()
        q[m.q_index("long_arm_shoulder")] = 0.9
        r = m.min_distance(q, "long_arm")
        assert r.distance_m < 0.0
        assert m.in_collision(q)
        names = {r.body_other for r in m.closest_pairs(q)}
        assert any(n.startswith("short_arm") for n in names)


def test_point_jacobian_matches_finite_differences(robot):
    """The witness point of each arm's closest pair, reaching out: its Jacobian against moving each joint by
    1e-6 (ours: the long arm's, both arms extended)."""
    m, p = robot
    q = _reaching(m, p)
    eps = 1e-6
    for arm in m.arms:
        r = m.min_distance(q, arm)
        point = r.point_arm
        J = m.point_jacobian(r.geom_arm, point)
        joint = m.geom.geometryObjects[r.geom_arm].parentJoint
        assert joint != 0 and np.abs(J).max() > 1e-3, (arm, r.body_arm)
        M0 = m.data.oMi[joint].copy()
        local = M0.actInv(point)
        for k in range(m.nq):
            dq = np.zeros(m.nq)
            dq[k] = eps
            m.forward(q + dq)
            p1 = m.data.oMi[joint].act(local)
            np.testing.assert_allclose((p1 - point) / eps, J[:, k], atol=1e-4, err_msg=f"{arm} {m.joint_names[k]}")
        m.forward(q)


@pytest.mark.timeout(660)
def test_srdf_regenerates_to_the_committed_file():
    """Ours only (``tools/make_srdf.py``; the four-arm robot's ``onboard robot srdf``: ``test_four_arms.py``)."""
    # 20,000 samples: about a minute alone, over two beside a loaded parallel run (a clean-clone run hit 120 s);
    # the bound only ends a hung tool
    out = subprocess.run(
        [sys.executable, "tools/make_srdf.py", "--check", "--samples", "20000"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_urdf_regenerates_to_the_committed_file(tmp_path):
    """Ours only (``tools/make_urdf.py``)."""
    sys.path.insert(0, str(REPO_ROOT / "tools"))
    import make_urdf

    assert make_urdf.build() == URDF_PATH.read_text()


def test_srdf_disables_adjacent_links_and_the_model_watches_every_other_pair(robot):
    """Every two links a joint connects, both colliding, are disabled in the SRDF; the model's pairs are then
    exactly the others with an arm's link in them (ours: the named adjacent and cross-arm pairs)."""
    m, _ = robot
    urdf = _urdf(m)
    colliding = {ln.get("name") for ln in urdf.iter("link") if ln.find("collision") is not None}
    for j in urdf.findall("joint"):
        pair = frozenset((j.find("parent").get("link"), j.find("child").get("link")))
        if pair <= colliding:
            assert pair in m.disabled_pairs, sorted(pair)
    n = len(m.geom.geometryObjects)
    want = {
        (i, k)
        for i in range(n)
        for k in range(i + 1, n)
        if m.geom_link[i] != m.geom_link[k]
        and frozenset((m.geom_link[i], m.geom_link[k])) not in m.disabled_pairs
        and (m.arm_of_link(m.geom_link[i]) or m.arm_of_link(m.geom_link[k]))
    }
    got = {(p.first, p.second) for p in m.geom.collisionPairs}
    assert got == want
    for arm in m.arms:  # each arm's subset: the pairs with one of its links
        assert set(m.group_pairs[arm]) == {
            k for k, (a, b) in enumerate(m.pair_links) if arm in (m.arm_of_link(a), m.arm_of_link(b))
        }
    if _ours(m):
        ours = RobotModel()
        assert frozenset(("long_arm_upper_arm_link", "long_arm_forearm_link")) in ours.disabled_pairs
        assert frozenset(("long_arm_hand_link", "short_arm_hand_link")) not in ours.disabled_pairs
        assert frozenset(("long_arm_hand_link", "front_flippers_link")) not in ours.disabled_pairs


def _hidden_depth(m, gd: pin.GeometryData, pairs: list[tuple[int, int]], q: np.ndarray) -> tuple[float, tuple, float]:
    """The deepest (most negative) exact distance of ``pairs`` (geometry indices) at ``q``, by coal: (it, its
    links, the pairs' mean distance)."""
    pin.updateGeometryPlacements(m.model, m.data, m.geom, gd, q)
    objs, best, total = m.geom.geometryObjects, (np.inf, ()), 0.0
    for i, k in pairs:
        d = coal.distance(
            objs[i].geometry, gd.oMg[i], objs[k].geometry, gd.oMg[k], coal.DistanceRequest(), coal.DistanceResult()
        )
        total += d
        if d < best[0]:
            best = (d, (m.geom_link[i], m.geom_link[k]))
    return (*best, total / max(1, len(pairs)))


def _hidden_contact(m, p, cfg, tries: int = 1500) -> tuple[float, tuple, np.ndarray | None]:
    """The seeded search of the test below, for each two arms with such pairs between them: from the start
    preset, their joints moved at random, a step kept while ``is_clear`` holds and it brings their disabled
    pairs closer (their mean distance, or the deepest of them); (the deepest contact found, its links,
    where)."""
    n = len(m.geom.geometryObjects)
    arm_of = [m.arm_of_link(link) for link in m.geom_link]
    gd = pin.GeometryData(m.geom)
    rng = np.random.default_rng(0)
    samples = [m.random_q(rng) for _ in range(3)]
    by_arms: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for i in range(n):
        for k in range(i + 1, n):
            if (
                arm_of[i]
                and arm_of[k]
                and arm_of[i] != arm_of[k]
                and frozenset((m.geom_link[i], m.geom_link[k])) in m.disabled_pairs
                and np.ptp([_hidden_depth(m, gd, [(i, k)], q)[0] for q in samples]) > 1e-6
            ):
                by_arms.setdefault(tuple(sorted((arm_of[i], arm_of[k]))), []).append((i, k))
    if _ours(m):
        assert by_arms == {}
    q0 = start_configuration(p, m)
    assert m.is_clear(q0, cfg.d0_m, cfg.ground_d0_m)
    worst: tuple[float, tuple, np.ndarray | None] = (np.inf, (), None)
    for arms, pairs in by_arms.items():
        moved = np.concatenate([m.arm_q_indices[a] for a in arms])
        q, depth = q0.copy(), _hidden_depth(m, gd, pairs, q0)
        for _ in range(tries):
            c = q.copy()
            c[moved] = np.clip(q[moved] + rng.normal(0.0, 0.08, len(moved)), m.lower[moved], m.upper[moved])
            if not m.is_clear(c, cfg.d0_m, cfg.ground_d0_m):
                continue
            dc = _hidden_depth(m, gd, pairs, c)
            if dc[0] < 0.0:
                return (*dc[:2], c)
            if dc[2] < depth[2] or dc[0] < depth[0]:
                q, depth = c, dc
        worst = min(worst, (*depth[:2], q), key=lambda x: x[0])
    return worst


@pytest.mark.parametrize("name", ROBOTS)
def test_no_contact_between_two_arms_is_hidden_by_a_pair_the_srdf_disables(name):
    """Where every watched pair is at d0 or more (the supervisor lets the arms be there), no pair of two arms'
    links that the SRDF disables is in contact: a seeded search (``_hidden_contact``) toward the deepest contact
    of those disabled pairs whose distance the joints change (a rigid pair's is the same everywhere). Ours
    disables none such; Baxter's published SRDF disabled its arms' upper elbow and forearm covers (the tubes)
    against the other arm, and this search found the arms 23-46 mm deep in each other with every watched pair at
    d0: models/baxter/baxter.srdf keeps only the published hand-given pairs within one arm."""
    m, p = load_robot(name)
    depth, links, q = _hidden_contact(m, p, robot_safety(m))
    assert depth >= 0.0, f"{links} {-1e3 * depth:.1f} mm deep, unwatched, at q = {q.round(3).tolist()}"
