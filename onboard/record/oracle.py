"""Independent geometry oracle: exhaustive distances on the URDF's own collision geometry.

``onboard log check`` and the tests' oracles recompute geometry by this path so that a bug in
:class:`onboard.model.robot_model.RobotModel` (its capsule cover, its sphere-bound pruning, the SRDF's disabled
pairs, its snapshot caches) cannot hide itself (shared/DESIGN.md, "One geometry evaluation per configuration").
Nothing here imports ``onboard.model``; the SRDF is never read (a caller may pass the pairs a robot's maker
states touch by design, e.g. a published SRDF's hand-given "User" pairs: never the computed ones).

What it computes, from the URDF text alone:

- **Geometry**: every ``<collision>`` element as the URDF gives it (cylinders stay cylinders, boxes boxes,
  spheres spheres, meshes triangle meshes: coal's BVH distance, no hull), loaded with ``pin.buildGeomFromUrdf``
  on the full model (the continuous track joints included, at angle 0: the sprockets are cylinders on their own
  axis, so the angle changes no distance).
- **Pairs**: every pair of collision objects, minus the ones that cannot be meaningful. The exclusion rule,
  derived from the kinematic tree only:

  1. *rigidly attached*: both objects move with the same joint (their links are joined by fixed joints only,
     which Pinocchio merges into one body; e.g. the chassis and the track modules, a hand and its tool frame);
  2. *adjacent*: the two bodies are joined by exactly one moving joint (parent and child in the tree), whose
     geometry meets at the joint axis by construction (a hub inside its parent link, a sprocket in its
     track module, a flipper axle in the chassis);
  3. *permanent contact*: nothing else. Every remaining pair is at least two moving joints apart and can
     separate; pairs that touch at some configuration are exactly what must be reported.

  No pair is dropped because it "is never closer than" some distance (the SRDF's pruning): that claim is what
  this oracle tests.
- **Arms**: the links of arm ``a`` are the subtree below its base link, the first link of its SRDF group's
  chain (the project robot's: :func:`project_arms`, from its SRDF as plain XML). An arm's pairs are the
  non-excluded pairs with at least one object on that arm: the other arm, the base, tracks, flippers and its
  own far links.
- **Ground**: the plane the robot stands on, ``z = z_ground`` in the root frame, with ``z_ground`` the lowest
  point of the root body's collision geometry at rest (the track modules' undersides: 0 m here). The ground
  distance of a collision object is its lowest point's height above that plane, in closed form per primitive
  (box: lowest corner; cylinder: centre - |a_z| h - r sqrt(1 - a_z^2); sphere: centre - r), without coal.
- **Walled points**: tool frames ``<arm>_tool`` in ``<arm>_base`` coordinates, by ``pin.framesForwardKinematics``.
- **Joint limits**: position and velocity, read from the URDF XML directly (not through Pinocchio).

Exhaustive means exhaustive: one ``pin.computeDistances`` over every active pair per configuration (427 pairs,
about 1 ms on this robot), with GJK started from coal's default guess every time so a distance depends only on
``q``, and GJK/EPA run to :data:`GJK_TOLERANCE_M` (1 nm) instead of coal's default 1 um.
"""

from __future__ import annotations

import math
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

MODELS = Path(__file__).resolve().parents[2] / "models"
GROUND = "ground"
# GJK/EPA stopping tolerance of the oracle (coal's default, used by the product, is 1e-6 m: a product distance
# may exceed the true one by about that much where the closest points lie on a cylinder's side)
GJK_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class OracleJointLimit:
    lower: float        # rad or m; -inf for continuous joints
    upper: float
    velocity: float     # rad/s or m/s; inf if the URDF gives none
    kind: str           # revolute, prismatic, continuous


@dataclass(frozen=True)
class PairDistance:
    distance_m: float
    pair: tuple[str, str]   # (link on the arm, other link or "ground")


def urdf_joint_limits(urdf_text: str) -> dict[str, OracleJointLimit]:
    """Position and velocity limits of every moving joint, from the URDF XML."""
    out = {}
    for j in ET.fromstring(urdf_text).findall("joint"):
        kind = j.get("type")
        if kind not in ("revolute", "prismatic", "continuous"):
            continue
        lim = j.find("limit")
        vel = float(lim.get("velocity")) if lim is not None and lim.get("velocity") is not None else math.inf
        if kind == "continuous" or lim is None:
            out[j.get("name")] = OracleJointLimit(-math.inf, math.inf, vel, kind)
        else:
            out[j.get("name")] = OracleJointLimit(float(lim.get("lower", "0")), float(lim.get("upper", "0")),
                                                  vel, kind)
    return out


