"""Fast yes/no validity of a configuration for the planner: every arm pair at least its margin apart, every
walled frame inside its walls (issue 14 item 3), in one call.

Two implementations of one interface, :class:`ClearanceCheck`:

- :class:`CompiledClearanceCheck`: ``native/validity_kernel.cpp`` through ctypes. It gets the model as flat
  arrays (joint tree, geometry placements and primitives, the bounding spheres of ``robot_model.py``, the
  pairs, the walled frames) and, per configuration, runs FK, the sphere lower bounds of every pair, coal's
  early-exit collision test with ``security_margin`` on the pairs the bounds cannot clear, and the walls
  (paper eq. 2-4): one crossing from Python per state.
- :class:`PythonClearanceCheck`: the same question through ``RobotModel.is_clear`` (sphere bounds in numpy +
  one coal call per remaining pair) and the supervisor's :class:`Walls` (the pure-Python fallback where no
  C++ compiler exists).

Both answer with a :class:`Blocker` (None when valid) naming the first pair closer than its margin or the
first walled frame outside. The margins are the thresholds + the planner's pad + ``SLACK_M``, so that a
state either check calls valid is valid for the exact minimum distance as well (GJK's tolerance is far
below the slack; ``tests/test_planning_collision_check.py`` cross-checks both against the exact per-pair
distances on thousands of seeded configurations).

The compiled kernel is built by ``./run`` (or on first use) with the system's C++ compiler against the
``pin`` wheel's coal headers and library (``native/build.py``); set ``DUALARM_PURE_PYTHON=1`` to use the
fallback.
"""

from __future__ import annotations

import ctypes
import math
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass

import coal
import numpy as np

from onboard.model.meshes import convex_points
from onboard.model.robot_model import RobotModel, containing_cylinder

SLACK_M = 1e-5  # margin added to every threshold: a check's "valid" implies exact distance >= threshold
KERNEL_MAX_SPHERES = 4  # per object; more, smaller spheres bound tighter (fewer exact tests, cheap in C++)


@dataclass(frozen=True)
class Blocker:
    """Why a configuration is not valid: a pair closer than its margin, or a walled frame outside."""

    kind: str  # "pair" | "ground" | "wall"
    first: str  # arm link (pair, ground) or walled frame (wall)
    second: str  # the other link, "ground", or the arm whose walls it left

    def describe(self) -> str:
        if self.kind == "wall":
            return f"{self.first} outside the {self.second} walls"
        return f"{self.first} - {self.second}"


