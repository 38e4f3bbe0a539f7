"""OMPL RRT-Connect in a box of joint space, then shortcutting (paper 4.4: "OMPL ... RRT-Connect").

RRT-Connect (Kuffner & LaValle 2000) grows one tree from the start and one from the goal, each step
extending a tree towards a random sample by at most ``range`` and then greedily connecting the other tree to
the new state. Motions are checked by OMPL's discrete motion validator: states every ``resolution *
max_extent`` along the straight segment (we set the fraction so that the spacing is
``motion_check_step_rad`` in joint-space L2).

The found path is shortened with OMPL's ``PathSimplifier.reduceVertices`` (random shortcuts between vertices,
each shortcut checked with the same motion validator) and ``collapseCloseVertices``, but deliberately *not*
with ``simplify``/``smoothBSpline``: the B-spline pass inserts many vertices, and the executor stops at
every vertex. A final greedy pass (:func:`_greedy_shortcut`) connects each kept vertex to the farthest later
vertex it can reach in a straight line.

The state space is only the free joints (12 for both arms, 6 with one arm locked); :class:`JointBox` maps them
into the full configuration, where the locked and non-arm joints keep their start values.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

ou.setLogLevel(ou.LogLevel.LOG_NONE)  # OMPL's console chatter; outcomes are returned, not logged


@dataclass(frozen=True)
class JointBox:
    """The free joints: indices into the full configuration and their bounds."""

    indices: np.ndarray  # into the full q
    lower: np.ndarray
    upper: np.ndarray

    @property
    def dim(self) -> int:
        return int(len(self.indices))


@dataclass(frozen=True)
class RrtOutcome:
    solved: bool
    status: str  # OMPL's PlannerStatus text (e.g. "Exact solution", "Timeout")
    waypoints: np.ndarray | None  # (k, dim) in the free joints, start and goal included
    raw_vertex_count: int
    solve_time_s: float
    simplify_time_s: float


def _to_array(state: ob.State, dim: int) -> np.ndarray:
    return np.array([state[i] for i in range(dim)])


def _greedy_shortcut(waypoints: list[np.ndarray], motion_ok: Callable[[np.ndarray, np.ndarray], bool]) -> list:
    out = [waypoints[0]]
    i = 0
    while i < len(waypoints) - 1:
        j = len(waypoints) - 1
        while j > i + 1 and not motion_ok(waypoints[i], waypoints[j]):
            j -= 1
        out.append(waypoints[j])
        i = j
    return out


def plan_rrt_connect(
    box: JointBox,
    start: np.ndarray,
    goal: np.ndarray,
    is_valid: Callable[[np.ndarray], bool],
    motion_check_step_rad: float,
    range_rad: float,
    simplify_time_s: float,
    time_limit_s: float,
    should_stop: Callable[[], bool] = lambda: False,
) -> RrtOutcome:
    """Plan from ``start`` to ``goal`` (both in the free joints, both assumed valid) within ``time_limit_s``.

    ``is_valid(x)`` gets the free joints as an array; ``should_stop()`` is polled by OMPL and ends the
    search early (cancellation)."""
    dim = box.dim
    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(box.lower[i]))
        bounds.setHigh(i, float(box.upper[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(is_valid(_to_array(s, dim))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(min(1.0, motion_check_step_rad / space.getMaximumExtent()))
    planner = og.RRTConnect(si)
    if range_rad > 0.0:
        planner.setRange(range_rad)
    ss.setPlanner(planner)
    s0, s1 = space.allocState(), space.allocState()
    for i in range(dim):
        s0[i] = float(start[i])
        s1[i] = float(goal[i])
    ss.setStartAndGoalStates(s0, s1)
    ptc = ob.plannerOrTerminationCondition(
        ob.PlannerTerminationCondition(lambda: bool(should_stop())),
        ob.timedPlannerTerminationCondition(max(time_limit_s, 1e-3)),
    )
    t0 = time.perf_counter()
    status = ss.solve(ptc)
    solve_s = time.perf_counter() - t0
    text = status.asString()
    if not ss.haveExactSolutionPath():
        return RrtOutcome(False, text, None, 0, solve_s, 0.0)
    path = ss.getSolutionPath()
    raw = path.getStateCount()
    t1 = time.perf_counter()
    if simplify_time_s > 0.0 and raw > 2:
        simplifier = og.PathSimplifier(si)
        simplifier.reduceVertices(path)
        simplifier.collapseCloseVertices(path)
    waypoints = [_to_array(s, dim) for s in path.getStates()]
    if len(waypoints) > 2:

        def motion_ok(a: np.ndarray, b: np.ndarray) -> bool:
            sa, sb = space.allocState(), space.allocState()
            for k in range(dim):
                sa[k] = float(a[k])
                sb[k] = float(b[k])
            return bool(si.checkMotion(sa, sb))

        waypoints = _greedy_shortcut(waypoints, motion_ok)
    simplify_s = time.perf_counter() - t1
    return RrtOutcome(True, text, np.array(waypoints), raw, solve_s, simplify_s)
