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

``algorithm`` picks another OMPL planner for the same query (``PLANNERS``; ``bench/bench_planner.py``
compares them); RRT-Connect is the paper's and the default. Every OMPL object is local to one call and
released before it returns (``_release``), so none is alive at interpreter exit (nanobind's "leaked
instances" report; see also the ``gc.unfreeze`` at exit below) and a cancelled search ends inside the call.
"""

from __future__ import annotations

import atexit
import gc
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

ou.setLogLevel(ou.LogLevel.LOG_NONE)  # OMPL's console chatter; outcomes are returned, not logged

# The service freezes its start-up heap (gc.freeze: fewer collections while the loop runs). Frozen objects are
# never collected, not even at exit, so OMPL's bindings would outlive the interpreter's teardown and nanobind
# would print its wall of "leaked instances / types / functions": unfreeze at exit, and the final collection
# releases them (no message needs to be suppressed).
atexit.register(gc.unfreeze)

# name -> (constructor, has setRange): the single-query planners of the OMPL 2 bindings worth comparing here
PLANNERS = {
    "RRTConnect": (og.RRTConnect, True),
    "RRT": (og.RRT, True),
    "BKPIECE1": (og.BKPIECE1, True),
    "LBKPIECE1": (og.LBKPIECE1, True),
    "KPIECE1": (og.KPIECE1, True),
    "AORRTC": (og.AORRTC, True),
}


def seed_ompl(seed: int) -> None:
    """Seed OMPL's random number generators (tests: a search that runs the same way every time)."""
    ou.RNG.setSeed(int(seed))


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
    states_checked: int = 0  # validity checks during the search and the shortcutting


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
    algorithm: str = "RRTConnect",
    max_states: int | None = None,
) -> RrtOutcome:
    """Plan from ``start`` to ``goal`` (both in the free joints, both assumed valid) within ``time_limit_s``.

    ``is_valid(x)`` gets the free joints as an array (or, if it has ``buffer`` and ``raw`` attributes, OMPL
    fills ``is_valid.buffer`` and calls ``is_valid.raw()``: no array per state); ``should_stop()`` is polled
    by OMPL and ends the search early (cancellation). ``max_states``: also stop after this many validity
    checks (a budget that does not depend on the machine's speed, for tests; the checks past it fail)."""
    objs: dict = {}
    try:
        return _plan(objs, box, start, goal, is_valid, motion_check_step_rad, range_rad, simplify_time_s,
                     time_limit_s, should_stop, algorithm, max_states)
    finally:
        _release(objs)


def _release(objs: dict) -> None:
    """Free the OMPL objects of one call, planner first (it refers to the space information)."""
    for name in ("simplifier", "path", "planner", "ss", "si", "space"):
        objs.pop(name, None)
    objs.clear()


def _plan(objs, box, start, goal, is_valid, motion_check_step_rad, range_rad, simplify_time_s, time_limit_s,
          should_stop, algorithm, max_states) -> RrtOutcome:
    dim = box.dim
    if algorithm not in PLANNERS:
        raise ValueError(f"planning.algorithm = {algorithm!r}: use one of {', '.join(PLANNERS)}")
    space = objs["space"] = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(box.lower[i]))
        bounds.setHigh(i, float(box.upper[i]))
    space.setBounds(bounds)
    ss = objs["ss"] = og.SimpleSetup(space)
    count = [0]
    # a budget in checks: past it every state is invalid (nothing more can be added, so no path can use an
    # unchecked state) and the termination condition ends the search; the shortcutting afterwards is free
    cap = [max_states if max_states is not None else -1]
    buf, raw = getattr(is_valid, "buffer", None), getattr(is_valid, "raw", None)
    rng_dim = range(dim)
    if buf is not None and raw is not None:
        def checker(s) -> bool:
            count[0] += 1
            if 0 <= cap[0] < count[0]:
                return False
            for i in rng_dim:
                buf[i] = s[i]
            return raw()
    else:
        def checker(s) -> bool:
            count[0] += 1
            if 0 <= cap[0] < count[0]:
                return False
            return bool(is_valid(_to_array(s, dim)))
    ss.setStateValidityChecker(checker)
    si = objs["si"] = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(min(1.0, motion_check_step_rad / space.getMaximumExtent()))
    make, has_range = PLANNERS[algorithm]
    planner = objs["planner"] = make(si)
    if range_rad > 0.0 and has_range:
        planner.setRange(range_rad)
    ss.setPlanner(planner)
    s0, s1 = space.allocState(), space.allocState()
    for i in range(dim):
        s0[i] = float(start[i])
        s1[i] = float(goal[i])
    ss.setStartAndGoalStates(s0, s1)
    ptc = objs["ptc"] = ob.plannerOrTerminationCondition(
        ob.PlannerTerminationCondition(lambda: bool(should_stop()) or 0 <= cap[0] <= count[0]),
        ob.timedPlannerTerminationCondition(max(time_limit_s, 1e-3)),
    )
    t0 = time.perf_counter()
    status = ss.solve(ptc)
    solve_s = time.perf_counter() - t0
    cap[0] = -1
    text = status.asString()
    if not ss.haveExactSolutionPath():
        return RrtOutcome(False, text, None, 0, solve_s, 0.0, count[0])
    path = objs["path"] = ss.getSolutionPath()
    n_raw = path.getStateCount()
    states = path.getStates()
    ends = (_to_array(states[0], dim), _to_array(states[-1], dim)) if n_raw else None
    if ends is None or not (np.allclose(ends[0], start, atol=1e-9) and np.allclose(ends[1], goal, atol=1e-9)):
        # seen with AORRTC after "Invalid goal": a "solution" that does not join start and goal
        return RrtOutcome(False, f"{text} (its path does not join start and goal)", None, 0, solve_s, 0.0, count[0])
    t1 = time.perf_counter()
    if simplify_time_s > 0.0 and n_raw > 2:
        simplifier = objs["simplifier"] = og.PathSimplifier(si)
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
    return RrtOutcome(True, text, np.array(waypoints), n_raw, solve_s, simplify_s, count[0])