def _lowest_point_z(shape: coal.CollisionGeometry, placement: pin.SE3) -> float:
    """Height of the lowest point of a primitive at ``placement`` (root frame), in closed form."""
    R, c = placement.rotation, placement.translation
    if isinstance(shape, coal.Sphere):
        return float(c[2] - shape.radius)
    if isinstance(shape, coal.Box):
        # support point in -z: c - sum_k |R[2, k]| h_k
        return float(c[2] - np.abs(R[2]) @ np.asarray(shape.halfSide))
    if isinstance(shape, coal.Cylinder):
        az = abs(float(R[2, 2]))     # z component of the cylinder axis
        return float(c[2] - az * shape.halfLength - shape.radius * math.sqrt(max(0.0, 1.0 - az * az)))
    if isinstance(shape, coal.Capsule):
        return float(c[2] - abs(float(R[2, 2])) * shape.halfLength - shape.radius)
    if isinstance(shape, coal.BVHModelBase):
        v = _mesh_vertices(shape)
        return float(np.min(v @ np.asarray(R)[2] + c[2]))
    raise ValueError(f"oracle: no lowest point for collision shape {type(shape).__name__}")


def _mesh_vertices(shape: coal.CollisionGeometry) -> np.ndarray:
    return np.array([np.asarray(v, dtype=float) for v in shape.vertices()], dtype=float).reshape(-1, 3)


# SRDF reasons that state a maker's "these touch by design" (not a computed claim the oracle should test)
GIVEN_REASONS = ("User", "Default", "Gripper")


def srdf_arms(srdf_text: str, arms: Sequence[str]) -> tuple[dict[str, str], dict[str, str], list[tuple[str, str]]]:
    """From an SRDF's text: each of ``arms``' base and tool links (its group's ``<chain>``), and the pairs
    disabled with a reason of :data:`GIVEN_REASONS`. Plain XML, not ``onboard.model``."""
    root = ET.fromstring(srdf_text)
    bases, tools = {}, {}
    for g in root.findall("group"):
        c = g.find("chain")
        if g.get("name") in arms and c is not None:
            bases[g.get("name")], tools[g.get("name")] = c.get("base_link"), c.get("tip_link")
    given = [(dc.get("link1"), dc.get("link2")) for dc in root.iter("disable_collisions")
             if dc.get("reason") in GIVEN_REASONS]
    return bases, tools, given


def _default_urdf() -> Path:
    from onboard.config import default_value

    return MODELS / default_value("model", "urdf")


def project_arms() -> tuple[dict[str, str], dict[str, str]]:
    """The project robot's arms (``[robot].arms`` of ``models/default.toml``): each one's base and tool link, from
    the chains of its SRDF (plain XML, as :func:`srdf_arms`)."""
    from onboard.config import default_value

    bases, tools, _ = srdf_arms((MODELS / default_value("model", "srdf")).read_text(), default_value("robot", "arms"))
    return bases, tools


