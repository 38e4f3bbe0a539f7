"""Mesh collision geometry (issue 15 item 3, model layer): a probe arm whose links are STL meshes written here
(a concave L-shaped link, a convex box jaw, a finely tessellated ball) loads into ``RobotModel`` as convex
covers (onboard/model/meshes.py): each contains its mesh, so every distance is at most the exact mesh distance
(Pinocchio/coal on the meshes themselves), equal for the convex mesh; a large hull is simplified within its
stated margin; the compiled kernels, which take primitives only, step aside for the Python path."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from onboard.model import meshes
from onboard.model.description import RobotDescription
from onboard.model.robot_model import ModelError, RobotModel


def _write_stl(path: Path, triangles: np.ndarray) -> None:
    with open(path, "wb") as f:
        f.write(b"\0" * 80)
        f.write(struct.pack("<I", len(triangles)))
        for tri in triangles:
            f.write(struct.pack("<3f", 0.0, 0.0, 0.0))
            for p in tri:
                f.write(struct.pack("<3f", *p))
            f.write(b"\0\0")


def _box_triangles(lo, hi) -> list[np.ndarray]:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    out = []
    for a, b, c, d in quads:
        out += [np.array([v[a], v[b], v[c]]), np.array([v[a], v[c], v[d]])]
    return out


def _ball_triangles(radius: float, n_lat: int, n_lon: int) -> list[np.ndarray]:
    out = []
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)

    def p(i, j):
        return radius * np.array([np.sin(th[i]) * np.cos(ph[j]), np.sin(th[i]) * np.sin(ph[j]), np.cos(th[i])])

    for i in range(n_lat):
        for j in range(n_lon):
            out += [np.array([p(i, j), p(i + 1, j), p(i + 1, j + 1)]),
                    np.array([p(i, j), p(i + 1, j + 1), p(i, j + 1)])]
    return out


URDF = """<?xml version="1.0"?>
<robot name="meshprobe">
  <link name="world"/>
  <link name="base"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.4 0.2"/></geometry></collision></link>
  <link name="post"><collision><geometry><box size="0.08 0.08 0.8"/></geometry></collision></link>
  <link name="arm_base"/>
  <link name="l1"><collision><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.04" length="0.2"/></geometry>
    </collision></link>
  <link name="l2"><collision><geometry><mesh filename="ell.stl"/></geometry></collision></link>
  <link name="l3"><collision><geometry><mesh filename="meshes/ball.stl" scale="1 1 1"/></geometry></collision></link>
  <link name="tool"/>
  <link name="jaw"><collision><geometry><mesh filename="jaw.stl"/></geometry></collision></link>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="post_mount" type="fixed"><parent link="base"/><child link="post"/><origin xyz="0.45 0 0.6"/></joint>
  <joint name="arm_mount" type="fixed"><parent link="base"/><child link="arm_base"/><origin xyz="0 0 0.2"/></joint>
  <joint name="j1" type="revolute"><parent link="arm_base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0.3"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.1 0 0"/></joint>
  <joint name="grip" type="prismatic"><parent link="tool"/><child link="jaw"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="5" velocity="0.1"/></joint>
</robot>
"""

SRDF = """<?xml version="1.0"?>
<robot name="meshprobe">
  <group name="arm"><chain base_link="arm_base" tip_link="tool"/></group>
  <group name="hand"><joint name="grip"/></group>
  <end_effector name="hand" parent_link="tool" group="hand" parent_group="arm"/>
  <disable_collisions link1="base" link2="l1" reason="Adjacent"/>
  <disable_collisions link1="l1" link2="l2" reason="Adjacent"/>
  <disable_collisions link1="l2" link2="l3" reason="Adjacent"/>
  <disable_collisions link1="l3" link2="jaw" reason="Adjacent"/>
