"""Mesh collision geometry (STL, OBJ, DAE: what Pinocchio's loader, assimp, reads) as convex covers.

A robot description taken as published comes with mesh collision geometry. The supervisor does not use the
meshes themselves but each mesh's **convex hull** (coal's qhull, ``BVHModel.buildConvexHull``):

- a hull contains its mesh, so every distance to it is at most the distance to the mesh: conservative, the
  arms stop early rather than late, by at most the mesh's concavity;
- coal's distance between convex shapes is GJK on support points (microseconds), between triangle meshes a
  BVH traversal (measured for issue 15 on public mobile dual-arm descriptions: 38 ms and 707 ms per
  configuration for all pairs as BVHs, 0.17 ms and 13 ms as hulls);
- a hull has a vertex set to bound with spheres and capsules, as the primitives have (``robot_model.py``).

A hull with more than ``max_vertices`` vertices (a finely tessellated mesh: one published mesh kept 33k) is
simplified, still conservatively: every hull vertex is replaced by the 8 corners of its cell in a grid of
``cell`` = (largest hull extent) / ``GRID_CELLS``; the hull of those corners contains every cell of a vertex,
so it contains the mesh, and it lies within ``cell * sqrt(3)`` of the original hull (stated as the cover's
margin). The grids are tried from fine to coarse until the vertex count fits; a grid whose margin would exceed
``MAX_MARGIN_M`` is not tried, and the last one tried is kept (then with more vertices), its margin reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np

MAX_HULL_VERTICES = 256
GRID_CELLS = (64, 32, 16, 8)     # tried from fine to coarse until the hull fits MAX_HULL_VERTICES
MAX_MARGIN_M = 0.05


class MeshError(ValueError):
    """A mesh that cannot be covered (no vertices, flat, qhull failed); the message names it."""


@dataclass(frozen=True)
class MeshCover:
    shape: coal.ConvexBase
    mesh_vertices: int
    hull_vertices: int
    margin_m: float          # how far the cover may reach beyond the mesh's own hull (0: the hull itself)


def mesh_vertices(bvh: coal.CollisionGeometry) -> np.ndarray:
    """(n, 3) vertices of a coal BVH model, in its own frame (the mesh file's, scaled)."""
    pts = np.array([np.asarray(v, dtype=float) for v in bvh.vertices()], dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        raise MeshError("the mesh has no vertices")
    return pts


def convex_points(shape: coal.ConvexBase) -> np.ndarray:
    return np.array([np.asarray(p, dtype=float) for p in shape.points()], dtype=float).reshape(-1, 3)


def _hull(points: np.ndarray, what: str) -> coal.ConvexBase:
    extent = points.max(axis=0) - points.min(axis=0)
    if np.sort(extent)[0] <= 1e-9 * max(1.0, float(extent.max())):
        raise MeshError(f"{what}: the mesh is flat (extent {extent.round(6).tolist()} m): no volume to cover")
    try:
        vec = coal.StdVec_Vec3s()
        for p in points:
            vec.append(np.ascontiguousarray(p, dtype=float))
        return coal.Convex.convexHull(vec, False, "Qt")
    except Exception as e:  # noqa: BLE001 - qhull's errors come through as several types
        raise MeshError(f"{what}: qhull failed: {e}") from e


def cover(points: np.ndarray, what: str = "mesh", max_vertices: int = MAX_HULL_VERTICES) -> MeshCover:
    """The convex cover of a point set (a mesh's vertices): its hull, simplified as the module says when it
    has more than ``max_vertices`` vertices."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) < 4 or not np.isfinite(points).all():
        raise MeshError(f"{what}: {len(points)} vertices (finite ones needed, at least 4)")
    hull = _hull(points, what)
    n = hull.num_points
    if n <= max_vertices:
        return MeshCover(hull, len(points), n, 0.0)
    hp = convex_points(hull)
    size = float((hp.max(axis=0) - hp.min(axis=0)).max())
    best: MeshCover | None = None
    for cells in GRID_CELLS:
        cell = size / cells
        margin = cell * math.sqrt(3.0)
        if margin > MAX_MARGIN_M and best is not None:
            break
        base = np.floor(hp / cell)
        corners = np.unique(np.concatenate([(base + np.array(o)) * cell
                                            for o in np.ndindex(2, 2, 2)]), axis=0)
        simple = _hull(corners, what)
        best = MeshCover(simple, len(points), simple.num_points, margin)
        if simple.num_points <= max_vertices:
            break
    assert best is not None
    return best


def containing_cylinder_of_points(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(unit axis, half length H, radius rho) of a cylinder centred on the origin of the points' frame that
    contains them all: the axis along their principal direction, H the largest |p . axis|, rho the largest
    distance from the axis."""
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    axis = vt[0] / np.linalg.norm(vt[0])
    along = points @ axis
    radial = np.linalg.norm(points - np.outer(along, axis), axis=1)
    return axis, float(np.abs(along).max()), float(radial.max())


# ---------------------------------------------------------------------------- concave meshes: convex parts
# A hull fills a mesh's concavities: Baxter's torso mesh is 9.7 cm from its tucked shoulder, its hull overlaps
# it by 6.8 cm (tests/test_model_public_robot.py), so the robot's own presets read as collisions. For a link
# named in [robot].decompose_meshes the mesh is cut into convex parts by CoACD (approximate convex
# decomposition, Wei et al. 2022, the `coacd` package), then made conservative again: each mesh triangle is
# given to the part nearest its centroid and the part's cover is the hull of the part's points plus those of its
# triangles' vertices. A triangle lies in the hull of its three vertices, so every triangle lies in one cover:
# the union of the covers contains the mesh's surface, and no distance to it exceeds the distance to the mesh
# (coal measures meshes by their surface too). CoACD takes minutes on a large mesh: its parts are kept in a
# folder (the robot's, e.g. models/baxter/mesh_parts, or ~/.cache/dualarm-teleop/mesh-parts), keyed by a hash
# of the mesh and the settings, and recomputed when the mesh changes.
DECOMPOSITION = {"threshold": 0.1, "max_convex_hull": 8, "preprocess_resolution": 30, "resolution": 1000,
                 "mcts_iterations": 60, "mcts_nodes": 10, "seed": 0}


def mesh_triangles(bvh: coal.CollisionGeometry) -> np.ndarray:
    """(m, 3) vertex indices of a coal BVH model's triangles."""
    tris = [bvh.tri_indices(i) for i in range(bvh.num_tris)]
    return np.array([[t[0], t[1], t[2]] for t in tris], dtype=np.int64).reshape(-1, 3)


def decomposition_key(points: np.ndarray, tris: np.ndarray) -> str:
    import hashlib

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(tris, dtype=np.int64).tobytes())
    h.update(repr(sorted(DECOMPOSITION.items())).encode())
    return h.hexdigest()[:24]


def convex_parts(points: np.ndarray, tris: np.ndarray, what: str, folders: list) -> tuple[list[np.ndarray], str]:
    """CoACD's parts (point sets) of a mesh and where they came from: read from the first of ``folders``
    that has this mesh's key, else computed and written to the first folder that can be written."""
    from pathlib import Path

    key = decomposition_key(points, tris)
    for d in folders:
        f = Path(d) / f"{key}.npz"
        if f.exists():
            with np.load(f) as z:
                return [z[k] for k in sorted(z.files, key=lambda s: int(s.split("_")[1]))], str(f)
    try:
        import coacd
    except ImportError as e:
        raise MeshError(f"{what}: decomposing needs the coacd package (pip install coacd)") from e
    coacd.set_log_level("error")
    parts = [np.asarray(p[0], dtype=float) for p in coacd.run_coacd(coacd.Mesh(points, tris), **DECOMPOSITION)]
    if not parts:
        raise MeshError(f"{what}: CoACD returned no part")
    for d in folders:
        try:
            Path(d).mkdir(parents=True, exist_ok=True)
            tmp = Path(d) / f".{key}.tmp.npz"
            np.savez(tmp, **{f"part_{i}": p for i, p in enumerate(parts)})
            tmp.replace(Path(d) / f"{key}.npz")
            return parts, f"computed, kept in {Path(d) / f'{key}.npz'}"
        except OSError:
            continue
    return parts, "computed (no folder could keep it)"


def decomposed_covers(points: np.ndarray, tris: np.ndarray, parts: list[np.ndarray], what: str,
                      max_vertices: int = MAX_HULL_VERTICES) -> list[MeshCover]:
    """Conservative convex covers from approximate parts (see above): every triangle of the mesh lies in the
    cover of the part nearest its centroid."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    tris = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
    hulls = [_hull(np.asarray(p, dtype=float).reshape(-1, 3), f"{what} part {i}") for i, p in enumerate(parts)]
    centroids = points[tris].mean(axis=1)
    violation = np.empty((len(hulls), len(tris)))
    for i, h in enumerate(hulls):
        normals = np.array([np.asarray(n) for n in h.normals()]).reshape(-1, 3)
        offsets = np.array([float(o) for o in h.offsets()])
        violation[i] = np.max(centroids @ normals.T + offsets[None, :], axis=1)   # <= 0 inside
    owner = np.argmin(violation, axis=0)
    covers = []
    for i, h in enumerate(hulls):
        own = points[np.unique(tris[owner == i])] if np.any(owner == i) else np.empty((0, 3))
        pts = np.concatenate([convex_points(h), own])
        c = cover(pts, f"{what} part {i}", max_vertices)
        covers.append(MeshCover(c.shape, int(len(own)), c.hull_vertices, c.margin_m))
    return covers