class GeometryOracle:
    """Exhaustive distances on the URDF's own geometry (see module docstring).

    ``urdf_path``: load the file itself (its meshes found beside it or as ``package://``; ``urdf_text`` is then
    read from it). ``tool_frames``: each arm's walled tool frame (default ``<arm>_tool``). ``excluded_link_pairs``:
    link pairs the robot's maker states may touch by design (an SRDF's hand-given pairs, e.g. reason "User"): not
    measured. Computed pairs (adjacent, never, ...) are claims this oracle tests, so they are never passed here.
    """

    def __init__(self, urdf_text: str | None = None, arm_base_links: Mapping[str, str] | None = None, *,
                 urdf_path: str | Path | None = None, tool_frames: Mapping[str, str] | None = None,
                 excluded_link_pairs: Sequence[tuple[str, str]] = ()) -> None:
        if urdf_path is not None:
            from onboard.config import mesh_package_dirs

            self.urdf_text = Path(urdf_path).read_text()
            self.model = pin.buildModelFromUrdf(str(urdf_path))
            self.geom = pin.buildGeomFromUrdf(self.model, str(urdf_path), pin.GeometryType.COLLISION,
                                              package_dirs=mesh_package_dirs(urdf_path))
        else:   # a URDF's text (e.g. from a log): package:// meshes are found in the package folders
            from onboard.config import package_dirs

            self.urdf_text = _default_urdf().read_text() if urdf_text is None else urdf_text
            with tempfile.TemporaryDirectory(prefix="oracle-") as d:
                path = Path(d) / "robot.urdf"
                path.write_text(self.urdf_text)
                self.model = pin.buildModelFromUrdf(str(path))
                self.geom = pin.buildGeomFromUrdf(self.model, str(path), pin.GeometryType.COLLISION,
                                                  package_dirs=[str(p) for p in package_dirs()])
        self._given = {frozenset(p) for p in excluded_link_pairs}
        self.data = self.model.createData()
        self.limits = urdf_joint_limits(self.urdf_text)
        self.joint_names = tuple(n for n in self.model.names[1:])
        self._idx_q = {n: self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names}
        self._nq_joint = {n: self.model.joints[self.model.getJointId(n)].nq for n in self.joint_names}
        self.frame_id = {f.name: i for i, f in enumerate(self.model.frames)}
        objs = self.geom.geometryObjects
        self.obj_link = [self.model.frames[g.parentFrame].name for g in objs]
        self.obj_joint = [int(g.parentJoint) for g in objs]
        if arm_base_links is None:    # the project robot's arms, and its tool frames unless given
            bases, own_tools = project_arms()
            tool_frames = own_tools if tool_frames is None else tool_frames
        else:
            bases = dict(arm_base_links)
        self.arms = tuple(bases)
        self.arm_base = dict(bases)
        self.tool_frames = dict(tool_frames) if tool_frames is not None else {a: f"{a}_tool" for a in self.arms}
        # an arm's links: every body frame whose chain of parent frames passes through the arm's base link
        self.arm_of_link: dict[str, str] = {}
        for f in self.model.frames:
            k = self.frame_id[f.name]
            while True:
                name = self.model.frames[k].name
                arm = next((a for a, b in bases.items() if b == name), None)
                if arm is not None:
                    self.arm_of_link[f.name] = arm
                    break
                parent = self.model.frames[k].parentFrame
                if parent == k or k == 0:
                    break
                k = parent
        for a, b in bases.items():
            if b not in self.frame_id:
                raise ValueError(f"oracle: arm {a}'s base link {b!r} is not in the URDF")
        self.excluded: list[tuple[str, str, str]] = []   # (link, link, reason), for the record
        pairs = []
        n = len(objs)
        for i in range(n):
            for j in range(i + 1, n):
                reason = self._exclusion(i, j)
                if reason:
                    self.excluded.append((self.obj_link[i], self.obj_link[j], reason))
                    continue
                if self.arm_of_link.get(self.obj_link[i]) is None and self.arm_of_link.get(self.obj_link[j]) is None:
                    continue   # neither object on an arm: not an arm distance
                pairs.append((i, j))
        for i, j in pairs:
            self.geom.addCollisionPair(pin.CollisionPair(i, j))
        self.pairs = pairs
        self.gdata = self.geom.createData()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for k in range(len(pairs)):
                req = self.gdata.distanceRequests[k]
                req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
                req.enable_cached_gjk_guess = False
                req.gjk_tolerance = GJK_TOLERANCE_M
                req.epa_tolerance = GJK_TOLERANCE_M
                req.gjk_max_iterations = 1000
        self.pair_arms = [{self.arm_of_link.get(self.obj_link[i]), self.arm_of_link.get(self.obj_link[j])} - {None}
                          for i, j in pairs]
        self.arm_objs = {a: [k for k in range(n) if self.arm_of_link.get(self.obj_link[k]) == a]
                         for a in self.arms}
        # the ground: lowest point of the root body's geometry at rest
        q0 = pin.neutral(self.model)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, q0)
        root = [k for k in range(n) if self.obj_joint[k] == 0]
        self.ground_z = (min(_lowest_point_z(objs[k].geometry, self.gdata.oMg[k]) for k in root)
                         if root else 0.0)
        self._build_ground_tables()

    def _build_ground_tables(self) -> None:
        """Per arm object: parent joint, placement in it, and the shape's support numbers, so that the lowest
        point of every arm object is one vectorised expression (the same closed forms as _lowest_point_z)."""
        objs = self.geom.geometryObjects
        ks = [k for a in self.arms for k in self.arm_objs[a]]
        self._g_k = np.array(ks, dtype=int)
        self._g_arm = np.array([self.arm_of_link[self.obj_link[k]] for k in ks])
        self._g_joint = np.array([self.obj_joint[k] for k in ks], dtype=int)
        self._g_joints = sorted(set(self._g_joint.tolist()))
        self._g_R = np.array([np.asarray(objs[k].placement.rotation) for k in ks])
        self._g_t = np.array([np.asarray(objs[k].placement.translation) for k in ks])
        # lowest z = c_z - |R[2]| . box_half  - |a_z| h - r sqrt(1 - a_z^2) (cylinder) - r (sphere, capsule)
        box, h, r_side, r_all = [], [], [], []
        for k in ks:
            g = objs[k].geometry
            if isinstance(g, coal.Box):
                box.append(np.asarray(g.halfSide, dtype=float)), h.append(0.0), r_side.append(0.0), r_all.append(0.0)
            elif isinstance(g, coal.Cylinder):
                box.append(np.zeros(3)), h.append(g.halfLength), r_side.append(g.radius), r_all.append(0.0)
            elif isinstance(g, coal.Capsule):
                box.append(np.zeros(3)), h.append(g.halfLength), r_side.append(0.0), r_all.append(g.radius)
            elif isinstance(g, coal.Sphere):
                box.append(np.zeros(3)), h.append(0.0), r_side.append(0.0), r_all.append(g.radius)
            elif isinstance(g, coal.BVHModelBase):   # a mesh: its lowest vertex (below, per configuration)
                box.append(np.zeros(3)), h.append(0.0), r_side.append(0.0), r_all.append(0.0)
            else:
                raise ValueError(f"oracle: no lowest point for collision shape {type(g).__name__}")
        self._g_box, self._g_h = np.array(box), np.array(h)
        self._g_rside, self._g_rall = np.array(r_side), np.array(r_all)
        self._g_mesh = [(n, _mesh_vertices(objs[k].geometry)) for n, k in enumerate(ks)
                        if isinstance(objs[k].geometry, coal.BVHModelBase)]

    def _exclusion(self, i: int, j: int) -> str:
        ji, jj = self.obj_joint[i], self.obj_joint[j]
        if ji == jj:
            return "rigidly attached"
        if self.model.parents[ji] == jj or self.model.parents[jj] == ji:
            return "adjacent"
        if frozenset((self.obj_link[i], self.obj_link[j])) in self._given:
            return "touch by design (the maker's)"
        return ""

    # ------------------------------------------------------------------ configurations
    def q(self, values: Mapping[str, float] | None = None, names: Sequence[str] | None = None,
          positions: Sequence[float | None] | None = None) -> np.ndarray:
        """Full Pinocchio configuration from named joint positions (unknown names ignored, missing joints at 0,
        continuous joints at angle 0 unless given)."""
        q = pin.neutral(self.model)
        items = list(values.items()) if values is not None else []
        if names is not None and positions is not None:
            items += [(n, p) for n, p in zip(names, positions, strict=False) if p is not None]
        for name, v in items:
            i = self._idx_q.get(name)
            if i is None:
                continue
            if self._nq_joint[name] == 2:
                q[i], q[i + 1] = math.cos(v), math.sin(v)
            else:
                q[i] = float(v)
        return q

    def q_from_vector(self, joint_names: Sequence[str], values: np.ndarray) -> np.ndarray:
        return self.q(names=joint_names, positions=[float(v) for v in values])

    # ------------------------------------------------------------------ distances
    def pair_distances(self, q: np.ndarray) -> list[tuple[float, str, str, set[str]]]:
        """Every active pair: (distance, link i, link j, arms involved)."""
        pin.computeDistances(self.model, self.data, self.geom, self.gdata, q)
        out = []
        for k, (i, j) in enumerate(self.pairs):
            out.append((float(self.gdata.distanceResults[k].min_distance), self.obj_link[i], self.obj_link[j],
                        self.pair_arms[k]))
        return out

    def arm_distances(self, q: np.ndarray) -> dict[str, PairDistance]:
        """Per arm: the smallest distance to everything else (other arm, base, tracks, flippers, own far
        links) and its pair, arm link first."""
        best: dict[str, PairDistance] = {a: PairDistance(math.inf, ("", "")) for a in self.arms}
        for d, li, lj, arms in self.pair_distances(q):
            if not math.isfinite(d) and not math.isnan(d):
                continue
            for a in arms:
                if d < best[a].distance_m or math.isnan(d):
                    pair = (li, lj) if self.arm_of_link.get(li) == a else (lj, li)
                    best[a] = PairDistance(d, pair)
        return best

    def object_heights(self, q: np.ndarray | None = None) -> np.ndarray:
        """Height above the ground of every arm object's lowest point (order: ``self._g_k``), vectorised.
        ``q=None``: at the joint placements of the last FK (e.g. :meth:`closest_pair`)."""
        if q is not None:
            pin.forwardKinematics(self.model, self.data, q)
        Rj = {j: np.asarray(self.data.oMi[j].rotation) for j in self._g_joints}
        tj = {j: np.asarray(self.data.oMi[j].translation) for j in self._g_joints}
        R_par = np.array([Rj[j] for j in self._g_joint])
        t_par = np.array([tj[j] for j in self._g_joint])
        R = np.einsum("nij,njk->nik", R_par, self._g_R)
        c = t_par + np.einsum("nij,nj->ni", R_par, self._g_t)
        az = np.abs(R[:, 2, 2])
        low = (c[:, 2] - np.einsum("nk,nk->n", np.abs(R[:, 2, :]), self._g_box) - az * self._g_h
               - self._g_rside * np.sqrt(np.maximum(0.0, 1.0 - az * az)) - self._g_rall)
        for n, v in self._g_mesh:
            low[n] = float(np.min(v @ R[n, 2] + c[n, 2]))
        return low - self.ground_z

    def ground_distances(self, q: np.ndarray | None = None) -> dict[str, PairDistance]:
        """Per arm: the height of its lowest collision object above the ground plane, and that link."""
        z = self.object_heights(q)
        out = {}
        for a in self.arms:
            sel = np.flatnonzero(self._g_arm == a)
            i = sel[int(np.argmin(z[sel]))] if not np.any(np.isnan(z[sel])) else sel[int(np.argmax(np.isnan(z[sel])))]
            out[a] = PairDistance(float(z[i]), (self.obj_link[int(self._g_k[i])], GROUND))
        return out

    def closest_pair(self, q: np.ndarray) -> tuple[float, int]:
        """(distance, pair index) of the closest pair over every arm pair: one exhaustive computeDistances
        (whose result is the argmin), one result read. The joint placements of ``q`` stay in ``self.data``."""
        k = int(pin.computeDistances(self.model, self.data, self.geom, self.gdata, q))
        return float(self.gdata.distanceResults[k].min_distance), k

    def distance_array(self) -> np.ndarray:
        """Every pair's distance from the last :meth:`closest_pair` / :meth:`pair_distances` call."""
        return np.array([r.min_distance for r in self.gdata.distanceResults])

    def pair_links(self, k: int) -> tuple[str, str]:
        i, j = self.pairs[k]
        return self.obj_link[i], self.obj_link[j]

    # ------------------------------------------------------------------ frames
    def frame_in(self, q: np.ndarray, frame: str, base: str) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        b, f = self.data.oMf[self.frame_id[base]], self.data.oMf[self.frame_id[frame]]
        return b.rotation.T @ (f.translation - b.translation)

    def walled_points(self, q: np.ndarray, extra_frames: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Tool frame (and ``extra_frames``) positions in their arm's base frame: ``{frame: xyz}``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        out = {}
        for frame in tuple(self.tool_frames[a] for a in self.arms) + tuple(extra_frames):
            arm = self.arm_of_link.get(frame)
            if arm is None:
                raise ValueError(f"oracle: frame {frame!r} is not on an arm of the URDF")
            b, f = self.data.oMf[self.frame_id[self.arm_base[arm]]], self.data.oMf[self.frame_id[frame]]
            out[frame] = b.rotation.T @ (f.translation - b.translation)
        return out

    def joint_limits(self) -> dict[str, OracleJointLimit]:
        return dict(self.limits)
