"""The robot model: Pinocchio kinematics + coal collision geometry of ``models/dualarm/dualarm.urdf``.

One object answers every geometric question the other layers ask: forward kinematics of named frames, frame
and point Jacobians, per-arm groups, and the minimum distance between one arm and everything else (the other
arm, the base, tracks, flippers, its own non-adjacent links, and the ground plane) with witness points and the
names of the closest pair (paper 4.3: "the shortest distance between the manipulator and the other parts of the
robot"). Pairs listed in ``models/dualarm/dualarm.srdf`` (adjacent, always or never in contact) are skipped, as MoveIt
does.

The track joints are continuous (nq = 2 each in Pinocchio) and do not change the geometry (the sprockets are
cylinders on their axis), so they are locked at 0 and the model's configuration vector ``q`` holds the 16
joints in :attr:`RobotModel.joint_names`: both arms, both grippers and both flippers.

Distance queries are exact but do not compute every pair: each collision object is covered by a few
spheres (its containing cylinder cut into pieces), so ``|c_i - c_j| - r_i - r_j`` over the sphere pairs of
two objects is a lower bound of their distance (vectorised over all pairs in numpy, once per ``q``). A
minimum-distance query evaluates the pairs with coal in increasing order of that bound and stops when the next
bound exceeds the best exact distance found (branch and bound): the result is the same closest pair as
evaluating every pair, and every skipped pair is provably farther. Collision checks with a margin skip the
pairs whose bound is beyond the margin.

No I/O beyond reading the model files at construction, no time.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from onboard.config import DEFAULT_CONFIG_PATH, MODELS_DIR, RobotConfig, default_value, load_section, read_toml
from onboard.model.description import RobotDescription
from onboard.model.meshes import (
    MeshCover,
    MeshError,
    containing_cylinder_of_points,
    convex_parts,
    convex_points,
    decomposed_covers,
    mesh_triangles,
    mesh_vertices,
)
from onboard.model.meshes import cover as mesh_cover

URDF_PATH = MODELS_DIR / default_value("model", "urdf")   # the project robot's (models/default.toml)
SRDF_PATH = MODELS_DIR / default_value("model", "srdf")

# The default robot's arms, grippers, flippers and tracks, read from its SRDF and the [robot] table of
# models/default.toml (onboard/model/description.py). The rest of the code still reads these module constants;
# issue 15 moves it to the description of the configured robot.
_DEFAULT_ROBOT = load_section(RobotConfig, read_toml(DEFAULT_CONFIG_PATH).get("robot"), "robot")
DEFAULT_DESCRIPTION = RobotDescription.load(URDF_PATH, SRDF_PATH, _DEFAULT_ROBOT)
ARMS = DEFAULT_DESCRIPTION.arm_names
ARM_JOINTS = {a.name: a.joints for a in DEFAULT_DESCRIPTION.arms}
GRIPPER_JOINTS = {a.name: a.gripper_joint for a in DEFAULT_DESCRIPTION.arms}
FLIPPER_JOINTS = DEFAULT_DESCRIPTION.flippers
TRACK_JOINTS = DEFAULT_DESCRIPTION.tracks
GROUND_NAME = "ground"
GROUND_HALF_THICKNESS_M = 0.5
GROUND_HALF_SIZE_M = 20.0
# Pruning slack (m): a pair is skipped only if its sphere bound exceeds the best distance (or the margin) by
# more than this, which covers the GJK tolerance of the exact distances it is compared with (coal with
# warm-started GJK returns results that differ by up to ~3e-6 m between calls at the same q).
BOUND_SLACK_M = 1e-5
MAX_SPHERES_PER_OBJECT = 2


class ModelError(RuntimeError):
    """The model files are missing or inconsistent (e.g. a link that should collide has no geometry)."""


@dataclass(frozen=True)
class DistanceResult:
    """Closest pair between an arm and the rest. Points are in the root link's coordinates."""

    distance_m: float
    body_arm: str           # link of the queried arm
    body_other: str         # link of the other body (or "ground")
    point_arm: np.ndarray   # witness point on the arm body, shape (3,)
    point_other: np.ndarray
    pair_index: int         # index into the geometry model's collision pairs
    geom_arm: int = -1      # geometry object ids (for point Jacobians)
    geom_other: int = -1

    @property
    def pair(self) -> tuple[str, str]:
        return (self.body_arm, self.body_other)


def _geom_link(name: str) -> str:
    """Pinocchio names collision objects ``<link>_<k>``; the ground is ours."""
    return name.rsplit("_", 1)[0] if name != GROUND_NAME else name