</robot>
"""


class _Robot:
    arms: tuple = ()
    base = "fixed"
    flippers: tuple = ()
    tracks: tuple = ()


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshprobe")
    # an L: a bar up from the joint, then a bar out along x (concave: its hull cuts the inner corner)
    _write_stl(d / "ell.stl", np.array(_box_triangles([-0.03, -0.03, 0.0], [0.03, 0.03, 0.33])
                                       + _box_triangles([-0.03, -0.03, 0.27], [0.3, 0.03, 0.33])))
    (d / "meshes").mkdir()
    _write_stl(d / "meshes" / "ball.stl", np.array(_ball_triangles(0.06, 40, 80)))   # 3,200 facets
    _write_stl(d / "jaw.stl", np.array(_box_triangles([0.0, -0.01, -0.02], [0.06, 0.01, 0.02])))
    (d / "r.urdf").write_text(URDF)
    (d / "r.srdf").write_text(SRDF)
    desc = RobotDescription.load(d / "r.urdf", d / "r.srdf", _Robot())
    return d, RobotModel(d / "r.urdf", d / "r.srdf", description=desc)


def _exact(d: Path):
    """The meshes themselves (coal BVHs), as Pinocchio loads them, and every pair of different links."""
    model = pin.buildModelFromUrdf(str(d / "r.urdf"))
    geom = pin.buildGeomFromUrdf(model, str(d / "r.urdf"), pin.GeometryType.COLLISION, package_dirs=[str(d)])
    link = [model.frames[g.parentFrame].name for g in geom.geometryObjects]
    return model, geom, link


def _inside(points: np.ndarray, shape) -> bool:
    """Every point on the inner side of every face plane n . x + offset <= 0 of the convex shape (coal's
    convention; within 1e-7 m)."""
    normals = np.array([np.asarray(n) for n in shape.normals()]).reshape(-1, 3)
    offsets = np.array([float(o) for o in shape.offsets()])
    assert len(normals) >= 4
    return bool((points @ normals.T + offsets[None, :] <= 1e-7).all())


def test_each_mesh_becomes_a_convex_cover_that_contains_it(probe):
    import coal

    d, m = probe
    _, geom, link = _exact(d)
    covers = {link[k]: m.mesh_covers[g.name] for k, g in enumerate(geom.geometryObjects) if g.name in m.mesh_covers}
    assert set(covers) == {"l2", "l3", "jaw"}
    for k, g in enumerate(geom.geometryObjects):
        if link[k] in covers:
            shape = m.geom.geometryObjects[k].geometry
            assert isinstance(shape, coal.ConvexBase)
            assert _inside(meshes.mesh_vertices(g.geometry), shape), link[k]
    # the L's hull: the 4 foot corners, the 4 of the top face (it spans both bars), the 2 outer ones below the arm
    assert covers["l2"].hull_vertices == 10 and covers["l2"].margin_m == 0.0
    assert covers["jaw"].hull_vertices == 8 and covers["jaw"].margin_m == 0.0
    ball = covers["l3"]
    assert ball.mesh_vertices > meshes.MAX_HULL_VERTICES
    assert ball.hull_vertices <= meshes.MAX_HULL_VERTICES and 0.0 < ball.margin_m <= meshes.MAX_MARGIN_M


def test_distances_never_exceed_the_exact_mesh_distances_and_equal_them_for_a_convex_mesh(probe):
    d, m = probe
    model, geom, link = _exact(d)
    assert link == [x for x in m.geom_link if x != "ground"]          # the same objects, ground last in ours
    pairs = []
    for k, p in enumerate(m.geom.collisionPairs):
        a, b = m.geom_link[p.first], m.geom_link[p.second]
        if "ground" in (a, b):
            continue
        pairs.append(k)
        geom.addCollisionPair(pin.CollisionPair(p.first, p.second))   # the same objects, in the same order
    assert any({"post"} & {m.geom_link[m.geom.collisionPairs[k].first], m.geom_link[m.geom.collisionPairs[k].second]}
               for k in pairs)
    data, gdata = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(3)
    seen_jaw_post = 0
    for _ in range(200):
        q = m.random_q(rng)
        ours = m.group_distances(q, "arm")
        pin.computeDistances(model, data, geom, gdata, q)
        exact = np.array([r.min_distance for r in gdata.distanceResults])
        by_k = dict(zip(m.group_pairs["arm"], ours, strict=True))
        for n, k in enumerate(pairs):
            if k not in by_k or not np.isfinite(by_k[k]):
                continue
            a, b = m.geom_link[m.geom.collisionPairs[k].first], m.geom_link[m.geom.collisionPairs[k].second]
            assert by_k[k] <= exact[n] + 1e-6, (a, b, by_k[k], exact[n])
            if {a, b} == {"jaw", "post"} and exact[n] > 1e-3:   # a box mesh is its own hull
                assert by_k[k] == pytest.approx(exact[n], abs=1e-5)
                seen_jaw_post += 1
    assert seen_jaw_post > 50


def test_the_compiled_kernels_take_the_convex_covers_and_agree_with_the_python_paths(probe):
    """The kernel builds each cover's hull from its vertices (vk_set_convex): the supervisor's compiled measure
    and the planner's compiled clearance check answer as the Python paths do at 300 seeded configurations
    (distances within 1e-6 m: GJK on the same hulls; the same near pairs; the same verdicts)."""
    import dataclasses

    from onboard.model.collision_check import CompiledClearanceCheck, PythonClearanceCheck, clearance_check
    from onboard.model.native.build import load_kernel
    from onboard.safety.config import SafetyConfig
    from onboard.safety.self_collision import SelfCollision, compiled_measure

    if load_kernel() is None:
        pytest.skip("no C++ compiler here: the kernel is not built (the Python paths are used and tested)")
    _, m = probe
    assert compiled_measure(m) is not None
    fast = clearance_check(m)
    assert isinstance(fast, CompiledClearanceCheck)
    slow = PythonClearanceCheck(m)
    cfg = dataclasses.replace(SafetyConfig(), collision_watch_m=0.3)
    comp, py = SelfCollision(m, cfg, 0.005, compiled=True), SelfCollision(m, cfg, 0.005, compiled=False)
    rng = np.random.default_rng(21)
    verdicts = set()
    for _ in range(300):
        q = m.random_q(rng)
        a, b = comp.measure(q), py.measure(q)
        assert set(a.near) == set(b.near)
        for k in a.near:
            assert a.near[k].distance_m == pytest.approx(b.near[k].distance_m, abs=1e-6)
        for arm in m.arms:
            assert a.robot[arm].distance_m == pytest.approx(b.robot[arm].distance_m, abs=1e-6)
        for margins in ((0.05, 0.02), (0.005, 0.005)):
            v = fast.use(*margins).is_valid(q)
            assert v == slow.use(*margins).is_valid(q)
            verdicts.add(v)
    assert verdicts == {True, False}        # both answers seen: the comparison is not vacuous


def test_a_flat_mesh_is_refused_with_the_link_named(tmp_path):
    tri = np.array([[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]]], float)
    _write_stl(tmp_path / "ell.stl", tri)
    _write_stl(tmp_path / "jaw.stl", np.array(_box_triangles([0, 0, 0], [0.01, 0.01, 0.01])))
    (tmp_path / "meshes").mkdir()
    _write_stl(tmp_path / "meshes" / "ball.stl", np.array(_ball_triangles(0.05, 6, 8)))
    (tmp_path / "r.urdf").write_text(URDF)
    (tmp_path / "r.srdf").write_text(SRDF)
    desc = RobotDescription.load(tmp_path / "r.urdf", tmp_path / "r.srdf", _Robot())
    with pytest.raises(ModelError, match=r"collision mesh of l2: .*flat"):
        RobotModel(tmp_path / "r.urdf", tmp_path / "r.srdf", description=desc)