def planner_pairs(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(robot pairs, ground pairs) of every arm: the pairs the supervisor watches, SRDF-disabled ones excluded."""
    robot = sorted(set().union(*(model.robot_pairs[a] for a in model.arms)))
    ground = sorted(set().union(*(model.group_ground_pairs[a] for a in model.arms)))
    return np.array(robot, dtype=int), np.array(ground, dtype=int)


class ClearanceCheck(ABC):
    """``check(q)``: None if every pair is at least its margin apart and every walled frame inside its walls
    by ``wall_pad_m``; else the first :class:`Blocker` found. ``set_margins`` changes the thresholds."""

    def __init__(self, model: RobotModel, walls=None) -> None:
        self.model = model
        self.walls = walls
        self.robot_pairs, self.ground_pairs = planner_pairs(model)
        self.pairs = np.concatenate([self.robot_pairs, self.ground_pairs])
        self.margins: tuple[float, float, float] | None = None   # as set, SLACK_M included
        self.requested: tuple[float, float, float] | None = None  # as asked by the owner (StateValidity)

    @abstractmethod
    def set_margins(self, robot_m: float, ground_m: float, wall_pad_m: float = 0.0) -> None: ...

    def use(self, robot_m: float, ground_m: float, wall_pad_m: float = 0.0) -> ClearanceCheck:
        """Set the margins unless they are already these (several users share one check)."""
        if self.requested != (robot_m, ground_m, wall_pad_m):
            self.set_margins(robot_m, ground_m, wall_pad_m)
        return self

    @abstractmethod
    def check(self, q: np.ndarray) -> Blocker | None: ...

    def is_valid(self, q: np.ndarray) -> bool:
        return self.check(q) is None

    def for_free_joints(self, template: np.ndarray, free: np.ndarray) -> FreeJointCheck:
        """The check as a function of the free joints ``x`` only (``q = template`` with ``q[free] = x``), with
        the margins set now (:meth:`use`; they are set again if another user changed them in between): what
        OMPL and the roadmap call per state and per straight motion."""
        return FreeJointCheck(self, template, free)

    def _pair_blocker(self, k: int) -> Blocker:
        link_a, link_b = self.model.pair_links[k]
        if link_a == "ground" or link_b == "ground":
            return Blocker("ground", link_b if link_a == "ground" else link_a, "ground")
        if self.model.arm_of_link(link_a) is None:
            link_a, link_b = link_b, link_a
        return Blocker("pair", link_a, link_b)

    def _wall_blocker(self, w: int) -> Blocker:
        arm, frame = self.walls.frames[w]
        return Blocker("wall", frame, arm)


class PythonClearanceCheck(ClearanceCheck):
    """Pure Python + Pinocchio/coal calls: ``RobotModel.is_clear`` and the supervisor's ``Walls``."""

    def set_margins(self, robot_m: float, ground_m: float, wall_pad_m: float = 0.0) -> None:
        self.requested = (robot_m, ground_m, wall_pad_m)
        self.margins = (robot_m + SLACK_M, ground_m + SLACK_M, wall_pad_m)

    def check(self, q: np.ndarray) -> Blocker | None:
        robot_m, ground_m, wall_pad_m = self.margins
        m = self.model
        if not np.all(np.isfinite(q)):
            return Blocker("pair", "non-finite configuration", "")
        if self.walls is not None:
            m.forward(q)
            ex = self.walls.excess(self.walls.positions())
            bad = np.flatnonzero(~(ex <= -wall_pad_m))
            if bad.size:
                return self._wall_blocker(int(bad[0]))
        if m.is_clear(q, robot_m, ground_m):
            return None
        for r in m.closest_pairs(q, max(robot_m, ground_m)):   # name the pair (rare path: invalid states)
            if r.distance_m < (ground_m if r.body_other == "ground" else robot_m):
                return self._pair_blocker(r.pair_index)
        return Blocker("pair", "unknown", "")  # is_clear said no but no pair is nearer: GJK boundary case


def motion_fractions(length: float, step: float) -> np.ndarray:
    """Interior points j / n, j = 1 .. n-1, n = ceil(length / step), coarse to fine: multiples of the largest
    power of two below n first, then of each smaller one (the kernel's order too)."""
    n = max(1, math.ceil(length / step - 1e-12))
    order = []
    stride = 1
    while stride < n:
        stride <<= 1
    while stride >= 1:
        order += range(stride, n, 2 * stride)
        stride >>= 1
    return np.array(order, dtype=float) / n


class FreeJointCheck:
    """A :class:`ClearanceCheck` on ``q = template`` with ``q[free] = x`` (the generic, pure-Python form)."""

    def __init__(self, check: ClearanceCheck, template: np.ndarray, free: np.ndarray) -> None:
        self.parent = check
        self.template = np.array(template, dtype=float)
        self.free = np.asarray(free, dtype=int)
        self.buffer = np.zeros(len(self.free))   # OMPL's callback may write x here, then call raw()
        if check.requested is None:
            raise ValueError("set the check's margins (ClearanceCheck.use) before taking a free-joint view")
        self.margins = check.requested

    def full(self, x: np.ndarray) -> np.ndarray:
        q = self.template.copy()
        q[self.free] = x
        return q

    def blocker(self, x: np.ndarray) -> Blocker | None:
        if self.parent.requested != self.margins:
            self.parent.use(*self.margins)
        return self.parent.check(self.full(x))

    def __call__(self, x: np.ndarray) -> bool:
        return self.blocker(x) is None

    def raw(self) -> bool:
        return self.blocker(self.buffer) is None

    def motion_blocker(self, a: np.ndarray, b: np.ndarray, step: float) -> Blocker | None:
        """The first invalid state found on the straight line a -> b (states <= ``step`` apart in L2, end
        points not checked), or None."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        for s in motion_fractions(float(np.linalg.norm(b - a)), step):
            bad = self.blocker(a + s * (b - a))
            if bad is not None:
                return bad
        return None

    def motion_ok(self, a: np.ndarray, b: np.ndarray, step: float) -> bool:
        return self.motion_blocker(a, b, step) is None


class _CompiledFreeJointCheck(FreeJointCheck):
    """The same, on the kernel: the template is handed to it once (again when another user set its own)."""

    def __init__(self, check: CompiledClearanceCheck, template: np.ndarray, free: np.ndarray) -> None:
        super().__init__(check, template, free)
        self._idx = np.ascontiguousarray(self.free, dtype=np.int32)
        self._ptr = self.buffer.ctypes.data_as(ctypes.c_void_p)
        self._a, self._b = np.zeros(len(self.free)), np.zeros(len(self.free))
        self._pa, self._pb = (v.ctypes.data_as(ctypes.c_void_p) for v in (self._a, self._b))
        self._own()

    def _own(self) -> None:
        k = self.parent
        if k.requested != self.margins:
            k.use(*self.margins)
        k._lib.vk_set_template(k._handle, self.template.ctypes.data_as(ctypes.c_void_p), len(self._idx),
                               self._idx.ctypes.data_as(ctypes.c_void_p))
        k._owner = self

    def raw(self) -> bool:
        k = self.parent
        if k._owner is not self:
            self._own()
        return k._check_free(k._handle, self._ptr) < 0

    def blocker(self, x: np.ndarray) -> Blocker | None:
        k = self.parent
        if k._owner is not self:
            self._own()
        self.buffer[:] = x
        return k._blocker(k._check_free(k._handle, self._ptr))

    def __call__(self, x: np.ndarray) -> bool:
        k = self.parent
        if k._owner is not self:
            self._own()
        self.buffer[:] = x
        return k._check_free(k._handle, self._ptr) < 0

    def motion_blocker(self, a: np.ndarray, b: np.ndarray, step: float) -> Blocker | None:
        k = self.parent
        if k._owner is not self:
            self._own()
        self._a[:] = a
        self._b[:] = b
        return k._blocker(k._lib.vk_check_motion_free(k._handle, self._pa, self._pb, ctypes.c_double(step)))

    def motion_ok(self, a: np.ndarray, b: np.ndarray, step: float) -> bool:
        return self.motion_blocker(a, b, step) is None


def containing_capsules(model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per geometry object: end points (in its parent joint's frame) and radius of a capsule that contains it,
    and 1 where the object is that capsule. Capsule: itself; sphere: a point and its radius; cylinder: its
    axis and radius; box with half extents a >= b >= c: the segment +-a along its longest axis, radius
    sqrt(b^2 + c^2) (every point of the box is that close to the segment). The ground: unused (zeros)."""
    objs = model.geom.geometryObjects
    p0, p1 = np.zeros((len(objs), 3)), np.zeros((len(objs), 3))
    r, exact = np.zeros(len(objs)), np.zeros(len(objs), dtype=np.int32)
    for i, g in enumerate(objs):
        s = g.geometry
        if isinstance(s, coal.Halfspace):
            continue
        if isinstance(s, (coal.Capsule, coal.Cylinder)):
            half, r[i], exact[i] = s.halfLength * np.array([0.0, 0.0, 1.0]), s.radius, isinstance(s, coal.Capsule)
        elif isinstance(s, coal.Sphere):
            half, r[i], exact[i] = np.zeros(3), s.radius, 1
        elif isinstance(s, coal.Box):
            h = np.array(s.halfSide, dtype=float)
            k = int(np.argmax(h))
            half = np.zeros(3)
            half[k] = h[k]
            r[i] = float(np.hypot(*np.delete(h, k)))
        elif isinstance(s, coal.ConvexBase):      # a mesh's convex cover: the containing cylinder's capsule
            axis, H, r[i] = containing_cylinder(s)
            half = axis * H
        else:
            raise RuntimeError(f"collision shape {type(s).__name__} of {g.name}: no containing capsule")
        p0[i], p1[i] = np.array(g.placement.act(-half)), np.array(g.placement.act(half))
    return p0, p1, r, exact


def _homogeneous(M) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(M.homogeneous, dtype=float))