def containing_cylinder(shape: coal.CollisionGeometry) -> tuple[np.ndarray, float, float]:
    """(unit axis in the object's frame, half length H, radius rho) of a cylinder, centred on the object's
    origin, that contains the primitive: box (half extents a >= b >= c along its largest axis,
    rho = sqrt(b^2 + c^2), the half diagonal of the cross-section), cylinder (itself), capsule (H = half length
    + radius), sphere (H = 0)."""
    if isinstance(shape, coal.Box):
        h = np.array(shape.halfSide, dtype=float)
        k = int(np.argmax(h))
        axis = np.zeros(3)
        axis[k] = 1.0
        rest = np.delete(h, k)
        return axis, float(h[k]), float(np.hypot(rest[0], rest[1]))
    if isinstance(shape, coal.Capsule):
        return np.array([0.0, 0.0, 1.0]), float(shape.halfLength + shape.radius), float(shape.radius)
    if isinstance(shape, coal.Cylinder):
        return np.array([0.0, 0.0, 1.0]), float(shape.halfLength), float(shape.radius)
    if isinstance(shape, coal.Sphere):
        return np.array([0.0, 0.0, 1.0]), 0.0, float(shape.radius)
    if isinstance(shape, coal.ConvexBase):   # a mesh's convex cover (meshes.py): from its vertices
        return containing_cylinder_of_points(convex_points(shape))
    raise ModelError(f"no bounding volume for collision shape {type(shape).__name__}; "
                     "use box, cylinder, capsule, sphere or a mesh")


def read_disabled_pairs(srdf_path: Path) -> set[frozenset[str]]:
    import xml.etree.ElementTree as ET

    if not srdf_path.exists():
        return set()
    root = ET.parse(srdf_path).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


