"""Configuration-switch planner (paper 4.4, 5.3): request checks, RRT-Connect, dense re-validation, timing.

``SwitchPlanner.plan(q_start, request)`` is synchronous pure computation (no threads, no I/O); the worker
thread (``switch.py``) runs it off the control loop. Steps:

1. Check the request: vector shapes, preset names, joint limits of start and goal, clearance of start (the
   error names the closest pair) and goal. Any failure raises a named :class:`PlanningError`: no motion.
   A random safe goal (paper 5.3) is drawn from the part of the free space the start can reach: a seeded
   valid sample inside the walls that joins the start's roadmap component (``random_configuration.py``).
2. The roadmap of the walled free space (``roadmap.py``; requests of both arms): start and goal joined
   (by a straight motion, or, hemmed in, a short search to the nearest nodes) to the same component give a
   path at once (graph path, then straight shortcuts). Joined to different components (and the request's
   grippers and flippers as in the roadmap's template): RRT-Connect still gets ``disconnected_search_s``,
   then :class:`GoalNotConnectedError` says which arm and what blocks it (``reasons.py``).
3. Otherwise ``algorithm`` (RRT-Connect) over the free joints (both arms: 12; one arm locked: 6) with
   validity "within limits and d >= threshold + pad" (``validity.py``), where pad = min(clearance_pad_m,
   the start's and goal's own margins) so that a start or goal that is valid but nearer than threshold +
   clearance_pad_m is still reachable; then shortcutting (``rrt_connect.py``).
4. Re-validate every state of the path at ``dense_step_rad`` (``dense_validation.py``, the clearance check
   at the thresholds themselves). A path that fails is discarded and the search repeated while the budget
   lasts; none that passes within the budget is :class:`NoPathFoundError`.
5. Time-parameterise (``time_parameterization.py``) within ``velocity_scaling`` x URDF velocity limits and
   ``acceleration_scaling`` x ``acceleration_limit_rad_s2``, from rest to rest.

Thread safety: a RobotModel holds its own Pinocchio data, so give the planner a model instance of its own (the
worker does), never the control loop's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from onboard.model.collision_check import CompiledClearanceCheck
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.planning.config import PlannerConfig
from onboard.planning.dense_validation import WALL_TOLERANCE_M, DenseCheck, validate_dense
from onboard.planning.errors import (
    GoalInCollisionError,
    GoalNotConnectedError,
    GoalOutsideLimitsError,
    GoalOutsideWallsError,
    NoPathFoundError,
    PlanningCancelledError,
    StartInCollisionError,
    StartOutsideLimitsError,
)
from onboard.planning.random_configuration import random_reachable_configuration
from onboard.planning.reasons import disconnection_reason
from onboard.planning.request import SwitchRequest, check_configuration, resolve_goal
from onboard.planning.roadmap import Roadmap, RoadmapSettings, cache_path, roadmap_key, settings_dict
from onboard.planning.rrt_connect import JointBox, plan_rrt_connect
from onboard.planning.rrt_connect import _greedy_shortcut as _greedy
from onboard.planning.time_parameterization import JointTrajectory, parameterize
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls


@dataclass(frozen=True)
class PlannedPath:
    """A validated, timed configuration switch. ``waypoints``: (k, nq) full configurations, start first."""

    waypoints: np.ndarray
    trajectory: JointTrajectory
    dense: DenseCheck
    goal: np.ndarray
    attempts: int  # RRT-Connect runs (> 1 when a path failed dense re-validation)
    dense_failures: int
    search_time_s: float  # RRT-Connect + shortcutting, all attempts
    validation_time_s: float  # dense re-validation, all attempts
    total_time_s: float  # the whole request, checks included
    threshold_m: float = 0.05  # clearance this path keeps (below the nominal one only if the start was nearer)
    ground_threshold_m: float = 0.02
    method: str = "search"  # "roadmap", or the OMPL planner that found it ("RRTConnect", ...)

    @property
    def length_rad(self) -> float:
        """Joint-space length: sum over segments of the L2 norm of the joint change."""
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))


def joint_limit_error(model: RobotModel, q: np.ndarray, what: str, cls: type) -> Exception | None:
    bad = np.nonzero((q < model.lower) | (q > model.upper))[0]
    if not bad.size:
        return None
    i = int(bad[0])
    return cls(
        f"{what}: {model.joint_names[i]} = {q[i]:.4f} rad is outside [{model.lower[i]:.4f}, "
        f"{model.upper[i]:.4f}]; choose a {what} within the joint limits"
    )


class SwitchPlanner:
    def __init__(
        self,
        model: RobotModel,
        presets: Presets | None = None,
        config: PlannerConfig | None = None,
        threshold_m: float = 0.05,
        ground_threshold_m: float = 0.02,
        safety: SafetyConfig | None = None,
    ) -> None:
        """``safety``: the supervisor's config. With it, paths stay inside its walls, and a start that is already
        nearer than the threshold (the supervisor lets teleop stop anywhere down to d0) is accepted down to
        ``d0``; the path then keeps at least the start's own clearance and never less than d0."""
        self.model = model
        self.floor_m = safety.d0_m if safety is not None else threshold_m
        self.ground_floor_m = safety.ground_d0_m if safety is not None else ground_threshold_m
        self.presets = presets
        self.config = config or PlannerConfig()
        # with the safety config, planned paths also stay inside the supervisor's workspace walls
        self.safety = safety
        walls = Walls(model, safety, 0.005) if safety is not None else None
        self.validity = StateValidity(model, threshold_m, ground_threshold_m, walls)
        self.roadmap: Roadmap | None = None  # set by build_roadmap (possibly from another thread)
        self.roadmap_settings = RoadmapSettings(nodes=self.config.roadmap_nodes)
        self.max_states: int | None = None  # tests: a search budget in validity checks (machine-independent)
        self._template: np.ndarray | None = None  # the roadmap's template and seeds, when given (child build)
        self._seeds: list[np.ndarray] | None = None

    # ------------------------------------------------------------------ roadmap
    def template(self) -> np.ndarray:
        """The non-planning joints the roadmap is built for: the first presets' (grippers, flippers)."""
        if self._template is not None:
            return self._template.copy()
        if self.presets is None:
            return self.model.neutral()
        return self.presets.full_configuration({a: self.presets.names(a)[0] for a in self.model.arms},
                                               open_grippers=False)

    def roadmap_seeds(self) -> list[np.ndarray]:
        """Nodes the roadmap starts from: every combination of the arms' presets (planning joints)."""
        if self._seeds is not None:
            return [x.copy() for x in self._seeds]
        if self.presets is None:
            return []
        free = self.model.planning_q_indices
        base = self.template()
        combos: list[dict[str, str]] = [{}]
        for a in self.model.arms:
            combos = [{**c, a: n} for c in combos for n in self.presets.names(a)]
        return [self.presets.full_configuration(c, base, open_grippers=False)[free] for c in combos]

    def roadmap_key(self) -> str:
        m, v, cfg = self.model, self.validity, self.config
        walls = None
        if v.walls is not None:
            walls = {"frames": v.walls.frames, "lower": {a: list(x) for a, x in v.walls.lower.items()},
                     "upper": {a: list(x) for a, x in v.walls.upper.items()}}
        return roadmap_key({
            "urdf": m.urdf_text, "disabled": sorted(sorted(p) for p in m.disabled_pairs), "walls": walls,
            "thresholds": (v.threshold_m, v.ground_threshold_m), "pad": cfg.clearance_pad_m,
            "step": cfg.motion_check_step_rad, "joint_margin": cfg.joint_margin_rad,
            "template": self.template().tolist(), "seeds": [x.tolist() for x in self.roadmap_seeds()],
            "settings": settings_dict(self.roadmap_settings),
        })

    def build_roadmap(self, separate: bool = False, should_stop: Callable[[], bool] = lambda: False,
                      use_cache: bool | None = None, in_process: bool = False) -> Roadmap | None:
        """Load the roadmap from the cache or build it (module ``roadmap.py``), then use it.

        ``in_process``: build it in a child process (``roadmap_build.py``, lower CPU priority), so that the
        build does not hold this process's GIL (the control loop shares it); if that is not possible (the
        model's SRDF is not the default one, the child failed), fall back to building here. ``separate``: a
        build here runs beside planning in another thread, so it uses a clearance check of its own (the
        compiled one reads no Pinocchio data; the pure-Python one gets a RobotModel of its own, from the
        same URDF and the default SRDF). Returns None when ``roadmap_nodes`` is 0 or the build was stopped."""
        cfg = self.config
        if self.roadmap_settings.nodes <= 0:
            return None
        use_cache = cfg.roadmap_cache if use_cache is None else use_cache
        key = self.roadmap_key()
        path = cache_path(key)
        rm = Roadmap.load(path, key) if use_cache and path.exists() else None
        if rm is None and in_process:
            rm = self._build_in_child(key, should_stop)
        if rm is None and not should_stop():
            rm = self._build_here(key, separate, should_stop)
        if rm is None or should_stop():
            return None
        if use_cache and not path.exists():
            try:
                rm.save(path)
            except OSError:
                pass  # a read-only home: the roadmap still works, it is only rebuilt next start
        self.roadmap = rm
        return rm

    def _build_here(self, key: str, separate: bool, should_stop: Callable[[], bool]) -> Roadmap:
        cfg = self.config
        m, validity = self.model, self.validity
        if separate:
            if not isinstance(self.validity.check, CompiledClearanceCheck):
                # a model of its own (the Python path uses model.data): this robot's pairs and description
                m = RobotModel(self.model.urdf_path, self.model.srdf_path, description=self.model.description)
            walls = Walls(m, self.safety, 0.005) if self.safety is not None else None
            validity = StateValidity(m, self.validity.threshold_m, self.validity.ground_threshold_m, walls)
        free = m.planning_q_indices
        check = validity.clear_check(cfg.clearance_pad_m, cfg.clearance_pad_m).for_free_joints(self.template(), free)
        return Roadmap.build(check, m.lower[free] + cfg.joint_margin_rad, m.upper[free] - cfg.joint_margin_rad,
                             self.roadmap_seeds(), self.roadmap_settings, cfg.motion_check_step_rad, should_stop,
                             key)

    def _build_in_child(self, key: str, should_stop: Callable[[], bool]) -> Roadmap | None:
        import pickle
        import subprocess
        import sys
        import tempfile
        from pathlib import Path

        m = self.model
        job = {"urdf": str(m.urdf_path), "srdf": str(m.srdf_path) if m.srdf_path is not None else None,
               "description": m.description, "config": self.config, "threshold_m": self.validity.threshold_m,
               "ground_threshold_m": self.validity.ground_threshold_m, "safety": self.safety,
               "template": self.template(), "seeds": self.roadmap_seeds(), "settings": self.roadmap_settings,
               "key": key}
        with tempfile.TemporaryDirectory(prefix="dualarm-roadmap-") as d:
            job_path, out = Path(d) / "job.pickle", Path(d) / "roadmap.npz"
            job_path.write_bytes(pickle.dumps(job))
            try:
                child = subprocess.Popen([sys.executable, "-m", "onboard.planning.roadmap_build", str(job_path),
                                          str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            except OSError:
                return None
            while child.poll() is None:
                if should_stop():
                    child.terminate()
                    child.wait()
                    return None
                time.sleep(0.1)
            if child.returncode != 0 or not out.exists():
                return None
            return Roadmap.load(out, key)

    def _usable_roadmap(self, q_start: np.ndarray, request: SwitchRequest) -> Roadmap | None:
        """The roadmap for a request of both arms. Its edges hold for its template (grippers, flippers); with
        other values of those joints it still proposes paths, which the dense re-validation checks with the
        request's own values, but "not connected" is only said when the template matches."""
        rm = self.roadmap
        if rm is None or request.lock is not None:
            return None
        return rm

    # ------------------------------------------------------------------ checks
    def check_request(self, q_start: np.ndarray, request: SwitchRequest) -> np.ndarray:
        """Step 1 of the module docstring; returns the full goal configuration."""
        m = self.model
        q_start = check_configuration(m, q_start, "start configuration")
        if request.random_seed is not None:
            # paper 5.3: a random configuration that is safe (thresholds + pad), inside the walls and, with a
            # roadmap, in the part of the free space the start can reach
            rng = np.random.default_rng(request.random_seed)
            start_validity = self.start_validity(q_start)
            goal_q = random_reachable_configuration(
                m, self.validity, rng, q_start, self._usable_roadmap(q_start, request),
                self.config.motion_check_step_rad, self.roadmap_settings.connect_tries,
                pad_m=self.config.clearance_pad_m, margin_rad=self.config.joint_margin_rad,
                start_validity=start_validity, start_pads=self.pads(start_validity, q_start),
                join_search_s=JOIN_SEARCH_S)
            request = replace(request, goal_q=goal_q, random_seed=None)
        goal = resolve_goal(m, self.presets, q_start, request)
        err = joint_limit_error(m, q_start, "start configuration", StartOutsideLimitsError)
        if err:
            raise err
        err = joint_limit_error(m, goal, "goal", GoalOutsideLimitsError)
        if err:
            raise err
        robot, ground = self.validity.clearance(q_start)
        for bad, floor in ((robot, self.floor_m), (ground, self.ground_floor_m)):
            if bad.distance_m < floor:
                raise StartInCollisionError(
                    f"the arms are in collision now: {bad.body_arm} - {bad.body_other} at {bad.distance_m:.4f} m "
                    f"(below {floor:.3f} m); move them apart in joint mode first",
                    bad.pair,
                    bad.distance_m,
                )
        bad = self.validity.violation(goal)
        if bad is not None:
            raise GoalInCollisionError(
                f"goal ({request.describe()}) is in collision: {bad.body_arm} - {bad.body_other} at "
                f"{bad.distance_m:.4f} m (threshold {self._threshold_for(bad):.3f} m); choose another goal"
            )
        excess, frame = self.validity.wall_excess(goal)
        if excess > WALL_TOLERANCE_M:
            raise GoalOutsideWallsError(
                f"goal ({request.describe()}) puts {frame} {excess:.3f} m outside its workspace walls; "
                "choose another goal or widen the walls (safety.*_wall_*_m)"
            )
        return goal

    def start_validity(self, q_start: np.ndarray) -> StateValidity:
        """The validity a path from ``q_start`` keeps: the nominal thresholds, or, for a start inside the
        limited zone (d0 <= d < threshold), its own clearance less 1 mm (numerical slack), never below d0."""
        d_robot, d_ground = (r.distance_m for r in self.validity.clearance(q_start))
        thr = min(self.validity.threshold_m, max(self.floor_m, d_robot - 1e-3))
        gthr = min(self.validity.ground_threshold_m, max(self.ground_floor_m, d_ground - 1e-3))
        if (thr, gthr) == (self.validity.threshold_m, self.validity.ground_threshold_m):
            return self.validity
        return StateValidity(self.model, thr, gthr, self.validity.walls, check=self.validity.check)

    def pads(self, validity: StateValidity, *qs: np.ndarray) -> tuple[float, float]:
        """(clearance pad, wall pad) of a search whose end points are ``qs``: at most ``clearance_pad_m`` and at
        most half of each end point's own margin, so both stay strictly valid; a start at a wall (within its
        tolerance) is valid, so the wall pad may go down to minus that tolerance."""
        cfg = self.config
        pad = max(0.0, min(cfg.clearance_pad_m, *(0.5 * x for q in qs for x in validity.margins_m(q))))

        def wall_room(e: float) -> float:  # inside (e < 0): half the room; at/over the wall: just its excess
            return -0.5 * e if e < 0 else -e - 1e-4

        wall_pad = max(-WALL_TOLERANCE_M - 1e-4,
                       min(cfg.clearance_pad_m, *(wall_room(validity.wall_excess(q)[0]) for q in qs)))
        return pad, wall_pad

    def _threshold_for(self, r) -> float:
        return self.validity.ground_threshold_m if r.body_other == "ground" else self.validity.threshold_m

    # ------------------------------------------------------------------ planning
    def plan(
        self,
        q_start: np.ndarray,
        request: SwitchRequest,
        should_stop: Callable[[], bool] = lambda: False,
        budget_s: float | None = None,
    ) -> PlannedPath:
        t0 = time.perf_counter()
        cfg = self.config
        deadline = t0 + (cfg.budget_s if budget_s is None else budget_s)
        goal = self.check_request(q_start, request)
        q_start = np.asarray(q_start, dtype=float)
        m = self.model
        free = (
            m.planning_q_indices
            if request.lock is None
            else np.concatenate([m.arm_q_indices[a] for a in m.arm_q_indices if a != request.lock])
        )
        # search inside the limits by the joint gate's margin, widened to contain start and goal themselves
        lo = np.minimum(m.lower[free] + cfg.joint_margin_rad, np.minimum(q_start[free], goal[free]))
        hi = np.maximum(m.upper[free] - cfg.joint_margin_rad, np.maximum(q_start[free], goal[free]))
        box = JointBox(free, lo, hi)
        # a start inside the limited zone (d0 <= d < threshold): keep at least its own clearance (1 mm less, for
        # numerical slack), never less than d0
        validity = self.start_validity(q_start)
        thr, gthr = validity.threshold_m, validity.ground_threshold_m
        # the pad is at most half the start's and goal's own margins, so both stay strictly valid
        pad, wall_pad = self.pads(validity, q_start, goal)
        template = q_start.copy()
        check = validity.clear_check(pad, wall_pad).for_free_joints(template, free)
        dense_validity = validity

        def finish(waypoints: np.ndarray, dense: DenseCheck, method: str) -> PlannedPath:
            trajectory = parameterize(
                waypoints,
                cfg.velocity_scaling * m.velocity_limit,
                cfg.acceleration_scaling * cfg.acceleration_limit_rad_s2,
                cfg.jerk_limit_rad_s3,
            )
            return PlannedPath(waypoints, trajectory, dense, goal, attempts, dense_failures, search_s, validate_s,
                               time.perf_counter() - t0, thr, gthr, method)

        def full(xs: np.ndarray) -> np.ndarray:
            w = np.repeat(template[None, :], len(xs), axis=0)
            w[:, free] = xs
            w[-1] = np.where(np.isin(np.arange(m.nq), free), goal, template)
            return w

        attempts = 0
        dense_failures = 0
        search_s = 0.0
        validate_s = 0.0
        last = "no attempt"
        disconnected = None
        if np.max(np.abs(goal - q_start)) < 1e-12:
            dense = validate_dense(dense_validity, q_start[None, :], cfg.dense_step_rad, fast=True)
            return finish(q_start[None, :].copy(), dense, "none")
        # 2. the roadmap first
        rm = self._usable_roadmap(q_start, request)
        if rm is not None:
            ts = time.perf_counter()
            answer = roadmap_path(rm, q_start[free], goal[free], check, cfg.motion_check_step_rad,
                                  self.roadmap_settings.connect_tries, box)
            search_s += time.perf_counter() - ts
            if answer.path is not None:
                attempts += 1
                waypoints = full(answer.path)
                tv = time.perf_counter()
                dense = validate_dense(dense_validity, waypoints, cfg.dense_step_rad, fast=True)
                validate_s += time.perf_counter() - tv
                if dense.ok:
                    return finish(waypoints, dense, "roadmap")
                dense_failures += 1
                last = f"roadmap path, dense re-validation: {dense.describe()}"
            elif answer.disconnected and rm.matches(q_start):
                disconnected = answer
        # 3. sampling-based search; a roadmap that says "not connected" leaves it a short search only
        if disconnected is not None:
            deadline = min(deadline, time.perf_counter() + cfg.disconnected_search_s)
        while True:
            if should_stop():
                raise PlanningCancelledError(f"switch ({request.describe()}) cancelled before a path was found")
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                break
            attempts += 1
            out = plan_rrt_connect(
                box,
                q_start[free],
                goal[free],
                check,
                cfg.motion_check_step_rad,
                cfg.rrt_range_rad,
                cfg.simplify_time_s,
                remaining,
                should_stop,
                cfg.algorithm,
                self.max_states,
            )
            search_s += out.solve_time_s + out.simplify_time_s
            if not out.solved:
                last = f"{cfg.algorithm}: {out.status}"
                if should_stop():
                    raise PlanningCancelledError(f"switch ({request.describe()}) cancelled before a path was found")
                break
            waypoints = full(out.waypoints)
            waypoints[0] = q_start   # exactly the start (rrt_connect.py checked that the path joins both ends)
            tv = time.perf_counter()
            dense = validate_dense(dense_validity, waypoints, cfg.dense_step_rad, fast=True)
            validate_s += time.perf_counter() - tv
            if not dense.ok:
                dense_failures += 1
                last = f"dense re-validation: {dense.describe()}"
                if self.max_states is not None:
                    break  # a fixed budget in states is spent by one search
                continue
            return finish(waypoints, dense, cfg.algorithm)
        if disconnected is not None:
            reason = disconnection_reason(self.model, validity, q_start, goal, rm, disconnected, check,
                                          cfg.motion_check_step_rad, self.roadmap_settings.connect_tries)
            raise GoalNotConnectedError(
                f"({request.describe()}) cannot be reached inside the walls: {reason.text} "
                f"(answered in {time.perf_counter() - t0:.2f} s)", reason)
        raise NoPathFoundError(
            f"no collision-free path for ({request.describe()}) within {deadline - t0:.2f} s "
            f"({attempts} attempt(s), last: {last}); try another goal or move the arms apart first"
        )


@dataclass(frozen=True)
class RoadmapAnswer:
    path: np.ndarray | None  # free-joint waypoints, start and goal included
    start_nodes: list[int]
    goal_nodes: list[int]
    disconnected: bool  # both joined to major components, and to none in common


def shortcut(waypoints: list[np.ndarray], motion_ok: Callable[[np.ndarray, np.ndarray], bool],
             rng: np.random.Generator | None = None, tries: int = 0) -> list:
    """Connect each kept vertex to the farthest later vertex it reaches in a straight line (greedy); then
    ``tries`` random shortcuts between two points on different segments (as OMPL's
    ``PathSimplifier.shortcutPath``), each kept if its straight motion is valid."""
    out = _greedy(waypoints, motion_ok)
    for _ in range(tries if len(out) > 2 else 0):
        pts = np.array(out)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        a, b = np.sort(rng.uniform(0.0, cum[-1], size=2))
        i, j = (int(np.searchsorted(cum, v, side="right")) - 1 for v in (a, b))
        i, j = min(i, len(seg) - 1), min(j, len(seg) - 1)
        if j <= i:
            continue
        pa = pts[i] + (a - cum[i]) / max(seg[i], 1e-12) * (pts[i + 1] - pts[i])
        pb = pts[j] + (b - cum[j]) / max(seg[j], 1e-12) * (pts[j + 1] - pts[j])
        if np.linalg.norm(pb - pa) < 0.999 * (b - a) and motion_ok(pa, pb):
            out = [*out[: i + 1], pa, pb, *out[j + 1:]]
            out = [p for k, p in enumerate(out) if k == 0 or np.linalg.norm(p - out[k - 1]) > 1e-9]
    return _greedy(out, motion_ok) if tries else out


JOIN_SEARCH_S = 0.15  # RRT-Connect time for a start (or goal) that joins no roadmap node in a straight line
SHORTCUT_TRIES = 40  # random shortcuts of a roadmap path (its graph path zigzags between sparse nodes)
MAJOR_COMPONENT = 0.05  # a component with at least this fraction of the nodes counts when saying "not connected"


def roadmap_path(rm: Roadmap, x_start: np.ndarray, x_goal: np.ndarray, check, step_rad: float,
                 tries: int, box: JointBox | None = None) -> RoadmapAnswer:
    """Step 2 of the module docstring, in the free joints. With ``box``, a start or goal that joins no node
    in a straight line gets a short search to its nearest nodes (``Roadmap.join``)."""
    if check.motion_ok(x_start, x_goal, step_rad):
        return RoadmapAnswer(np.array([x_start, x_goal]), [], [], False)
    s_nodes, s_pre = rm.join(x_start, check, step_rad, tries, box, JOIN_SEARCH_S)
    g_nodes, g_pre = rm.join(x_goal, check, step_rad, tries, box, JOIN_SEARCH_S)
    common = rm.components(s_nodes) & rm.components(g_nodes)
    if s_nodes and g_nodes and common:
        nodes = rm.shortest_path([j for j in s_nodes if rm.component[j] in common],
                                 [j for j in g_nodes if rm.component[j] in common])
        if nodes is not None:
            head = [x_start] if s_pre is None else list(s_pre[:-1])   # s_pre ends at nodes[0]
            tail = [x_goal] if g_pre is None else list(g_pre[::-1][1:])   # g_pre runs goal -> nodes[-1]
            pts = [*head, *rm.nodes[nodes], *tail]
            pts = shortcut(pts, lambda a, b: check.motion_ok(a, b, step_rad), np.random.default_rng(len(pts)),
                           SHORTCUT_TRIES)
            return RoadmapAnswer(np.array(pts), s_nodes, g_nodes, False)
    n = max(1, len(rm.nodes))

    def major(nodes: list[int]) -> bool:
        return any(rm.component_sizes[int(rm.component[j])] >= MAJOR_COMPONENT * n for j in nodes)

    return RoadmapAnswer(None, s_nodes, g_nodes, bool(s_nodes and g_nodes and not common and major(s_nodes)
                                                      and major(g_nodes)))