class CompiledClearanceCheck(ClearanceCheck):
    """The C++ kernel (``native/validity_kernel.cpp``); see the module docstring."""

    SHAPES = {coal.Box: 0, coal.Cylinder: 1, coal.Capsule: 2, coal.Sphere: 3, coal.Halfspace: 4,
              coal.ConvexBase: 5, coal.Convex: 5}

    def __init__(self, model: RobotModel, walls=None, lib: ctypes.CDLL | None = None,
                 max_spheres: int = KERNEL_MAX_SPHERES, capsules: bool = True) -> None:
        super().__init__(model, walls)
        from onboard.model.native.build import load_kernel

        self._lib = lib or load_kernel()
        if self._lib is None:
            raise RuntimeError("the compiled validity kernel is not available (no C++ compiler?)")
        pm = model.model
        nj = pm.njoints
        jparent = np.array([pm.parents[j] for j in range(nj)], dtype=np.int32)
        jtype = np.zeros(nj, dtype=np.int32)
        jaxis = np.zeros((nj, 3))
        for j in range(1, nj):
            jm = pm.joints[j]
            name = jm.shortname()
            axis = getattr(jm.extract(), "axis", None)
            if name.startswith("JointModelR"):
                jtype[j] = 0
            elif name.startswith("JointModelP"):
                jtype[j] = 1
            else:
                raise RuntimeError(f"joint {pm.names[j]} ({name}): the kernel handles revolute and prismatic only")
            if axis is None:
                axis = np.eye(3)["XYZ".index(name[-1])]
            jaxis[j] = axis
        jplace = np.array([_homogeneous(pm.jointPlacements[j]) for j in range(nj)])
        jq = np.array([pm.joints[j].idx_q if j > 0 else -1 for j in range(nj)], dtype=np.int32)
        objs = model.geom.geometryObjects
        ng = len(objs)
        gjoint = np.array([g.parentJoint for g in objs], dtype=np.int32)
        gplace = np.array([_homogeneous(g.placement) for g in objs])
        gshape = np.zeros(ng, dtype=np.int32)
        gparam = np.zeros((ng, 4))
        for i, g in enumerate(objs):
            s = g.geometry
            kind = self.SHAPES.get(type(s))
            if kind is None:
                raise RuntimeError(f"collision shape {type(s).__name__} of {g.name}: not handled by the kernel")
            gshape[i] = kind
            if kind == 0:
                gparam[i, :3] = np.asarray(s.halfSide)
            elif kind in (1, 2):
                gparam[i, :2] = (s.radius, s.halfLength)
            elif kind == 3:
                gparam[i, 0] = s.radius
            elif kind == 4:
                gparam[i, :3] = np.asarray(s.n)
                gparam[i, 3] = s.d
            # kind 5, a convex cover: its vertices are handed over after creation (vk_set_convex)
        # bounding spheres (as robot_model.py, _build_bounds): the containing cylinder in n pieces
        sjoint, slocal, srad, spheres_of = [], [], [], {}
        clocal, crad = np.zeros((ng, 3)), np.zeros(ng)   # and one sphere around the whole object
        for gid, g in enumerate(objs):
            if gshape[gid] == 4:
                continue
            axis, H, rho = containing_cylinder(g.geometry)
            clocal[gid] = np.array(g.placement.act(np.zeros(3)))
            crad[gid] = math.hypot(H, rho)
            n = 1 if H <= rho else min(math.ceil(H / rho), max_spheres)
            half = H / n
            spheres_of[gid] = []
            for k in range(n):
                spheres_of[gid].append(len(srad))
                sjoint.append(g.parentJoint)
                slocal.append(np.array(g.placement.act(axis * (-H + (2 * k + 1) * half))))
                srad.append(math.hypot(half, rho))
        pa, pb, start, spa, spb = [], [], [0], [], []
        for k in self.pairs.tolist():
            p = model.geom.collisionPairs[k]
            a, b = p.first, p.second
            pa.append(a)
            pb.append(b)
            if gshape[a] == 4 or gshape[b] == 4:
                plane, other = (a, b) if gshape[a] == 4 else (b, a)
                for s in spheres_of[other]:
                    spa.append(s)
                    spb.append(plane)
            else:
                for sa in spheres_of[a]:
                    for sb in spheres_of[b]:
                        spa.append(sa)
                        spb.append(sb)
            start.append(len(spa))
        frames = walls.frames if walls is not None else []
        wjoint, wplace, wbjoint, wbplace, wlo, whi, wrad = [], [], [], [], [], [], []
        for arm, frame in frames:
            f = pm.frames[model.frame_ids[frame]]
            b = pm.frames[model.frame_ids[model.description.arm(arm).base_frame]]
            wjoint.append(f.parentJoint)
            wplace.append(_homogeneous(f.placement))
            wbjoint.append(b.parentJoint)
            wbplace.append(_homogeneous(b.placement))
            wlo.append(walls.lower[arm])
            whi.append(walls.upper[arm])
            wrad.append(walls.radius[arm])
        i32 = lambda v: np.ascontiguousarray(v, dtype=np.int32)  # noqa: E731
        f64 = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
        # keep the arrays alive only for the call: the kernel copies everything
        args = [nj, i32(jparent), i32(jtype), f64(jaxis), f64(jplace), i32(jq),
                ng, i32(gjoint), f64(gplace), i32(gshape), f64(gparam),
                len(srad), i32(sjoint), f64(np.array(slocal).reshape(-1, 3)), f64(srad),
                len(pa), i32(pa), i32(pb), i32(start), i32(spa), i32(spb),
                len(wjoint), i32(wjoint), f64(np.array(wplace).reshape(-1, 16)), i32(wbjoint),
                f64(np.array(wbplace).reshape(-1, 16)), f64(np.array(wlo).reshape(-1, 3)),
                f64(np.array(whi).reshape(-1, 3)), f64(wrad), model.nq, f64(clocal), f64(crad)]
        c_args = [a if isinstance(a, int) else a.ctypes.data_as(ctypes.c_void_p) for a in args]
        self._handle = ctypes.c_void_p(self._lib.vk_new(*c_args))
        self._convex = []   # the vertex arrays handed over (kept alive with the kernel)
        for i, g in enumerate(objs):
            if gshape[i] == 5:
                pts = np.ascontiguousarray(convex_points(g.geometry), dtype=np.float64)
                self._convex.append(pts)
                if self._lib.vk_set_convex(self._handle, i, len(pts), pts.ctypes.data_as(ctypes.c_void_p)) != 0:
                    self._lib.vk_free(self._handle)
                    raise RuntimeError(f"collision shape of {g.name}: the kernel could not rebuild its hull")
        if capsules:
            k0, k1, kr, kx = containing_capsules(model)
            self._lib.vk_set_capsules(self._handle, *(a.ctypes.data_as(ctypes.c_void_p)
                                                      for a in (f64(k0), f64(k1), f64(kr), i32(kx))))
        self._n_pairs = len(pa)
        self._q = np.zeros(model.nq)
        self._q_ptr = self._q.ctypes.data_as(ctypes.c_void_p)
        self._check = self._lib.vk_check
        self._check_free = self._lib.vk_check_free
        self._owner = None   # the FreeJointCheck whose template the kernel holds

    def __del__(self) -> None:
        h = getattr(self, "_handle", None)
        if h is not None and h.value:
            self._lib.vk_free(h)
            self._handle = None

    def set_margins(self, robot_m: float, ground_m: float, wall_pad_m: float = 0.0) -> None:
        self.requested = (robot_m, ground_m, wall_pad_m)
        self.margins = (robot_m + SLACK_M, ground_m + SLACK_M, wall_pad_m)
        per_pair = np.concatenate([np.full(len(self.robot_pairs), robot_m + SLACK_M),
                                   np.full(len(self.ground_pairs), ground_m + SLACK_M)])
        self._lib.vk_set_margins(self._handle, per_pair.ctypes.data_as(ctypes.c_void_p),
                                 ctypes.c_double(wall_pad_m))
        self._owner = None   # a free-joint view re-checks its margins before its next call

    def _blocker(self, code: int) -> Blocker | None:
        if code < 0:
            return None
        if code < self._n_pairs:
            return self._pair_blocker(int(self.pairs[code]))
        return self._wall_blocker(code - self._n_pairs)

    def check(self, q: np.ndarray) -> Blocker | None:
        self._q[:] = q
        return self._blocker(self._check(self._handle, self._q_ptr))

    def for_free_joints(self, template: np.ndarray, free: np.ndarray) -> FreeJointCheck:
        return _CompiledFreeJointCheck(self, template, free)

    def exact_queries(self) -> int:
        return int(self._lib.vk_exact_queries(self._handle))