class RobotModel:
    """Kinematics and collision geometry of the dual-arm robot (see module docstring)."""

    @classmethod
    def from_config(cls, cfg: object) -> RobotModel:
        """The configured robot (a ``ServiceConfig``: its ``[model]`` URDF and SRDF, its ``[robot]`` table)."""
        mc = cfg.model  # type: ignore[attr-defined]
        urdf, srdf = mc.path(mc.urdf), mc.path(mc.srdf)
        return cls(urdf, srdf, description=RobotDescription.load(urdf, srdf, cfg.robot))  # type: ignore[attr-defined]

    def __init__(self, urdf_path: Path = URDF_PATH, srdf_path: Path | None = SRDF_PATH,
                 description: RobotDescription | None = None) -> None:
        """``description``: the arms, grippers, flippers and tracks (``description.py``); default: read from
        ``srdf_path`` with the default ``[robot]`` table (the default robot's without an SRDF)."""
        urdf_path = Path(urdf_path)
        if not urdf_path.exists():
            raise ModelError(f"URDF {urdf_path} not found; run `python tools/make_urdf.py`")
        if description is None:
            description = DEFAULT_DESCRIPTION if srdf_path is None or Path(srdf_path) == SRDF_PATH else \
                RobotDescription.load(urdf_path, srdf_path, _DEFAULT_ROBOT)
        self.description = description
        self.arms: tuple[str, ...] = description.arm_names
        self.urdf_path = urdf_path
        self.srdf_path = Path(srdf_path) if srdf_path is not None else None
        self.urdf_text = urdf_path.read_text()
        full = pin.buildModelFromUrdf(str(urdf_path))
        # meshes: a relative file name is the URDF's folder's; package://NAME/... is looked up in the URDF's
        # folder and each folder above it (a package's description refers to its own meshes so), then in the
        # configured package folders (models/, ROS_PACKAGE_PATH, the installed cmeel packages)
        from onboard.config import mesh_package_dirs

        full_geom = pin.buildGeomFromUrdf(full, str(urdf_path), pin.GeometryType.COLLISION,
                                          package_dirs=mesh_package_dirs(urdf_path))
        lock = [full.getJointId(j) for j in description.tracks]
        q_lock = pin.neutral(full)
        self.model, self.geom = pin.buildReducedModel(full, full_geom, lock, q_lock)
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.nq = self.model.nq
        if not self.nq == self.model.nv == len(self.joint_names):
            bad = [n for j, n in zip(self.model.joints[1:], self.joint_names, strict=True) if j.nq != 1]
            raise ModelError(f"joint(s) {', '.join(bad)} of {urdf_path.name} have more than one position value "
                             "(continuous joints): give arm joints revolute limits, and list wheels or tracks in "
                             "[robot].tracks, where they are velocity-only")
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(self.model.velocityLimit, dtype=float)
        self.effort_limit = np.array(self.model.effortLimit, dtype=float)
        self._q_index = {n: self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names}
        self.arm_q_indices = {a.name: np.array([self._q_index[j] for j in a.joints]) for a in description.arms}
        self.gripper_joints: dict[str, str] = {a.name: a.gripper_joint for a in description.arms if a.gripper_joint}
        # prismatic joints (metres, not radians: the gate's margins and the measured guard's lever arms); every
        # joint here has one position value (checked above), so "JointModelP..." is PX/PY/PZ or PrismaticUnaligned
        self.prismatic_joints: tuple[str, ...] = tuple(
            n for n in self.joint_names
            if self.model.joints[self.model.getJointId(n)].shortname().startswith("JointModelP"))
        self.flipper_joints: tuple[str, ...] = tuple(description.flippers)
        self.planning_q_indices = np.concatenate([self.arm_q_indices[a] for a in self.arms])
        self.mimic: dict[str, tuple[str, float, float]] = {}   # joint -> (the joint it follows, multiplier, offset)
        for j in ET.fromstring(self.urdf_text).findall("joint"):
            mim = j.find("mimic")
            if mim is not None and j.get("name") in self._q_index and mim.get("joint") in self._q_index:
                self.mimic[j.get("name")] = (mim.get("joint"), float(mim.get("multiplier", 1.0)),
                                             float(mim.get("offset", 0.0)))
        self._mimic = [(self._q_index[j], self._q_index[m], k, o) for j, (m, k, o) in self.mimic.items()]
        self.frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}
        self.link_names = tuple(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)
        for a in description.arms:
            for fr in (a.tool_frame, a.base_frame):
                if fr not in self.frame_ids:
                    raise ModelError(f"frame {fr} missing from {urdf_path}")

        # Elongated cylinders (the arm links) become capsules of the same radius and axis length: a capsule
        # contains its cylinder, so this is conservative by one radius at each end, and coal's capsule distance
        # is analytic (~30% faster than GJK on cylinders). Squat cylinders (turret, hubs, wrist roll) stay
        # cylinders, where a capsule would grow them too much. The URDF keeps cylinders: urdfdom drops <capsule>.
        # Meshes become their convex covers (meshes.py: the hull, conservative; simplified if large, its margin
        # stated in mesh_covers).
        self.mesh_covers: dict[str, MeshCover] = {}
        self.mesh_parts_source: dict[str, str] = {}     # decomposed mesh -> where its parts came from
        extra_parts: list[pin.GeometryObject] = []
        for g in self.geom.geometryObjects:
            if description.capsules and isinstance(g.geometry, coal.Cylinder) \
                    and g.geometry.halfLength > 2.0 * g.geometry.radius:
                g.geometry = coal.Capsule(g.geometry.radius, 2.0 * g.geometry.halfLength)
            elif isinstance(g.geometry, coal.BVHModelBase):
                what = f"{g.name} ({g.meshPath})"
                try:
                    if _geom_link(g.name) in description.decompose_meshes:
                        covers = self._decompose(g, what)
                    else:
                        covers = [mesh_cover(mesh_vertices(g.geometry), what)]
                except MeshError as e:
                    raise ModelError(f"{urdf_path.name}: collision mesh of {_geom_link(g.name)}: {e}") from e
                g.geometry = covers[0].shape
                self.mesh_covers[g.name] = covers[0]
                for i, cov in enumerate(covers[1:], start=1):   # named <link>_<k>p<i>: the same link
                    part = pin.GeometryObject(f"{g.name}p{i}", g.parentJoint, g.parentFrame, g.placement, cov.shape)
                    extra_parts.append(part)
                    self.mesh_covers[part.name] = cov
        for part in extra_parts:
            self.geom.addGeometryObject(part)
        # the ground plane z = [robot].ground_z_m of the root frame (our robot: 0, its root link on the ground): a
        # coal half-space (analytic distance to every primitive)
        self.ground_z_m = float(description.ground_z_m)
        ground = pin.GeometryObject(GROUND_NAME, 0, 0, pin.SE3.Identity(),
                                    coal.Halfspace(np.array([0.0, 0.0, 1.0]), self.ground_z_m))
        self.ground_geom_id = self.geom.addGeometryObject(ground)
        self.geom_link = [_geom_link(g.name) for g in self.geom.geometryObjects]
        # a link belongs to an arm when the arm's first joint moves it (its subtree, the gripper's jaw included)
        self._link_arm = {}
        for a in description.arms:
            subtree = set(self.model.subtrees[self.model.getJointId(a.joints[0])])
            for f in self.model.frames:
                if f.type == pin.FrameType.BODY and f.parentJoint in subtree:
                    self._link_arm.setdefault(f.name, a.name)
        self.disabled_pairs = read_disabled_pairs(Path(srdf_path)) if srdf_path is not None else set()
        self._check_collision_geometry()
        self._build_pairs()
        # One GeometryData per (arm, robot|ground) whose active pairs are exactly that subset, so a single
        # C++ call (computeDistances / computeCollisions) covers it and returns the closest pair.
        self._data_robot = {a: self._masked_data(self.robot_pairs[a]) for a in self.arms}
        self._data_ground = {a: self._masked_data(self.group_ground_pairs[a]) for a in self.arms}
        self._horizon: dict[int, float] = {}
        self._build_bounds()
        # pairs with an exact result from the last query on each GeometryData (None: every active pair)
        self._evaluated: dict[int, set[int] | None] = {}

    def _decompose(self, g: pin.GeometryObject, what: str) -> list[MeshCover]:
        """A concave mesh's conservative convex parts (meshes.py), read from or kept in the robot's parts folder
        ([robot].mesh_parts) or the user's cache."""
        from onboard.config import MODELS_DIR

        folders = [MODELS_DIR / self.description.mesh_parts] if self.description.mesh_parts else []
        folders.append(Path.home() / ".cache" / "dualarm-teleop" / "mesh-parts")
        pts, tris = mesh_vertices(g.geometry), mesh_triangles(g.geometry)
        parts, source = convex_parts(pts, tris, what, folders)
        self.mesh_parts_source[g.name] = source
        return decomposed_covers(pts, tris, parts, what)

    def _masked_data(self, pairs: list[int]) -> pin.GeometryData:
        """GeometryData with exactly ``pairs`` active. GJK starts from coal's default guess, not from the
        previous result of the pair (``enable_cached_gjk_guess``, on by default): an exact distance then
        depends only on ``q``, not on which pairs were evaluated at earlier configurations (the warm start
        moves results by up to ~3e-6 m), so every query that evaluates a pair returns the same number."""
        gd = self.geom.createData()
        active = set(pairs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)   # coal 3 still honours the old flag
            for k in range(len(self.geom.collisionPairs)):
                if k in active:
                    gd.activateCollisionPair(k)
                else:
                    gd.deactivateCollisionPair(k)
                req = gd.distanceRequests[k]
                req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
                req.enable_cached_gjk_guess = False
        return gd

    # ------------------------------------------------------------------ set-up
    def _check_collision_geometry(self) -> None:
        """Every ``<collision>`` element of the URDF must be a collision object after loading: the parser drops
        what it cannot read (urdfdom: ``<capsule>``) with only a message on stderr, and a shape dropped would be
        invisible to the supervisor. A link drawn (``<visual>``) but given no ``<collision>`` at all is kept in
        ``visual_only_links``: published descriptions have such links (a display, a cosmetic cover beside the
        link that collides); ``onboard robot check`` names those that move with an arm."""
        import xml.etree.ElementTree as ET

        loaded: dict[str, int] = {}
        for link in self.geom_link:
            loaded[link] = loaded.get(link, 0) + 1
        self.visual_only_links: tuple[str, ...] = ()
        visual_only = []
        for link in ET.fromstring(self.urdf_text).findall("link"):
            name, n = link.get("name"), len(link.findall("collision"))
            if n > loaded.get(name, 0):
                raise ModelError(f"link {name}: {n} <collision> element(s) in {self.urdf_path}, "
                                 f"{loaded.get(name, 0)} after loading (urdfdom drops <capsule>; use box, "
                                 "cylinder, sphere or a mesh)")
            if n == 0 and link.find("visual") is not None:
                visual_only.append(name)
        self.visual_only_links = tuple(visual_only)

    def _build_pairs(self) -> None:
        """Pairs = (arm link, anything not in the same link) minus SRDF-disabled pairs; one list per arm."""
        n = len(self.geom.geometryObjects)
        self.group_pairs: dict[str, list[int]] = {a: [] for a in self.arms}
        self.group_ground_pairs: dict[str, list[int]] = {a: [] for a in self.arms}
        seen = set()
        for i in range(n):
            for j in range(i + 1, n):
                li, lj = self.geom_link[i], self.geom_link[j]
                if li == lj or frozenset((li, lj)) in self.disabled_pairs:
                    continue
                ai, aj = self._link_arm.get(li), self._link_arm.get(lj)
                if ai is None and aj is None:
                    continue  # base vs base, base vs ground: not a concern of the arms
                key = (i, j)
                if key not in seen:
                    seen.add(key)
                    self.geom.addCollisionPair(pin.CollisionPair(i, j))
                k = self.geom.findCollisionPair(pin.CollisionPair(i, j))
                for arm in {ai, aj} - {None}:
                    self.group_pairs[arm].append(k)
                    if GROUND_NAME in (li, lj):
                        self.group_ground_pairs[arm].append(k)
        self.pair_links = [(self.geom_link[p.first], self.geom_link[p.second]) for p in self.geom.collisionPairs]
        self.robot_pairs = {a: [k for k in self.group_pairs[a] if k not in set(self.group_ground_pairs[a])]
                            for a in self.arms}
        self._group_pairs_np = {a: np.array(v, dtype=int) for a, v in self.group_pairs.items()}
        self._is_ground_pair = np.array([GROUND_NAME in pl for pl in self.pair_links])
        self._pair_ij = [(p.first, p.second) for p in self.geom.collisionPairs]
        self._geom_arm = [self._link_arm.get(link) for link in self.geom_link]

    def _build_bounds(self) -> None:
        """Bounding spheres of every collision object (see module docstring). The containing cylinder of
        half length H and radius rho is cut into n = ceil(H / rho) pieces (at most MAX_SPHERES_PER_OBJECT); a
        piece (half length H/n) lies in the sphere of radius sqrt((H/n)^2 + rho^2) at its centre. Sphere
        centres are stored in the parent joint's frame."""
        joints, centres, radii, owner = [], [], [], []
        spheres_of: dict[int, list[int]] = {}
        for gid, g in enumerate(self.geom.geometryObjects):
            if gid == self.ground_geom_id:
                continue
            axis, H, rho = containing_cylinder(g.geometry)
            n = 1 if H <= rho else min(math.ceil(H / rho), MAX_SPHERES_PER_OBJECT)
            half = H / n
            spheres_of[gid] = []
            for k in range(n):
                c = g.placement.act(axis * (-H + (2 * k + 1) * half))
                spheres_of[gid].append(len(radii))
                joints.append(g.parentJoint)
                centres.append(np.array(c))
                radii.append(math.hypot(half, rho))
                owner.append(gid)
        self._sph_radius = np.array(radii)
        self._sph_joint = np.array(joints, dtype=int)
        # centres in the root frame as one product: (stacked joint placements oMi, 4 njoints x 4) @ (homogeneous
        # local centres, 4 x S), then the entry (4 j_s + r, s), r = 0..2, of each sphere s
        self._sph_local_h = np.vstack([np.array(centres).T, np.ones(len(radii))])
        rows = 4 * self._sph_joint[None, :] + np.arange(3)[:, None]            # 3 x S
        self._sph_flat = (rows * len(radii) + np.arange(len(radii))[None, :]).ravel()
        # sphere pairs of every robot pair, grouped by pair (np.minimum.reduceat), and the arm spheres of
        # every ground pair (bound: lowest sphere bottom, z_c - r)
        sa, sb, starts, robot_k = [], [], [], []
        gs, gstarts, ground_k = [], [], []
        for k, p in enumerate(self.geom.collisionPairs):
            i, j = p.first, p.second
            if self.ground_geom_id in (i, j):
                other = j if i == self.ground_geom_id else i
                gstarts.append(len(gs))
                gs += spheres_of[other]
                ground_k.append(k)
                continue
            starts.append(len(sa))
            for a in spheres_of[i]:
                for b in spheres_of[j]:
                    sa.append(a)
                    sb.append(b)
            robot_k.append(k)
        self._sp_a, self._sp_b = np.array(sa, dtype=int), np.array(sb, dtype=int)
        self._sp_rsum = self._sph_radius[self._sp_a] + self._sph_radius[self._sp_b]
        self._robot_k = np.array(robot_k, dtype=int)
        # one sphere pair per robot pair (one sphere per object): no reduction needed
        self._sp_starts = None if len(sa) == len(robot_k) else np.array(starts, dtype=int)
        self._gs, self._gs_starts = np.array(gs, dtype=int), np.array(gstarts, dtype=int)
        self._ground_k = np.array(ground_k, dtype=int)
        self._bound_key: bytes | None = None
        self._bound: np.ndarray = np.zeros(len(self.geom.collisionPairs))
        self._subset_pairs = {(a, g): np.array(self.group_ground_pairs[a] if g else self.robot_pairs[a],
                                               dtype=int) for a in self.arms for g in (False, True)}

    def pair_lower_bounds(self, q: np.ndarray) -> np.ndarray:
        """Per collision pair (index into ``geom.collisionPairs``): a lower bound (m) of its distance at
        ``q`` from the bounding spheres; ``-inf`` when spheres of the two objects overlap (the overlap of
        spheres bounds no penetration depth, and coal reports penetration as a negative distance). Needs
        ``self.data`` at ``q`` (the callers run FK first); cached per ``q`` value."""
        key = np.asarray(q, dtype=float).tobytes()
        if key == self._bound_key:
            return self._bound
        T = np.concatenate([M.homogeneous for M in self.data.oMi.tolist()])     # 4 njoints x 4
        c = (T @ self._sph_local_h).take(self._sph_flat).reshape(3, -1)
        diff = c.take(self._sp_a, axis=1)
        diff -= c.take(self._sp_b, axis=1)
        lb = np.sqrt(np.einsum("ij,ij->j", diff, diff))
        lb -= self._sp_rsum
        out = self._bound
        out[self._robot_k] = lb if self._sp_starts is None else np.minimum.reduceat(lb, self._sp_starts)
        out[self._ground_k] = np.minimum.reduceat(c[2].take(self._gs) - self._sph_radius.take(self._gs),
                                                  self._gs_starts) - self.ground_z_m
        out[out < 0.0] = -np.inf
        self._bound_key = key
        return out

    def _closest_pair(self, gd: pin.GeometryData, pairs: np.ndarray, q: np.ndarray) -> int:
        """Index of the closest pair among ``pairs`` at ``q``: the same pair (first index among equal
        distances) as ``pin.computeDistances`` over them, by branch and bound on :meth:`pair_lower_bounds`.
        Updates the placements of ``gd`` (FK of ``q``)."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom, gd, q)
        lb = self.pair_lower_bounds(q).take(pairs)
        # upper bound: the exact distance of the pair with the lowest bound; then only pairs whose bound is
        # below it can be closer; they are evaluated in increasing order of bound until the bound passes the
        # best distance found
        i0 = int(lb.argmin())
        best_k = int(pairs[i0])
        best_d = pin.computeDistance(self.geom, gd, best_k).min_distance
        done = {best_k}
        cand = (lb <= best_d + BOUND_SLACK_M).nonzero()[0]
        if len(cand) > 1:
            lb_c = lb.take(cand)
            order = lb_c.argsort()
            for bound, k in zip(lb_c.take(order).tolist(), pairs.take(cand.take(order)).tolist(), strict=True):
                if bound > best_d + BOUND_SLACK_M:
                    break
                if k in done:
                    continue
                done.add(k)
                d = pin.computeDistance(self.geom, gd, k).min_distance
                if d < best_d or (d == best_d and k < best_k):
                    best_d, best_k = d, k
        if not math.isfinite(best_d):   # non-finite configuration: no usable bound, evaluate everything
            self._evaluated[id(gd)] = None
            return int(pin.computeDistances(self.geom, gd))
        self._evaluated[id(gd)] = done
        return best_k

    # ------------------------------------------------------------------ configuration helpers
    def arm_of_link(self, link: str) -> str | None:
        """The arm whose first joint moves ``link`` (None: the base, or not a link)."""
        return self._link_arm.get(link)

    def arm_of_frame(self, frame: str) -> str | None:
        """The arm whose first joint moves ``frame`` (a link, joint or fixed frame; None: the base)."""
        parent = self.model.frames[self.frame_ids[frame]].parentJoint
        for a in self.description.arms:
            if parent in self.model.subtrees[self.model.getJointId(a.joints[0])]:
                return a.name
        return None

    def q_index(self, joint: str) -> int:
        try:
            return self._q_index[joint]
        except KeyError:
            raise KeyError(f"unknown joint {joint!r}; joints are {', '.join(self.joint_names)}") from None

    def neutral(self) -> np.ndarray:
        return np.zeros(self.nq)

    def q_from_dict(self, values: dict[str, float], base: np.ndarray | None = None) -> np.ndarray:
        q = self.neutral() if base is None else np.array(base, dtype=float)
        for name, v in values.items():
            q[self.q_index(name)] = float(v)
        return q

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def random_q(self, rng: np.random.Generator) -> np.ndarray:
        return self.apply_mimic(rng.uniform(self.lower, self.upper))

    @property
    def mimic_indices(self) -> list[tuple[int, int, float, float]]:
        """(joint, the joint it follows, multiplier, offset) as q indices, for every URDF ``<mimic>`` joint."""
        return self._mimic

    def apply_mimic(self, q: np.ndarray) -> np.ndarray:
        """``q`` with every URDF ``<mimic>`` joint set from the joint it follows (multiplier x q + offset,
        clipped to its own limits): the second finger of a gripper. In place; returned."""
        for i, j, mult, off in self._mimic:
            q[i] = min(max(mult * q[j] + off, self.lower[i]), self.upper[i])
        return q

    # ------------------------------------------------------------------ kinematics
    def forward(self, q: np.ndarray) -> None:
        """FK of all joints and frames into ``self.data`` (call once per tick, then query)."""
        pin.framesForwardKinematics(self.model, self.data, q)

    def frame_pose(self, frame: str, q: np.ndarray | None = None) -> pin.SE3:
        if q is not None:
            self.forward(q)
        return self.data.oMf[self.frame_ids[frame]]

    def frame_position(self, frame: str, q: np.ndarray | None = None) -> np.ndarray:
        return np.array(self.frame_pose(frame, q).translation)

    def tool_position_in_arm_base(self, arm: str, q: np.ndarray | None = None) -> np.ndarray:
        """Tool-frame position in the arm's base frame (where the walls are, paper eq. 2)."""
        if q is not None:
            self.forward(q)
        a = self.description.arm(arm)
        base = self.data.oMf[self.frame_ids[a.base_frame]]
        tool = self.data.oMf[self.frame_ids[a.tool_frame]]
        return base.rotation.T @ (tool.translation - base.translation)

    def frame_jacobian(self, frame: str, q: np.ndarray, reference=pin.LOCAL_WORLD_ALIGNED) -> np.ndarray:
        """6 x nq Jacobian [v; w] of ``frame`` (linear velocity of its origin, in the root frame's axes)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_ids[frame], reference)

    def point_jacobian(self, geom_id: int, point: np.ndarray) -> np.ndarray:
        """3 x nq Jacobian of the linear velocity of a point rigidly attached to geometry ``geom_id``'s parent
        joint, at the configuration of the last :meth:`forward` / distance call: v_p = v_o + w x (p - o)."""
        joint = self.geom.geometryObjects[geom_id].parentJoint
        if joint == 0:
            return np.zeros((3, self.nq))
        pin.computeJointJacobians(self.model, self.data)
        J = pin.getJointJacobian(self.model, self.data, joint, pin.LOCAL_WORLD_ALIGNED)
        r = np.asarray(point) - self.data.oMi[joint].translation
        # w x r = -r x w = -[r]x w
        rx = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        return J[:3] - rx @ J[3:]

    # ------------------------------------------------------------------ distances
    def group_distances(self, q: np.ndarray, arm: str) -> np.ndarray:
        """Distances (m) of every pair of ``arm`` in the order of ``group_pairs[arm]`` (slow: reads every
        result from Python; for tools and tests, not for the control loop)."""
        out = []
        for gd, pairs in ((self._data_robot[arm], self.robot_pairs[arm]),
                          (self._data_ground[arm], self.group_ground_pairs[arm])):
            pin.computeDistances(self.model, self.data, self.geom, gd, q)
            self._evaluated[id(gd)] = None
            out += [(k, gd.distanceResults[k].min_distance) for k in pairs]
        index = {k: d for k, d in out}
        return np.array([index[k] for k in self.group_pairs[arm]])

    def _result(self, arm: str, gd: pin.GeometryData, pair_index: int) -> DistanceResult:
        r = gd.distanceResults[pair_index]
        # fresh arrays (copies of coal's vectors)
        return self.pair_result(arm, pair_index, float(r.min_distance), r.getNearestPoint1(), r.getNearestPoint2())

    def pair_result(self, arm: str, pair_index: int, distance_m: float, point_first: np.ndarray,
                    point_second: np.ndarray) -> DistanceResult:
        """The :class:`DistanceResult` of pair ``pair_index`` seen from ``arm`` (its body first), from a
        distance and the witness points on the pair's first and second geometry object."""
        i, j = self._pair_ij[pair_index]
        pi, pj = point_first, point_second
        if self._geom_arm[i] != arm:  # put the arm body first
            i, j, pi, pj = j, i, pj, pi
        return DistanceResult(distance_m, self.geom_link[i], self.geom_link[j], pi, pj, pair_index, i, j)

    def min_distance(self, q: np.ndarray, arm: str, ground: bool = False) -> DistanceResult:
        """Exact closest pair of ``arm`` against the rest of the robot (``ground=False``: other arm, base,
        tracks, flippers, its own non-adjacent links) or against the ground plane (``ground=True``).
        Runs FK for ``q``; exact distances only for the pairs the sphere bounds cannot rule out (module
        docstring): the same closest pair as evaluating every pair of the subset."""
        if ground:   # a few analytic half-space distances: one C++ call is cheaper than any pruning
            gd = self._data_ground[arm]
            k = int(pin.computeDistances(self.model, self.data, self.geom, gd, q))
            self._evaluated[id(gd)] = None
            return self._result(arm, gd, k)
        gd = self._data_robot[arm]
        k = self._closest_pair(gd, self._subset_pairs[(arm, False)], q)
        return self._result(arm, gd, k)

    def last_pair_results(self, arm: str, pair_indices: list[int],
                          ground: bool = False) -> list[DistanceResult]:
        """Results of the given pairs from the last :meth:`min_distance` call for the same ``arm`` and
        ``ground`` (that call computes every pair of the subset; this reads a few without recomputing).
        Added for the safety supervisor (issue 3), which watches the few pairs that were recently closest.
        A pair the last call skipped (provably farther than its closest pair) is evaluated now, exactly, at
        the placements of that call, so no result is stale."""
        gd = self._data_ground[arm] if ground else self._data_robot[arm]
        done = self._evaluated.get(id(gd))
        out = []
        for k in pair_indices:
            k = int(k)
            if done is not None and k not in done:
                pin.computeDistance(self.geom, gd, k)
                done.add(k)
            out.append(self._result(arm, gd, k))
        return out

    def near_pairs(self, q: np.ndarray, arm: str, horizon_m: float, ground: bool = False) -> list[DistanceResult]:
        """Every pair of ``arm`` closer than ``horizon_m``, closest first, with exact distances and witness
        points. A collision query with ``security_margin = horizon_m`` (early-exit GJK) finds the pairs in one
        C++ call; only those get an exact distance. Pairs beyond the horizon are not reported."""
        gd = self._data_ground[arm] if ground else self._data_robot[arm]
        pairs = self.group_ground_pairs[arm] if ground else self.robot_pairs[arm]
        if self._horizon.get(id(gd)) != horizon_m:
            for k in pairs:
                gd.collisionRequests[k].security_margin = horizon_m
            self._horizon[id(gd)] = horizon_m
        pin.computeCollisions(self.model, self.data, self.geom, gd, q, False)
        out = []
        done: set[int] = set()
        for k in pairs:
            if gd.collisionResults[k].isCollision():
                pin.computeDistance(self.geom, gd, k)
                done.add(k)
                out.append(self._result(arm, gd, k))
        self._evaluated[id(gd)] = done
        out.sort(key=lambda r: r.distance_m)
        return out

    def near_pairs_pruned(self, q: np.ndarray, arm: str, horizon_m: float,
                          ground: bool = False) -> list[DistanceResult]:
        """The same pairs and distances as :meth:`near_pairs`, closest first, for a fraction of its cost: the
        sphere bounds (one numpy product) rule out every pair whose lower bound is beyond the horizon, and only
        the rest get an exact coal distance (``near_pairs`` reads every pair's collision result from Python).
        Added for the supervisor (issue 11: every pair within ``collision_watch_m`` is constrained)."""
        gd = self._data_ground[arm] if ground else self._data_robot[arm]
        pairs = self._subset_pairs[(arm, ground)]
        pin.updateGeometryPlacements(self.model, self.data, self.geom, gd, q)
        lb = self.pair_lower_bounds(q).take(pairs)
        with np.errstate(invalid="ignore"):
            cand = pairs[~(lb >= horizon_m + BOUND_SLACK_M)]   # NaN (non-finite q) counts as near
        out = []
        done: set[int] = set()
        for k in cand.tolist():
            pin.computeDistance(self.geom, gd, k)
            done.add(k)
            r = self._result(arm, gd, k)
            if r.distance_m < horizon_m:
                out.append(r)
        self._evaluated[id(gd)] = done
        out.sort(key=lambda r: r.distance_m)
        return out

    def is_ground_pair(self, pair_index: int) -> bool:
        return bool(self._is_ground_pair[pair_index])

    def in_collision(self, q: np.ndarray, margin_m: float = 0.0, ground_margin_m: float | None = None) -> bool:
        """True if any arm pair is closer than ``margin_m`` (ground pairs: ``ground_margin_m``, default the same)."""
        gm = margin_m if ground_margin_m is None else ground_margin_m
        for arm in self.arms:
            if self.min_distance(q, arm).distance_m < margin_m:
                return True
            if self.min_distance(q, arm, ground=True).distance_m < gm:
                return True
        return False

    def closest_pairs(self, q: np.ndarray, margin_m: float = 0.0) -> list[DistanceResult]:
        """Every arm pair (robot and ground) closer than ``margin_m``, closest first (for error messages)."""
        out = []
        for arm in self.arms:
            out += self.near_pairs(q, arm, margin_m) + self.near_pairs(q, arm, margin_m, ground=True)
        return sorted(out, key=lambda r: r.distance_m)

    @property
    def root_link(self) -> str:
        """The URDF's root link: the frame every pose of this model is given in."""
        return next(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)

    def link_poses(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """Pose of every link in the root link's frame (:attr:`root_link`; for /tf)."""
        self.forward(q)
        return {f.name: self.data.oMf[i] for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}

    # ------------------------------------------------------------------ whole-robot queries (planning)
    def _all_arms_data(self) -> tuple[pin.GeometryData, pin.GeometryData, np.ndarray, np.ndarray]:
        """GeometryData with every robot pair of both arms active, one with every ground pair (built once)."""
        cached = getattr(self, "_all_arms_cache", None)
        if cached is None:
            robot = sorted(set().union(*(self.robot_pairs[a] for a in self.arms)))
            ground = sorted(set().union(*(self.group_ground_pairs[a] for a in self.arms)))
            cached = (self._masked_data(robot), self._masked_data(ground), np.array(robot, dtype=int),
                      np.array(ground, dtype=int))
            self._all_arms_cache = cached
        return cached

    def _result_any_arm(self, gd: pin.GeometryData, pair_index: int) -> DistanceResult:
        p = self.geom.collisionPairs[pair_index]
        arm = self._link_arm.get(self.geom_link[p.first]) or self._link_arm[self.geom_link[p.second]]
        return self._result(arm, gd, pair_index)

    def min_distance_all(self, q: np.ndarray) -> tuple[DistanceResult, DistanceResult]:
        """(closest robot pair, closest ground pair) over both arms: the same pairs and the same coal
        distance as :meth:`min_distance` for each arm, so ``min_distance_all(q)[0].distance_m`` equals
        ``min(min_distance(q, arm).distance_m for arm in ARMS)`` (likewise for the ground; equal within GJK's
        tolerance, ~1e-9 m), with one FK and two C++ calls instead of four."""
        gd_robot, gd_ground, robot, ground = self._all_arms_data()
        k_robot = self._closest_pair(gd_robot, robot, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, gd_ground)
        k_ground = int(pin.computeDistances(self.geom, gd_ground))
        self._evaluated[id(gd_ground)] = None
        return self._result_any_arm(gd_robot, k_robot), self._result_any_arm(gd_ground, k_ground)

    def is_clear(self, q: np.ndarray, margin_m: float, ground_margin_m: float) -> bool:
        """True if every arm pair is at least ``margin_m`` apart and every arm body at least
        ``ground_margin_m`` above the ground: :meth:`in_collision` negated, as one early-exit collision query
        (coal's ``security_margin`` per pair) that stops at the first pair closer than its margin. Pairs whose
        sphere bound is beyond their margin (+ BOUND_SLACK_M) cannot collide and are not queried."""
        gd = getattr(self, "_clear_data", None)
        if gd is None or self._clear_margins != (margin_m, ground_margin_m):
            _, _, robot, ground = self._all_arms_data()
            gd = self._masked_data(robot.tolist() + ground.tolist())
            for k in robot:
                gd.collisionRequests[int(k)].security_margin = margin_m
            for k in ground:
                gd.collisionRequests[int(k)].security_margin = ground_margin_m
            pairs = np.concatenate([robot, ground])
            margins = np.concatenate([np.full(len(robot), margin_m), np.full(len(ground), ground_margin_m)])
            self._clear_data, self._clear_margins = gd, (margin_m, ground_margin_m)
            self._clear_pairs, self._clear_margin_per_pair = pairs, margins + BOUND_SLACK_M
        pin.updateGeometryPlacements(self.model, self.data, self.geom, gd, q)
        lb = self.pair_lower_bounds(q)[self._clear_pairs]
        with np.errstate(invalid="ignore"):
            near = ~(lb >= self._clear_margin_per_pair)      # NaN (non-finite q) counts as near
        for k in self._clear_pairs[near].tolist():           # ascending pair order, as computeCollisions
            if pin.computeCollision(self.geom, gd, k):
                return False
        return True
