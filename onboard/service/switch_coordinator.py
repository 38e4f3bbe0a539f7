"""The planned configuration switch as a motion source of the control loop (paper 4.4, beyond it).

Owns what the loop needs around :class:`onboard.planning.switch.ConfigurationSwitch`: starting a switch from a
gamepad press or a COMMAND_LONG 31010, answering that command (IN_PROGRESS with progress, then ACCEPTED, FAILED
or CANCELLED), the trajectory clock, and the statuses the service adds (``PLANNING``, ``PLANNED_MOTION``,
``PLANNER_FAILED``).

The trajectory's clock is loop time (ticks x period) and it runs only while the supervisor passes the
trajectory: a late tick or a supervisor that slows the motion (e.g. scaling an approach inside the threshold)
slows the trajectory instead of letting it run ahead of the arms; held back for ``TRAJECTORY_BLOCKED_S`` the
switch is aborted with the supervisor's reason. A planned switch commands both arms (the planner's joint space),
which is its group for the supervisor.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from onboard.link.commands import Command
from onboard.link.constants import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_CANCELLED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_WARNING,
)
from onboard.link.modes import ARM_ALL, ARM_BOTH, PRESET_RANDOM
from onboard.model import RobotModel
from onboard.planning.request import SwitchRequest
from onboard.planning.switch import DONE, EXECUTING, FAILED, PAUSED, PLANNING, ConfigurationSwitch
from onboard.record import topics as T
from onboard.safety.motion_request import MotionRequest
from onboard.safety.status import PLANNED_MOTION, PLANNER_FAILED, SupervisorStatus
from onboard.safety.status import PLANNING as PLANNING_CODE
from onboard.teleop.operator_input import OperatorInput

PRESET_NAMES = ("folded", "extended")
TRAJECTORY_LAG_RAD = 2e-3   # the supervisor's output within this of the trajectory sample: the trajectory runs on
TRAJECTORY_BLOCKED_S = 3.0  # held back this long: the switch is aborted with the supervisor's reason
FAILED_SHOWN_S = 5.0        # PLANNER_FAILED stays in the status this long after a failure
# statuses under which a planned trajectory pauses (it resumes when they clear)
BLOCKING_CODES = {"DEADMAN_RELEASED", "ESTOP_LATCHED", "STALE_INPUT", "LINK_LOST", "DISARMED", "WAIT_FOR_NEUTRAL",
                  "WAIT_FOR_DEADMAN", "FAULT", "DRIVE_FAULT", "PROTECTIVE_STOP", "INTERNAL_ERROR"}


class SwitchCoordinator:
    def __init__(self, switch: ConfigurationSwitch, model: RobotModel, link, dt_s: float,
                 event: Callable[[str, str], None], record: Callable[[str, dict], None]) -> None:
        self.switch, self.model, self.link, self.dt_s = switch, model, link, dt_s
        self.presets = switch.planner.presets   # names only (the worker's instance; read, never changed)
        self._event, self._record = event, record
        self.group = tuple(int(i) for i in model.planning_q_indices)
        self.status = switch.status()
        self._cmd: Command | None = None
        self._rid = 0
        self._state = ""
        self._t0 = 0.0
        self._failed_s = -math.inf
        self._last_progress_ack_s = 0.0
        self._traj_time = 0.0
        self._traj_blocked_s = 0.0
        self._traj_request: np.ndarray | None = None

    @property
    def running(self) -> bool:
        return self.switch.status().state in (PLANNING, EXECUTING, PAUSED)

    # ------------------------------------------------------------------ starting and stopping
    def start(self, cmd: Command | None, arms: tuple[str, ...], name: str, q_setpoint: np.ndarray,
              req: SwitchRequest | None = None) -> None:
        """Plan, then execute, a switch of ``arms`` to preset ``name``; ``cmd`` is the MAVLink command to
        answer, None for a gamepad button."""
        if self.running:
            if cmd is not None:
                self.link.ack(cmd, MAV_RESULT_TEMPORARILY_REJECTED, text="a configuration switch is already running")
            return
        req = req or SwitchRequest(presets={a: self._preset_name(a, name) for a in arms})
        # a setpoint that followed the measurement (after a stop) may sit a hair outside a limit (encoder noise
        # at a gripper's end stop): plan from the nearest configuration within the limits
        q_start = np.minimum(np.maximum(np.asarray(q_setpoint, dtype=float), self.model.lower), self.model.upper)
        rid = self.switch.request(q_start, req)
        self._cmd, self._rid, self._state = cmd, rid, PLANNING
        self._t0 = time.monotonic()
        self._traj_time, self._traj_blocked_s, self._traj_request = 0.0, 0.0, None
        self._record("/planner", T.planner_event(time.time_ns(), rid, "request", arms=list(arms), preset=name,
                                                 start=np.asarray(q_setpoint).tolist()))
        self._event("INFO", f"configuration switch {rid}: {req.describe()}")
        if cmd is not None:
            self.link.ack(cmd, MAV_RESULT_IN_PROGRESS, progress=0.0, text=f"planning {'+'.join(arms)} -> {name}")

    def from_command(self, cmd: Command, q_setpoint: np.ndarray, tick: int) -> None:
        """COMMAND_LONG 31010: param1 arm (its index in the model's arms, as DUALARM_ROBOT_INFO lists them; 2
        both arms of a two-arm robot, 255 every arm), param2 preset (its index in each arm's presets, as
        DUALARM_ROBOT_INFO lists them: ours 0 folded, 1 extended; 255 a random safe configuration with param3
        the seed)."""
        every = self.model.arms
        by_index = {i: (a,) for i, a in enumerate(every)} | {ARM_ALL: every}
        if len(every) == 2:
            by_index[ARM_BOTH] = every
        arms = by_index.get(cmd.arm if cmd.arm is not None else -1)
        if cmd.preset == PRESET_RANDOM:
            seed = int(cmd.params[2]) if len(cmd.params) > 2 and math.isfinite(cmd.params[2]) else tick
            self.start(cmd, every, "random", q_setpoint, SwitchRequest(random_seed=seed))
            return
        if arms is None:
            self.link.ack(cmd, MAV_RESULT_DENIED, text=f"unknown arm {cmd.arm} (arms: {', '.join(every)})")
            return
        names = {a: self._preset_by_index(a, cmd.preset) for a in arms}
        missing = [a for a, n in names.items() if n is None]
        if missing:
            self.link.ack(cmd, MAV_RESULT_DENIED, text=f"no preset {cmd.preset} for {', '.join(missing)}")
            return
        shown = next(iter(names.values())) if len(set(names.values())) == 1 else "+".join(names.values())
        self.start(cmd, arms, shown, q_setpoint, SwitchRequest(presets=names))

    def _preset_by_index(self, arm: str, index: int | None) -> str | None:
        """The dialect's preset number: the index among ``arm``'s presets in their files' order (what
        DUALARM_ROBOT_INFO lists; ours: 0 folded, 1 extended)."""
        own = self.presets.in_order(arm) if self.presets is not None else list(PRESET_NAMES)
        return own[index] if index is not None and 0 <= index < len(own) else None

    def _preset_name(self, arm: str, name: str) -> str:
        """The dialect's preset names (folded, extended) for an arm that has them; for another robot's arm the
        preset of the same index among its own (in their files' order), e.g. Baxter's untucked / neutral."""
        if self.presets is None:
            return name
        return self.presets.for_button(arm, name) or name   # none of that number: the planner names it

    def cancel_command(self, cmd: Command) -> None:
        """COMMAND_CANCEL of a running switch: the cancelled command is answered with CANCELLED (the cancel
        itself has no ACK of its own)."""
        if not self.running:
            self.link.ack(cmd, MAV_RESULT_FAILED, text="no configuration switch is running")
            return
        self.switch.cancel(f"cancelled by sysid {cmd.source_sysid}")
        self.link.ack(cmd, MAV_RESULT_CANCELLED, text="switch cancelled")
        self._cmd = None

    def cancel(self, why: str) -> None:
        self.switch.cancel(why)

    # ------------------------------------------------------------------ per tick
    def motion_request(self, now: float, inp: OperatorInput | None, q_setpoint: np.ndarray, armed: bool,
                       last_codes: tuple[str, ...]) -> MotionRequest | None:
        """Hold while planning, the trajectory while executing; None when no switch runs (teleop drives)."""
        st = self.switch.status()
        self.status = st
        self._report(st, now)
        if st.state == PLANNING:
            return MotionRequest(source="hold", q_desired=q_setpoint.copy())
        if st.state not in (EXECUTING, PAUSED):
            self._traj_request = None
            return None
        allowed = inp is not None and "deadman" in inp.held and armed and not set(last_codes) & BLOCKING_CODES
        if self._traj_request is not None:
            lag = float(np.max(np.abs(q_setpoint - self._traj_request)))
            if lag <= TRAJECTORY_LAG_RAD:
                self._traj_time += self.dt_s
                self._traj_blocked_s = 0.0
            else:
                self._traj_blocked_s += self.dt_s
                if self._traj_blocked_s > TRAJECTORY_BLOCKED_S:
                    self.switch.abort(f"the supervisor held the planned path for {TRAJECTORY_BLOCKED_S:.0f} s "
                                      f"({', '.join(last_codes) or 'no code'}); switch aborted")
                    self._traj_request = None
                    return MotionRequest(source="hold", q_desired=q_setpoint.copy())
        else:
            self._traj_time += self.dt_s
        q_des = self.switch.step(self._traj_time, q_setpoint, allowed)
        if q_des is None:
            self._traj_request = None
            return MotionRequest(source="hold", q_desired=q_setpoint.copy())
        self._traj_request = np.asarray(q_des, dtype=float)
        return MotionRequest(source="trajectory", q_desired=q_des, group=self.group)

    def add_codes(self, st: SupervisorStatus, now: float) -> None:
        sw = self.status
        if sw.state == PLANNING:
            st.add(PLANNING_CODE)
        elif sw.state in (EXECUTING, PAUSED):
            st.add(PLANNED_MOTION)
        elif sw.state == FAILED and now - self._failed_s < FAILED_SHOWN_S:
            st.add(PLANNER_FAILED)

    def _report(self, st, now: float) -> None:
        """Answer the preset command (IN_PROGRESS with progress, then ACCEPTED or FAILED) and log results."""
        if st.request_id != self._rid or self._rid == 0:
            return
        cmd = self._cmd
        if st.state != self._state:
            prev, self._state = self._state, st.state
            fields = {"state": st.state, "reason": st.reason, "elapsed_s": time.monotonic() - self._t0}
            if st.path is not None and prev == PLANNING:
                fields.update(path_length_rad=float(st.path.length_rad), waypoints=st.path.waypoints,
                              **{k: v for k, v in getattr(st.path, "timings", {}).items()})
            self._record("/planner", T.planner_event(time.time_ns(), st.request_id, "result", **fields))
            if st.state == FAILED:
                self._failed_s = now
            self._event("WARNING" if st.state == FAILED else "INFO",
                        f"configuration switch {st.request_id}: {st.state}: {st.reason}")
            if st.state in (DONE, FAILED):
                if cmd is not None:
                    ok = st.state == DONE
                    self.link.ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_FAILED,
                                  text="switch done" if ok else f"switch failed: {st.reason}")
                elif st.state == FAILED:
                    self.link.statustext(MAV_SEVERITY_WARNING, f"switch failed: {st.reason}")
                self._rid = 0
                return
        if cmd is not None and now - self._last_progress_ack_s >= 0.5:
            self._last_progress_ack_s = now
            self.link.ack(cmd, MAV_RESULT_IN_PROGRESS, progress=float(st.progress))