def clearance_check(model: RobotModel, walls=None, prefer_compiled: bool = True) -> ClearanceCheck:
    """The compiled check where it is built (or can be built), else the pure-Python one."""
    if prefer_compiled and os.environ.get("DUALARM_PURE_PYTHON", "") not in ("1", "true", "yes"):
        try:
            return CompiledClearanceCheck(model, walls)
        except RuntimeError:
            pass
    return PythonClearanceCheck(model, walls)


@dataclass(frozen=True)
class MeasureEntry:
    """One pair from :meth:`CompiledMeasure.measure`: the exact distance, witness points (``point_first`` on
    ``geom.collisionPairs[pair_index].first``), and ``gradient`` = d(distance)/dq (None: touching, no normal)."""

    pair_index: int
    distance_m: float
    point_first: np.ndarray
    point_second: np.ndarray
    gradient: np.ndarray | None


class CompiledMeasure:
    """The supervisor's collision measure at one configuration in one C++ call (issue 14 item 2): every pair
    of both arms (robot and ground) closer than a horizon, and the closest robot and ground pair of each arm,
    each with its exact coal distance, witness points and distance gradient n^T (J_1 - J_2) over all joints
    (the kernel's own FK and point Jacobians; ``native/validity_kernel.cpp``, ``vk_measure``). The same pairs
    and distances as ``RobotModel.near_pairs_pruned`` / ``min_distance`` (``tests/test_model_measure.py``)."""

    def __init__(self, model: RobotModel, lib: ctypes.CDLL | None = None) -> None:
        self.check = CompiledClearanceCheck(model, None, lib=lib)
        self.model = model
        self._lib = self.check._lib
        self.pairs = self.check.pairs                   # kernel index -> geom.collisionPairs index
        groups = np.zeros(len(self.pairs), dtype=np.int32)
        self.group_names: list[tuple[str, bool]] = []
        for arm in model.arms:
            for ground in (False, True):
                members = set(model.group_ground_pairs[arm] if ground else model.robot_pairs[arm])
                bit = 1 << len(self.group_names)
                self.group_names.append((arm, ground))
                for i, k in enumerate(self.pairs.tolist()):
                    if k in members:
                        groups[i] |= bit
        self._lib.vk_set_groups(self.check._handle, len(self.group_names), groups.ctypes.data_as(ctypes.c_void_p))
        n, nq = len(self.pairs), model.nq
        self._q = np.zeros(nq)
        self._k = np.zeros(n, dtype=np.int32)
        self._d = np.zeros(n)
        self._p = np.zeros((n, 6))
        self._g = np.zeros((n, nq))
        self._has_g = np.zeros(n, dtype=np.int32)
        self._closest = np.zeros(len(self.group_names), dtype=np.int32)
        self._args = [a.ctypes.data_as(ctypes.c_void_p) for a in (self._k, self._d, self._p, self._g, self._has_g,
                                                                   self._closest)]
        self._fn = self._lib.vk_measure
        self._fn.restype = ctypes.c_int
        self._max = ctypes.c_int(n)
        self._slack = ctypes.c_double(1e-9)
        self.set_coherence(True)

    def set_coherence(self, on: bool) -> None:
        """Temporal coherence (on by default): a pair's last exact distance, less how far the joints moved since
        can have brought its two objects together (each joint's reach, from the kinematic tree and the objects'
        bounding spheres), is a lower bound of its distance now: at a tick's small step it proves most pairs are
        not an arm's closest without a GJK call. The result is the same exact measure (``tests/
        test_safety_kill_self_collision.py`` checks it along joint paths against every pair); off: the spheres'
        bounds alone."""
        qmax = np.ascontiguousarray(np.maximum(np.abs(self.model.lower), np.abs(self.model.upper)), dtype=float)
        self._qmax = qmax   # kept alive with the kernel's handle (it copies the weights, not this)
        self._lib.vk_set_coherence(self.check._handle, int(bool(on)), qmax.ctypes.data_as(ctypes.c_void_p))

    def measure(self, q: np.ndarray, horizon_m: float
                ) -> tuple[list[MeasureEntry], dict[tuple[str, bool], MeasureEntry]] | None:
        """(every pair closer than ``horizon_m``, closest first; the closest pair of each (arm, ground) group),
        or None for a non-finite ``q`` (the caller's fallback evaluates it)."""
        raw = self.measure_arrays(q, horizon_m)
        if raw is None:
            return None
        pairs, d, p, g, has_g, closest = raw
        entries = {int(k): MeasureEntry(int(k), float(d[i]), p[i, :3], p[i, 3:], g[i] if has_g[i] else None)
                   for i, k in enumerate(pairs.tolist())}
        near = sorted((e for e in entries.values() if e.distance_m < horizon_m), key=lambda e: e.distance_m)
        return near, {name: entries[c] for name, c in closest.items()}

    def measure_arrays(self, q: np.ndarray, horizon_m: float):
        """The raw result: (pair indices, distances, witness points (n, 6: first, second), gradients (n, nq),
        has-gradient flags, {(arm, ground): pair index of its closest}), fresh arrays; None for a non-finite
        ``q``."""
        self._q[:] = q
        n = self._fn(self.check._handle, self._q.ctypes.data_as(ctypes.c_void_p), ctypes.c_double(horizon_m),
                     self._slack, self._max, *self._args)
        if n < 0:
            return None
        pairs = self.pairs[self._k[:n]]
        closest = {name: int(self.pairs[c]) for name, c in zip(self.group_names, self._closest.tolist(), strict=True)
                   if c >= 0}
        return pairs, self._d[:n].copy(), self._p[:n].copy(), self._g[:n].copy(), self._has_g[:n].copy(), closest
