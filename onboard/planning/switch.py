"""The configuration switch as the control loop sees it: plan in a worker thread, then execute as a motion
source.

The control loop calls, per tick and never blocking:

    switch.request(q_measured, SwitchRequest(presets={a: "folded" for a in model.arms}))   # once, on the command
    q_desired = switch.step(now_s, q_measured, motion_allowed)   # every tick; None: hold
    status = switch.status()                                     # state, reason, progress 0..1, error

``request`` starts :meth:`SwitchPlanner.plan` on a daemon thread (its own RobotModel, so no Pinocchio data is
shared with the loop) with the configured budget; while it runs, ``step`` returns None (the arms hold). When a
path is ready ``step`` follows it through :class:`TrajectoryExecutor`; when the executor needs a re-plan
(resume after the arms moved), a new plan from the measured configuration to the same goal starts by itself.
``cancel`` ends planning or execution; ``abort`` (e-stop, stale input) likewise, with the reason recorded.

States (later reported over MAVLink as COMMAND_ACK in progress / accepted / failed): idle, planning,
executing, paused, done, failed.

At construction a second daemon thread loads the planner's roadmap of the walled free space (``roadmap.py``)
from the cache, or has a child process build it (``roadmap_build.py``: a build in this process would contend
with the control loop for the GIL); requests before it is ready plan with RRT-Connect alone. At interpreter
exit every live switch cancels its planning and roadmap threads and waits for them (``_shutdown``), so no
thread is inside OMPL or the kernel while Python finalises (that ended in a fatal error), and no OMPL object
outlives it.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
import weakref
from dataclasses import dataclass

import numpy as np

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.planning.config import PlannerConfig
from onboard.planning.errors import (
    ExecutionAbortedError,
    GoalNotConnectedError,
    NoPathFoundError,
    PlanningCancelledError,
    PlanningError,
)
from onboard.planning.executor import ExecutorState, TrajectoryExecutor
from onboard.planning.planner import PlannedPath, SwitchPlanner
from onboard.planning.request import SwitchRequest
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.motion_request import MotionRequest
from onboard.safety.walls import Walls

IDLE, PLANNING, EXECUTING, PAUSED, DONE, FAILED = "idle", "planning", "executing", "paused", "done", "failed"


@dataclass(frozen=True)
class SwitchStatus:
    state: str
    reason: str
    progress: float  # planning: elapsed / budget; executing: path fraction covered
    error: PlanningError | None = None
    path: PlannedPath | None = None
    request_id: int = 0
    roadmap_ready: bool = False  # the roadmap of the walled free space is built (preset switches: near-instant)


class ConfigurationSwitch:
    def __init__(
        self,
        model: RobotModel,
        presets: Presets | None,
        config: PlannerConfig | None = None,
        threshold_m: float = 0.05,
        ground_threshold_m: float = 0.02,
        planner_model: RobotModel | None = None,
        safety: SafetyConfig | None = None,
        build_roadmap: bool = True,
    ) -> None:
        """``model``: the control loop's model (used in ``step`` for the resume check). ``planner_model``: a
        separate instance for the worker thread (built from the same URDF, SRDF and description when not given).
        ``build_roadmap``: start the roadmap thread now (``config.roadmap_nodes`` > 0)."""
        self.config = config or PlannerConfig()
        self.model = model
        worker_model = planner_model or RobotModel(model.urdf_path, model.srdf_path, description=model.description)
        if worker_model is model:
            raise ValueError(
                "planner_model must not be the control loop's RobotModel (Pinocchio data is not "
                "thread-safe); pass a second instance"
            )
        worker_presets = Presets(worker_model, presets.path) if presets is not None else None
        # with ``safety``, planned paths also stay inside the supervisor's workspace walls
        self.planner = SwitchPlanner(worker_model, worker_presets, self.config, threshold_m, ground_threshold_m,
                                     safety)
        self.validity = StateValidity(model, threshold_m, ground_threshold_m)
        self._lock = threading.Lock()
        self._stop = threading.Event()   # ends the roadmap thread (exit)
        self._roadmap_thread: threading.Thread | None = None
        self._state = IDLE
        self._reason = ""
        self._error: PlanningError | None = None
        self._path: PlannedPath | None = None
        self._executor: TrajectoryExecutor | None = None
        self._request: SwitchRequest | None = None
        self._request_id = 0
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self._plan_started = 0.0
        self._plan_budget = self.config.budget_s
        self._roadmap_stop = threading.Event()   # ends this planner's roadmap build (a reconfiguration)
        # the planner's model (Pinocchio and kernel data) is used by one thread at a time: a plan worker, or the
        # rebuild after a reconfiguration; a superseded worker still in its dense re-check holds it until it ends
        self._plan_lock = threading.Lock()
        self._wanted: tuple[int, SafetyConfig | None] = (0, safety)   # generation, configuration asked for
        self._built = 0                                                # the generation self.planner keeps to
        self._roadmap_gen = 0                                          # the generation the roadmap is built for
        self._rebuild_thread: threading.Thread | None = None
        self.rebuild_error: str | None = None   # why the last reconfiguration's planner could not be built
        _LIVE.add(self)
        if build_roadmap:
            self._start_roadmap()

    def _start_roadmap(self) -> None:
        if self.config.roadmap_nodes <= 0:
            return
        self._roadmap_thread = threading.Thread(target=self._roadmap_worker, args=(self.planner, self._roadmap_stop),
                                                name="switch-roadmap", daemon=True)
        self._roadmap_thread.start()

    def _roadmap_worker(self, planner: SwitchPlanner, stop: threading.Event) -> None:
        try:  # below the control loop for the CPU (Linux: per-thread niceness); the GIL is shared anyway
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (AttributeError, OSError):
            pass
        try:
            planner.build_roadmap(separate=True, should_stop=lambda: stop.is_set() or self._stop.is_set(),
                                  in_process=True)
        except Exception:  # no roadmap: switches still plan with RRT-Connect alone
            pass

    def _planning_view(self, s: SafetyConfig) -> tuple:
        """What of the supervisor's configuration the planner keeps to: clearances and each arm's walls."""
        return (s.threshold_m, s.ground_threshold_m, s.d0_m, s.ground_d0_m, tuple(s.wall_extra_frames),
                tuple(s.wall_box(a) for a in self.model.arms))

    def reconfigure(self, safety: SafetyConfig) -> bool:
        """The supervisor's new configuration (a PARAM_SET): when it moves a wall, d0 or a threshold, planned
        paths keep to it from now on: a running switch is cancelled (its path was planned inside the old walls;
        the operator asks again), and the roadmap of the old walled free space is dropped and built again for
        the new one (until it is ready, switches plan with RRT-Connect alone). Any other change (a watchdog
        time, a speed scale) is only recorded. Raises what :class:`Walls` raises for walls it cannot use
        (checked here, on the loop's model, in well under a millisecond), with the old planner kept. True if the
        planner is rebuilt.

        The rebuild (its validity check and compiled kernel: 6-25 ms measured) runs in a thread, not in the
        caller's tick, and under the lock of the planner's model: after a superseded plan worker has let go of it
        and before any request made after this call plans (each worker builds a pending configuration first)."""
        with self._lock:
            _, wanted = self._wanted
            if wanted is not None and self._planning_view(safety) == self._planning_view(wanted):
                self._wanted = (self._wanted[0], safety)
                if self._built == self._wanted[0]:
                    self.planner.safety = safety
                return False
        Walls(self.model, safety, 0.005)   # the walls the planner would build: refused here, not in the thread
        self.cancel("the walls or clearances changed (PARAM_SET) during the switch: request it again")
        with self._lock:
            self._wanted = (self._wanted[0] + 1, safety)
        self._roadmap_stop.set()
        t = threading.Thread(target=self._rebuild_worker, name="switch-rebuild", daemon=True)
        self._rebuild_thread = t
        t.start()
        return True

    def _rebuild_worker(self) -> None:
        with self._plan_lock:
            if self._stop.is_set():
                return
            if self._current_planner() is not None and self._roadmap_gen != self._built:
                self._roadmap_gen = self._built
                self._start_roadmap()

    def _current_planner(self) -> SwitchPlanner | None:
        """Under ``_plan_lock``: the planner for the configuration last asked for, built now if it is not yet
        (None, with ``rebuild_error``, if it cannot be: requests then fail naming it; the old walls' planner
        is never used for the new walls)."""
        with self._lock:
            gen, safety = self._wanted
        if gen == self._built:
            return self.planner
        old = self.planner
        assert safety is not None
        try:
            planner = SwitchPlanner(old.model, old.presets, self.config, safety.threshold_m,
                                    safety.ground_threshold_m, safety)
        except Exception as e:   # checked by reconfigure(); anything else is named to the operator
            self.rebuild_error = f"the planner could not take the new walls or clearances: {type(e).__name__}: {e}"
            return None
        self.rebuild_error = None
        with self._lock:
            self.planner, self._built = planner, gen
            self._roadmap_stop = threading.Event()   # the new planner's roadmap build
        return planner

    def wait_roadmap(self, timeout_s: float) -> bool:
        """For tests and tools: wait until a pending rebuild and the roadmap thread have finished; True if the
        roadmap of the current configuration is ready."""
        deadline = time.monotonic() + timeout_s
        r = self._rebuild_thread
        if r is not None:
            r.join(timeout_s)
        t = self._roadmap_thread
        if t is not None:
            t.join(max(0.0, deadline - time.monotonic()))
        return self._built == self._wanted[0] and self.planner.roadmap is not None

    def shutdown(self, timeout_s: float = 2.0) -> None:
        """Cancel planning, stop the roadmap build and wait for both threads (also run at exit)."""
        self._stop.set()
        self.cancel("service shutdown")
        for t in (self._thread, self._rebuild_thread, self._roadmap_thread):
            if t is not None and t.is_alive() and t is not threading.current_thread():
                t.join(timeout_s)

    # ------------------------------------------------------------------ commands (control loop thread)
    def request(self, q_measured: np.ndarray, request: SwitchRequest) -> int:
        """Start planning; returns the request id at once. A running switch is cancelled first."""
        self.cancel("superseded by a new request")
        with self._lock:
            self._request_id += 1
            self._request = request
            self._executor = None
            self._path = None
            self._error = None
            rid = self._request_id
        self._start_planning(np.array(q_measured, dtype=float), request, rid)
        return rid

    def _start_planning(self, q_start: np.ndarray, request: SwitchRequest, rid: int) -> None:
        cancel = threading.Event()
        with self._lock:
            self._cancel = cancel
            self._state = PLANNING
            self._reason = f"planning {request.describe()}"
            self._plan_started = time.monotonic()
        t = threading.Thread(
            target=self._plan_worker, args=(q_start, request, rid, cancel), name="switch-planner", daemon=True
        )
        self._thread = t
        t.start()

    def _plan_worker(self, q_start: np.ndarray, request: SwitchRequest, rid: int, cancel: threading.Event) -> None:
        with self._plan_lock:   # after a superseded worker and a pending rebuild (their model is this one)
            if cancel.is_set():
                return
            with self._lock:
                if rid == self._request_id:
                    self._plan_started = time.monotonic()   # the budget runs from here
            self._plan(q_start, request, rid, cancel)

    def _plan(self, q_start: np.ndarray, request: SwitchRequest, rid: int, cancel: threading.Event) -> None:
        path, error = None, None
        planner = self._current_planner()
        if planner is None:
            with self._lock:
                if rid == self._request_id and not cancel.is_set():
                    reason = (f"{self.rebuild_error}; request it again (each request retries the build) or "
                              "set other walls or clearances")
                    self._state, self._reason, self._error = FAILED, reason, PlanningError(reason)
            return
        for attempt in range(1 + self.config.retries):
            try:
                path = planner.plan(q_start, request, should_stop=cancel.is_set)
                error = None
                break
            except GoalNotConnectedError as e:  # definite: another part of the free space
                path, error = None, e
                break
            except NoPathFoundError as e:  # out of time: RRT-Connect is randomised, try again
                error = e
                with self._lock:
                    if rid == self._request_id and attempt < self.config.retries:
                        self._reason = f"no path within the budget; retry {attempt + 1} of {self.config.retries}"
                        self._plan_started = time.monotonic()
            except PlanningError as e:
                path, error = None, e
                break
            except Exception as e:  # a bug must not kill the loop's view of the switch: report it as a failure
                path, error = None, PlanningError(f"planner crashed: {type(e).__name__}: {e}")
                break
            if cancel.is_set():
                break
        with self._lock:
            if rid != self._request_id or cancel.is_set() and error is None:
                return
            if error is not None:
                self._state, self._reason, self._error = FAILED, str(error), error
            else:
                self._path = path
                # resume checks keep the clearance the path was planned with
                validity = StateValidity(self.model, path.threshold_m, path.ground_threshold_m,
                                         check=self.validity.check)
                self._executor = TrajectoryExecutor(
                    path.waypoints, path.trajectory, validity, self.config, self.model.velocity_limit
                )
                self._state, self._reason = EXECUTING, f"executing {request.describe()}"

    def cancel(self, reason: str = "cancelled by the operator") -> None:
        self._end(reason, PlanningCancelledError)

    def abort(self, reason: str) -> None:
        """E-stop or stale input: stop planning and execution for good (reason recorded)."""
        self._end(reason, ExecutionAbortedError)

    def _end(self, reason: str, error: type[PlanningError]) -> None:
        with self._lock:
            self._cancel.set()
            if self._state in (PLANNING, EXECUTING, PAUSED):
                if self._executor is not None:
                    self._executor.abort(reason)
                self._state, self._reason = FAILED, reason
                self._error = error(reason)

    # ------------------------------------------------------------------ per tick
    def step(self, now_s: float, q_measured: np.ndarray, motion_allowed: bool) -> np.ndarray | None:
        """The desired configuration for this tick, or None (hold): never blocks on the planner."""
        with self._lock:
            ex = self._executor if self._state in (EXECUTING, PAUSED) else None
        if ex is None:
            return None
        q = ex.step(now_s, q_measured, motion_allowed)
        with self._lock:
            if ex is not self._executor:
                return None
            if ex.state is ExecutorState.PAUSED:
                self._state, self._reason = PAUSED, ex.reason
            elif ex.state is ExecutorState.RUNNING:
                self._state = EXECUTING
            elif ex.state is ExecutorState.DONE:
                self._state, self._reason = DONE, "done"
            elif ex.state is ExecutorState.ABORTED:
                self._state, self._reason = FAILED, ex.reason
                self._error = ExecutionAbortedError(ex.reason)
            replan = ex.state is ExecutorState.NEEDS_REPLAN
            request, rid = self._request, self._request_id
        if replan:
            goal_request = SwitchRequest(goal_q=ex.goal, lock=request.lock if request else None)
            with self._lock:
                self._executor = None
            self._start_planning(np.array(q_measured, dtype=float), goal_request, rid)
            with self._lock:
                self._reason = f"re-planning: {ex.reason}"
        return q

    def motion_request(self, now_s: float, q_measured: np.ndarray, motion_allowed: bool) -> MotionRequest | None:
        """:meth:`step` wrapped for the supervisor: ``MotionRequest(source="trajectory", q_desired=...)``."""
        q = self.step(now_s, q_measured, motion_allowed)
        group = tuple(int(i) for i in self.model.planning_q_indices)    # the arms the planner moves
        return None if q is None else MotionRequest(source="trajectory", q_desired=q, group=group)

    # ------------------------------------------------------------------ observers
    def status(self) -> SwitchStatus:
        with self._lock:
            if self._state == PLANNING:
                progress = min(0.99, (time.monotonic() - self._plan_started) / max(self._plan_budget, 1e-9))
            elif self._executor is not None and self._state in (EXECUTING, PAUSED):
                progress = self._executor.progress
            else:
                progress = 1.0 if self._state == DONE else 0.0
            return SwitchStatus(self._state, self._reason, progress, self._error, self._path, self._request_id,
                                self._built == self._wanted[0] and self.planner.roadmap is not None)

    def wait_planned(self, timeout_s: float) -> bool:
        """For tests and tools: wait until the planning thread has finished; True if it did."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout_s)
        return not t.is_alive()


_LIVE: weakref.WeakSet[ConfigurationSwitch] = weakref.WeakSet()


@atexit.register
def _shutdown() -> None:
    for sw in list(_LIVE):
        sw.shutdown()
