"""The onboard service: wiring of every layer and the fixed-rate control loop.

One process. The control loop (this module, one thread) owns the robot state and is the only writer of motor
setpoints; every tick it
1. takes the drive feedback of the last CAN cycle, the latest operator input and any commands;
2. asks the motion source for a request: the planned switch while one runs (``switch_coordinator.py``),
   otherwise the teleop controller (Cartesian, joint or base mode);
3. passes the request through the safety supervisor (the last stage for every source);
4. sends the supervisor's setpoints to the drives (SYNC + RPDO) and reads their TPDOs;
5. hands status, setpoints and joint states to the recorder (non-blocking) and telemetry to the link
   (``reporter.py``).
The operator state (armed, owner, latches, resets) is ``onboard/safety/operator_state.py``, fed events here;
stops are category 1 (quick stop at the drives) for e-stop, protective stops and internal errors, category 2
(controlled, drives enabled) for a lost link and a released deadman. No exception inside a tick ends the loop.
MAVLink I/O, the planner, the recorder and the simulator run in their own threads and never block the loop.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from onboard.config import ConfigError
from onboard.link.commands import Command
from onboard.link.constants import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
)
from onboard.link.dialect_loader import load_dialect
from onboard.link.endpoint import MavlinkEndpoint
from onboard.link.params import ParamStore
from onboard.model import Presets, RobotModel
from onboard.motors.buses import CanSpecError, open_buses
from onboard.motors.errors import MotorsError
from onboard.motors.faults import FaultReason
from onboard.motors.master import DriveMaster
from onboard.motors.virtual_bus import FastVirtualBus
from onboard.planning.switch import ConfigurationSwitch
from onboard.record import topics as T
from onboard.record.recorder import Recorder
from onboard.safety.measured import LAG_TICKS
from onboard.safety.motion_request import MotionRequest
from onboard.safety.operator_state import quiet
from onboard.safety.status import DRIVE_FAULT, INTERNAL_ERROR, PROTECTIVE_STOP, SupervisorStatus
from onboard.safety.supervisor import Supervisor
from onboard.service.config import ServiceConfig
from onboard.service.reporter import Reporter, robot_info, telemetry_snapshot
from onboard.service.service_params import register_service_params
from onboard.service.switch_coordinator import PRESET_NAMES, SwitchCoordinator
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput

SEV_WARNING, SEV_CRITICAL, SEV_INFO = MAV_SEVERITY_WARNING, MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO
MODE_BY_NUMBER = {0: "cartesian", 1: "joint", 2: "base"}
SIM_TOLERANT_SYNC_FACTOR = 16.0   # [loop] sim_tolerant_timeouts: the twin's SYNC-period check (drive.py)
# [loop] sim_tolerant_timeouts, the service with its twin only (the rig's tests keep the configured ones): the
# bring-up's configuration of 16-19 drives over SDO, answered by a twin thread that shares the loaded host's
# CPU, took over its 3 s (a clean-clone run beside other test processes: every drive still busy), and one SDO
# answer over 1 s
SIM_TOLERANT_BRING_UP_S = 20.0
SIM_TOLERANT_SDO_S = 3.0
BACKUP_PERIODS = 4   # the in-process twin's own thread runs only when the loop has not driven it for this many periods


class StartupError(RuntimeError):
    """The service could not start; the message names the part that failed."""


@dataclass
class LoopStats:
    ticks: int = 0
    overruns: int = 0
    max_tick_s: float = 0.0
    tick_s: list[float] = field(default_factory=list)  # ticks' compute time (s), for the bench
    phase_s: dict[str, list[float]] = field(default_factory=dict)  # per phase of the tick (s)
    period_s: list[float] = field(default_factory=list)  # time between the starts of consecutive ticks (s)

    def summary(self) -> str:
        """Medians and p99 (ms) of the tick, each phase and the period, for the shutdown line."""
        def q(v: list[float]) -> str:
            a = np.asarray(v) * 1e3
            return f"{np.median(a):.2f}/{np.percentile(a, 99):.2f}" if a.size else "-"
        parts = [f"tick {q(self.tick_s)}", f"period {q(self.period_s)}"]
        parts += [f"{k} {q(v)}" for k, v in self.phase_s.items()]
        return "median/p99 ms: " + ", ".join(parts)

    def add_phase(self, name: str, dt_s: float) -> None:
        lst = self.phase_s.setdefault(name, [])
        if len(lst) < 200_000:
            lst.append(dt_s)


class OnboardService:
    def __init__(self, cfg: ServiceConfig, *, sim: bool = False, mavlink_url: str | None = None,
                 can_spec: str | None = None, log_path: str | Path | None = None,
                 signing_key: bytes | None = None, duration_s: float | None = None,
                 sim_realtime: bool = True, param_file: str | Path | None = None) -> None:
        self.cfg = cfg
        self.sim = sim
        self.mavlink_url = mavlink_url or cfg.link.url
        self.can_spec = can_spec
        self.log_path = Path(log_path) if log_path else cfg.record.default_path()
        self.signing_key = signing_key
        self.duration_s = duration_s
        self.sim_realtime = sim_realtime
        self.param_file = param_file
        self.dt_s = 1.0 / cfg.loop.rate_hz
        self.stats = LoopStats()
        self._stop = threading.Event()
        self.tick = 0
        self.started_s = 0.0
        self.startup_s = math.nan
        self._last_input_seq = -1
        self._last_telemetry_s = 0.0
        self._fault_reported = 0
        self._last_status = None
        self._last_tick_start = 0.0
        # the parts, built by start() (wiring only: the logic lives in them)
        self.model: RobotModel | None = None
        self.presets: Presets | None = None
        self.recorder: Recorder | None = None
        self.reporter: Reporter | None = None
        self.sim_robot = None
        self.sim_channels: dict[str, str] = {}
        self._sim_buses: dict[str, can.BusABC] = {}
        self._owned_buses: list[can.BusABC] = []
        self.master: DriveMaster | None = None
        self.supervisor: Supervisor | None = None
        self.teleop: TeleopController | None = None
        self.switch: ConfigurationSwitch | None = None
        self.coordinator: SwitchCoordinator | None = None
        self.params: ParamStore | None = None
        self.link: MavlinkEndpoint | None = None
        self._master_idx = np.zeros(0, dtype=int)
        self._csp = np.zeros(0, dtype=bool)
        self.measured_age_ticks = np.zeros(0)
        self._track_idx: list[int] = []
        self.q_setpoint = np.zeros(0)
        self.q_measured = np.zeros(0)
        self.track_setpoint = np.zeros(2)
        self._stopping = ""              # why the drives were quick-stopped (e-stop, protective stop, error)
        self._reseed_when_enabled = False
        self._homing: set[str] = set()   # joints whose homing the operator started (reported when done)
        self._errors = 0                 # exceptions caught inside ticks
        self._last_error_report_s = -math.inf
        self.exit_code = 0

    # the operator state lives in the supervisor (onboard/safety/operator_state.py); these read it
    @property
    def armed(self) -> bool:
        return self.supervisor.operator.armed

    @property
    def owner_sysid(self) -> int | None:
        return self.supervisor.operator.owner

    # ------------------------------------------------------------------ start-up
    def start(self) -> float:
        """Load and validate, bring the drives up, start the link; returns the start-up time (s)."""
        t0 = time.monotonic()
        if self.sim and self.cfg.loop.sim_tolerant_timeouts:   # the twin and the master both use them
            from sim.rig import tolerant_motors
            motors = tolerant_motors(self.cfg.motors)
            motors = dataclasses.replace(
                motors, bring_up_timeout_s=max(motors.bring_up_timeout_s, SIM_TOLERANT_BRING_UP_S),
                sdo_timeout_s=max(motors.sdo_timeout_s, SIM_TOLERANT_SDO_S))
            self.cfg = dataclasses.replace(self.cfg, motors=motors)
        cfg = self.cfg
        # the generated MAVLink dialect first: compiling it (no bytecode cache with PYTHONDONTWRITEBYTECODE) holds
        # the GIL for about 0.5 s, which would starve the in-process twin's heartbeats once it runs
        load_dialect()
        try:
            self.model = self._load_model()
            self.presets = Presets(self.model, cfg.model.path(cfg.model.presets))
        except Exception as e:
            raise StartupError(f"robot model: {e}") from e
        self.recorder = Recorder(self.log_path, cfg.record).start() if cfg.record.enabled else None
        self.reporter = Reporter(self.recorder, self.model)
        srdf = cfg.model.path(cfg.model.srdf)
        self.record("/robot_description", T.robot_description(self.model.urdf_text, srdf.read_text()))
        self.reporter.config(cfg.to_log_dict(), source="models/default.toml")
        # the start: each arm in its "folded" preset (the first of its presets if it has none), grippers open
        q0 = self.presets.full_configuration({a: self.presets.start(a) for a in self.model.arms})
        buses = self._open_buses(q0)
        self.supervisor = Supervisor(self.model, cfg.safety, self.dt_s)
        try:
            self.master = DriveMaster(cfg.motors, buses=buses, frame_hook=self.reporter.can_hook,
                                      following_error_window_rad=self._following_error_windows(),
                                      urdf_path=cfg.model.path(cfg.model.urdf),
                                      **({"clock": self.sim_robot.clock} if self.sim_robot is not None else {}))
        except MotorsError as e:   # e.g. a SocketCAN txqueuelen too short for one cycle's burst (names the fix)
            raise StartupError(f"drives: {e}") from e
        self._master_idx = np.array([self.model.q_index(j) if j in self.model.joint_names else -1
                                     for j in self.master.joint_names])
        self._csp = self._master_idx >= 0
        self.measured_age_ticks = np.zeros(self.model.nq)  # per joint: ticks since its drive's last TPDO
        self._track_idx = [self.master.joint_names.index(j) for j in self.model.description.tracks
                           if j in self.master.joint_names]
        for load in self.master.bus_loads.values():
            self.event("INFO", load.describe())
        self.teleop = TeleopController(self.model, self.presets, cfg.teleop, self.dt_s)
        self.params = ParamStore(path=Path(self.param_file) if self.param_file else None)
        register_service_params(self.params, cfg)
        self._apply_persisted_params()
        # the planner gets its own model: RobotModel keeps scratch data and is not thread-safe; its walls and
        # clearances are the supervisor's (persisted parameters included; a PARAM_SET reconfigures both)
        safety = self.cfg.safety
        self.switch = ConfigurationSwitch(
            self.model, self.presets, self.cfg.planning, threshold_m=safety.threshold_m,
            ground_threshold_m=safety.ground_threshold_m, planner_model=self._load_model(), safety=safety)
        try:
            self.link = MavlinkEndpoint(_replace_url(cfg.link, self.mavlink_url), self.params,
                                        signing_key=self.signing_key, packet_hook=self.reporter.mavlink_hook)
        except OSError as e:
            raise StartupError(f"MAVLink {self.mavlink_url}: {e}") from e
        self.robot_info = robot_info(self.model, self.presets, self.master.joint_names)
        self.link.set_robot_info(self.robot_info)
        self.link.start()
        self.coordinator = SwitchCoordinator(self.switch, self.model, self.link, self.dt_s, self.event, self.record)
        self._record_params()
        # Everything allocated so far (model, URDF, dialect, numpy, pybullet bindings) moves to the permanent
        # generation: a full collection then scans only what the run itself allocates (measured: a 49 ms gen-2
        # pause without this). Done before bring-up: the collection itself takes long enough to miss heartbeats.
        gc.collect()
        gc.freeze()
        # bring-up last: from here on the drives watch the master's heartbeat, which the loop produces
        try:
            fb = self.master.bring_up(allow_unreferenced=True)   # unreferenced joints: held until homed
        except Exception as e:
            raise StartupError(f"drive bring-up: {e}") from e
        q_meas = self._measured_q(fb, q0)
        self.supervisor.seed(q_meas)
        derived = {"following_error_bound": dict(zip(self.model.joint_names,
                                                     self.supervisor.following_error_bounds.tolist(), strict=True)),
                   "drive_following_error_window": self._following_error_windows(),
                   "bringup_report": getattr(self.master, "bringup_report", None),
                   "bringup_phases_s": dict(getattr(self.master, "bringup_phases_s", {}))}
        self.event("INFO", "drive bring-up: " + ", ".join(
            f"{k} {v:.2f} s" for k, v in getattr(self.master, "bringup_phases_s", {}).items()))
        self.reporter.config({**self.cfg.to_log_dict(), "derived": derived},
                             source="configuration + derived (onboard/safety/measured.py)")
        self.q_setpoint = q_meas.copy()
        self.q_measured = q_meas.copy()
        self.track_setpoint = np.zeros(2)
        self.startup_s = time.monotonic() - t0
        unreferenced = [j for j, r in zip(fb.joint_names, fb.referenced, strict=False) if not r]
        if unreferenced:
            self.event("WARNING", f"not referenced: {', '.join(unreferenced)}; every drive stays disabled until "
                                  "they are homed (DUALARM_CMD_HOME, ground station F10)")
        drives = "drives held (not referenced)" if unreferenced else "drives enabled"
        self.event("INFO", f"ready in {self.startup_s:.2f} s: {len(self.master.joint_names)} {drives}, "
                           f"MAVLink on {self.mavlink_url}, log {self.log_path}")
        return self.startup_s

    def _load_model(self) -> RobotModel:
        """The configured robot: its URDF, SRDF and [robot] table (any description)."""
        return RobotModel.from_config(self.cfg)

    def _open_buses(self, q0: np.ndarray) -> dict[str, can.BusABC] | None:
        if self.sim:
            from sim.robot import SimulatedRobot

            # python-can's virtual interface: one channel per bus, unique to this process and run
            run = uuid.uuid4().hex[:8]
            chans = {name: f"sim-{run}-{name}" for name in self.cfg.motors.buses}
            master_buses = {n: FastVirtualBus(channel=c, receive_own_messages=False)
                            for n, c in chans.items()}
            sim_buses = {n: FastVirtualBus(channel=c, receive_own_messages=False)
                         for n, c in chans.items()}
            initial = {j: float(q0[self.model.q_index(j)]) for j in self.model.joint_names
                       if j in self.cfg.motors.nodes}     # the driven joints (a mimic joint has no drive)
            self.sim_robot = SimulatedRobot(self.cfg.motors, buses=sim_buses, realtime=self.sim_realtime,
                                            initial_positions=initial,
                                            physics_hz=self.cfg.loop.sim_physics_hz,
                                            urdf_path=str(self.cfg.model.path(self.cfg.model.urdf)),
                                            gravity_compensated=self.model.description.gravity_compensated)
            if self.cfg.loop.sim_tolerant_timeouts:
                # a loop slowed by a slow or shared host: on this 2-core VM the loop ran 3-4x late idle and 8x
                # late for more than the drives' 32-interval window in a clean-clone run (every drive then
                # faulted 0xFF01 mid-test); the drives' check of a wrong 0x60C2 is SimRig's (factor 4,
                # tests/test_motors_bringup.py)
                for d in self.sim_robot.drives.values():
                    d.sync_period_factor = SIM_TOLERANT_SYNC_FACTOR
            self.sim_robot.start()
            self._sim_buses = sim_buses
            self.sim_channels = chans  # bus name -> virtual channel (tests and benchmarks listen there)
            self._owned_buses = list(master_buses.values())
            return master_buses
        if self.can_spec:
            # socketcan on the robot, udp_multicast for the twin in its own process (python -m sim)
            try:
                buses = open_buses(self.can_spec, self.cfg.motors.buses)
            except CanSpecError as e:
                raise StartupError(str(e)) from e
            except Exception as e:
                raise StartupError(f"CAN: cannot open {self.can_spec}: {e}") from e
            self._owned_buses = list(buses.values())
            return buses
        self._owned_buses = []
        return None

    def _following_error_windows(self) -> dict[str, float]:
        """The drives' following-error windows (0x6065), per joint, from the supervisor's bound: the error one
        joint alone may have (``tol / L_j``, ``measured.py``) plus the lag along the path the supervisor allows
        (``LAG_TICKS`` periods at the joint's velocity limit), since a drive compares with its own interpolated
        demand, not with the range of recent setpoints."""
        lag_s = LAG_TICKS * self.dt_s
        w = self.supervisor.following_error_bounds + self.model.velocity_limit * self.cfg.safety.velocity_scale * lag_s
        return {j: float(w[self.model.q_index(j)]) for j in self.model.joint_names if j in self.cfg.motors.nodes}

    def _measured_q(self, fb, base: np.ndarray) -> np.ndarray:
        """The drives' positions in model order; a joint without a position reference reads ``base`` (its
        reading is counts from wherever it powered up, not a joint angle). A URDF ``<mimic>`` joint (no drive) is
        where its lead's reading puts it."""
        q = np.array(base, dtype=float)
        use = self._csp.copy()
        if len(fb.referenced) == len(use):
            use &= np.asarray(fb.referenced, dtype=bool)
        q[self._master_idx[use]] = fb.positions[use]
        return self.model.apply_mimic(q)

    def _age_measured(self, fb) -> None:
        """Per joint (model order), how many ticks old its reading is: 0 when its drive's TPDO arrived for this
        cycle, one more for every cycle without one (the supervisor judges an old reading against the setpoints
        of its time, ``measured.py``)."""
        if len(fb.fresh) != len(self._csp):
            return
        idx = self._master_idx[self._csp]
        fresh = np.asarray(fb.fresh, dtype=bool)[self._csp]
        self.measured_age_ticks[idx] = np.where(fresh, 0, self.measured_age_ticks[idx] + 1)

    # ------------------------------------------------------------------ the loop
    def request_stop(self) -> None:
        self._stop.set()

    def run(self) -> int:
        """The fixed-rate loop until stopped (signal, ``--duration``); then shut down. Returns the exit code."""
        period = self.dt_s
        sys.setswitchinterval(self.cfg.loop.gil_switch_interval_s)
        lockstep = self.sim_robot is not None and self.cfg.loop.sim_lockstep
        if lockstep:
            self.sim_robot.begin_lockstep()   # each tick steps it by one period (step())
        elif self.sim_robot is not None:
            # the loop drives the twin; its own thread only if the loop stalls
            self.sim_robot.backup_after_s = BACKUP_PERIODS * period
        self.started_s = time.monotonic()
        next_t = self.started_s
        last_report = self.started_s
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if self.duration_s is not None and now - self.started_s >= self.duration_s:
                    break
                t_tick = time.perf_counter()
                gap = t_tick - self._last_tick_start if self._last_tick_start else 0.0
                self._last_tick_start = t_tick
                if gap and len(self.stats.period_s) < 200_000:
                    self.stats.period_s.append(gap)
                try:
                    self.step(now)
                except Exception as e:   # an internal error: stop the robot (category 1), report, stay up
                    self._internal_error(e, now)
                dt = time.perf_counter() - t_tick
                if gap > 10 * period:  # a stall: name what took the time
                    ph = ", ".join(f"{k} {v[-1] * 1e3:.1f} ms" for k, v in self.stats.phase_s.items() if v)
                    self.event("WARNING", f"control loop stalled: {gap * 1e3:.0f} ms between ticks "
                                          f"(this tick {dt * 1e3:.1f} ms: {ph}; gc collections {gc.get_count()})")
                self.stats.ticks += 1
                self.stats.max_tick_s = max(self.stats.max_tick_s, dt)
                if len(self.stats.tick_s) < 200_000:
                    self.stats.tick_s.append(dt)
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    self.stats.overruns += 1
                    if delay < -period:  # more than one period late: re-anchor, do not burst
                        next_t = time.monotonic()
                if now - last_report >= self.cfg.loop.overrun_report_s and self.stats.overruns:
                    self.event("WARNING", f"control loop: {self.stats.overruns} overruns in {self.stats.ticks} "
                                          f"ticks, worst tick {self.stats.max_tick_s * 1e3:.2f} ms")
                    last_report = now
        except Exception as e:  # outside a tick (the loop's own bookkeeping): stop, log it, exit non-zero
            self.exit_code = 3
            self.event("FATAL", f"control loop error: {type(e).__name__}: {e}")
            raise
        finally:
            if self.sim_robot is not None:
                self.sim_robot.end_lockstep()   # the shut-down sequence waits on the drives in their own time
                self.sim_robot.backup_after_s = None   # the shut-down sequence waits on the drives: the thread
            self.shutdown()
        return self.exit_code

    def step(self, now: float) -> None:
        """One tick (see the module docstring)."""
        assert self.master is not None and self.link is not None and self.switch is not None
        self.tick += 1
        stamp_ns = time.time_ns()
        clock = time.perf_counter
        t0 = clock()
        if self.sim_robot is not None and self.sim_robot.lockstep:   # [loop] sim_lockstep: one period a tick
            self.sim_robot.step_period(self.dt_s)
        elif self.sim_robot is not None:   # the in-process twin, driven by the loop (its thread is the backup)
            self.sim_robot.assist(now, after_s=0.0, wait_s=self.dt_s)
        t_twin = clock()
        fb = self.master.feedback()
        self.q_measured = self._measured_q(fb, self.q_setpoint)
        self._age_measured(fb)
        inp = self.link.take_input()
        if not self.link_ok(now):
            inp = None
        if self.armed and inp is not None and inp.source_sysid != self.owner_sysid:
            inp = None  # control authority: only the ground station that armed drives (the link counts the rest)
        if inp is not None and inp.seq != self._last_input_seq:
            self._last_input_seq = inp.seq
            self.record("/operator/input", T.operator_input(stamp_ns, inp))
        hb_age = self.link.operator_heartbeat_age_s()
        if self.armed and self.link.owner_sysid != self.owner_sysid:
            hb_age = math.inf  # the link released our owner's authority (its heartbeat went stale): link lost
        for cmd in self.link.take_commands():
            self._handle_command(cmd, inp, now)
        if inp is not None:
            self._handle_edges(inp, now)
        self._apply_param_changes()
        op = self.supervisor.operator
        drive_faults = _drive_faults(self.master.faults)   # now: a reset this tick may have cleared them
        if drive_faults and not op.fault:
            op.report_drive_fault(str(drive_faults[0]))
        self._after_stop(fb)
        t1 = clock()
        # motion source: the planned trajectory while a switch runs, otherwise teleop
        last = tuple(self._last_status.codes) if self._last_status is not None else ()
        request = self.coordinator.motion_request(now, inp, self.q_setpoint, self.armed, last)
        if request is None:
            request = self.teleop.step(self._teleop_input(inp), self.q_setpoint)
        t2 = clock()
        # the measured configuration is guarded while the drives follow (not during a stop or a re-enable)
        following = fb.enabled and not self._stopping and not self._reseed_when_enabled
        out = self.supervisor.tick(request, inp, now, hb_age, self.q_measured if following else None,
                                   self.measured_age_ticks)
        t3 = clock()
        for ev in op.take_events():
            self.event("WARNING" if ("E-STOP" in ev or "FAULT" in ev or "STOP" in ev) else "INFO", f"operator: {ev}")
        if op.estop_latched and not self._stopping:
            self._quick_stop("E-STOP (stop category 1)")
        elif op.fault in (PROTECTIVE_STOP, INTERNAL_ERROR) and not self._stopping:
            self._quick_stop(f"{op.fault}: {op.fault_detail}")
        self._add_service_codes(out.status, fb, now)
        self._last_status = out.status
        if out.status.request_disarm:
            self._disarm(f"link lost: no operator heartbeat for {hb_age:.1f} s; controlled stop (category 2), "
                         "disarmed")
        self.q_setpoint = out.q_setpoint
        self.track_setpoint = out.track_velocity_rad_s
        pos_targets = np.where(self._csp, self.q_setpoint[np.maximum(self._master_idx, 0)], np.nan)
        vel_targets = np.full(len(self._master_idx), np.nan)
        if len(self._track_idx) == len(self.track_setpoint):    # a tracked base (none: a fixed or wheeled one)
            vel_targets[self._track_idx] = self.track_setpoint
        fb = self.master.cycle(pos_targets, vel_targets)
        t4 = clock()
        self._report(stamp_ns, now, out, fb, request, inp, hb_age)
        self._watch_homing(fb)
        t5 = clock()
        st = self.stats
        if self.sim_robot is not None:
            st.add_phase("twin", t_twin - t0)
        st.add_phase("input_commands", t1 - t_twin)
        st.add_phase("motion_source", t2 - t1)
        st.add_phase("supervisor", t3 - t2)
        st.add_phase("can_cycle", t4 - t3)
        st.add_phase("report", t5 - t4)

    def _add_service_codes(self, st, fb, now: float) -> None:
        """Reasons for holding that the service knows and the supervisor does not: drive faults, planning."""
        if _drive_faults(fb.faults):
            st.add(DRIVE_FAULT)
        self.coordinator.add_codes(st, now)

    # ------------------------------------------------------------------ stops
    def _quick_stop(self, why: str) -> None:
        """Stop category 1 (IEC 60204-1 9.2.2): quick stop at the drives (controlword quick stop, ramp 0x6085,
        option 0x605A), after which they disable with the brakes applied; the planned switch is cancelled."""
        self._stopping = why
        self.master.quick_stop(why)
        self.coordinator.cancel(why)
        self.event("WARNING", f"quick stop at the drives: {why}")
        self.link.statustext(SEV_CRITICAL, f"STOP: {why}")

    def _after_stop(self, fb) -> None:
        """While stopped (category 1) the drives run their own quick-stop ramp and ignore targets; the
        supervisor holds. Once the operator has reset and the drives are enabled again, the supervisor restarts
        from the measured positions (where the ramp ended), logged as a new segment of setpoints."""
        op = self.supervisor.operator
        if self._stopping:
            if not (op.estop_latched or op.fault):   # reset by the operator: bring the drives back
                self._stopping = ""
                self._reenable()
        if self._reseed_when_enabled and fb.enabled:
            self._reseed_when_enabled = False
            self.supervisor.seed(self.q_measured)
            self.q_setpoint = self.supervisor.q_setpoint
            self.reporter.reseeded = True
            self.event("INFO", "drives enabled again; setpoints re-seeded from the measured positions "
                               "(motion needs neutral sticks and a fresh deadman press)")

    def _reenable(self) -> None:
        """After the operator's reset: an e-stop or protective stop only latched the commanded quick stop, so
        ``enable()`` brings the drives back; a drive's own fault needs the fault reset the operator asked for."""
        if not self.master.enable():
            self.master.fault_reset()
        self._reseed_when_enabled = True

    def _internal_error(self, e: Exception, now: float) -> None:
        """An exception inside a tick: the robot stops (category 1), the error is reported and logged with its
        traceback, and the service stays up so the operator can see why (a fault reset clears it)."""
        import traceback

        self._errors += 1
        op = self.supervisor.operator
        first = not op.fault
        op.report_fault(INTERNAL_ERROR, f"{type(e).__name__}: {e}")
        if now - self._last_error_report_s >= 1.0 or first:
            self._last_error_report_s = now
            self.event("ERROR", f"internal error in a control tick ({self._errors} so far): "
                                f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}")
            try:
                self.link.statustext(SEV_CRITICAL, f"internal error: {type(e).__name__}")
            except Exception:
                pass
        try:
            if not self._stopping:
                self._quick_stop(f"{INTERNAL_ERROR}: {type(e).__name__}: {e}")
            # the drives ramp down on their own (quick stop); the setpoints restart from where they are, logged
            # as a new segment, and the tracks stop
            self.q_setpoint = self.q_measured.copy()
            self.track_setpoint = np.zeros(2)
            self.supervisor.seed(self.q_measured)
            self.reporter.reseeded = True
            hold = np.where(self._csp, self.q_setpoint[np.maximum(self._master_idx, 0)], np.nan)
            vel = np.where(self._csp, np.nan, 0.0)
            fb = self.master.cycle(hold, vel)   # keep SYNC and the heartbeat going
            st = SupervisorStatus(source="hold")
            st.add(INTERNAL_ERROR)
            st.detail = f"{type(e).__name__}: {e}"
            self.reporter.tick(time.time_ns(), now, self.tick, self.dt_s, st, "hold", self.teleop.mode,
                               self.teleop.arm, self.armed, self.q_setpoint, self.track_setpoint, fb)
        except Exception as e2:
            self.event("ERROR", f"internal error while stopping: {type(e2).__name__}: {e2}")

    def link_ok(self, now: float) -> bool:
        """The link's I/O thread is alive; a dead one is restarted (its input is not trusted meanwhile: the
        watchdog then stops the robot as for a lost link)."""
        alive = getattr(self.link, "alive", None)
        if alive is None or alive():
            return True
        self.event("ERROR", "MAVLink I/O thread is not running: restarting the link")
        try:
            self.link.restart()
        except Exception as e:
            self.event("ERROR", f"MAVLink restart failed: {type(e).__name__}: {e}")
        return False

    # ------------------------------------------------------------------ commands and edges
    def _handle_command(self, cmd: Command, inp: OperatorInput | None, now: float) -> None:
        assert self.link is not None
        op = self.supervisor.operator
        self.event("INFO", f"command {cmd.kind} from sysid {cmd.source_sysid}")
        if cmd.kind == "estop":   # anyone may stop the robot
            op.trigger_estop(cmd.source_sysid)
            self.event("WARNING", f"E-STOP commanded by sysid {cmd.source_sysid}"
                                  + (f" ({cmd.detail})" if getattr(cmd, "detail", "") else ""))
            self.link.ack(cmd, MAV_RESULT_ACCEPTED, text="E-STOP latched")
            return
        if not op.may_command(cmd.source_sysid):   # a forced arm/disarm from a stranger never takes over
            self.link.ack(cmd, MAV_RESULT_TEMPORARILY_REJECTED, text=f"robot is owned by sysid {op.owner}")
            return
        if cmd.kind == "arm":
            v = self._arm(cmd.source_sysid, inp if inp is not None and inp.source_sysid == cmd.source_sysid
                          else None)
            self.link.ack(cmd, MAV_RESULT_ACCEPTED if v.ok else MAV_RESULT_FAILED, text=None if v.ok else v.reason)
        elif cmd.kind == "disarm":
            self._disarm(f"disarmed by sysid {cmd.source_sysid}")
            self.link.ack(cmd, MAV_RESULT_ACCEPTED)
        elif cmd.kind == "estop_reset":
            v = op.reset_estop(cmd.source_sysid, inp)
            self.link.ack(cmd, MAV_RESULT_ACCEPTED if v.ok else MAV_RESULT_TEMPORARILY_REJECTED, text=v.reason)
        elif cmd.kind == "set_mode":
            name = MODE_BY_NUMBER.get(cmd.mode if cmd.mode is not None else -1)
            if name is None:
                self.link.ack(cmd, MAV_RESULT_DENIED, text=f"unknown mode {cmd.mode}")
            else:
                self.teleop.state.request(mode=name)
                self.link.ack(cmd, MAV_RESULT_ACCEPTED)
        elif cmd.kind == "fault_reset":
            v = self._fault_reset(cmd.source_sysid, inp)
            self.link.ack(cmd, MAV_RESULT_ACCEPTED if v.ok else MAV_RESULT_TEMPORARILY_REJECTED, text=v.reason)
        elif cmd.kind == "home":
            result, why = self._home(cmd.source_sysid, inp, cmd.joint)
            self.link.ack(cmd, result, text=why)
        elif cmd.kind == "preset":
            self.coordinator.from_command(cmd, self.q_setpoint, self.tick)
        elif cmd.kind == "cancel":
            self.coordinator.cancel_command(cmd)
        else:
            self.link.ack(cmd, MAV_RESULT_DENIED, text=f"command {cmd.kind} not handled")

    def _handle_edges(self, inp: OperatorInput, now: float) -> None:
        p = inp.pressed
        if not p:
            return
        op = self.supervisor.operator
        if "estop" in p:  # the operator state latches it from the same input; here: log and stop the drives
            self.event("WARNING", f"E-STOP pressed by sysid {inp.source_sysid}")
        if not op.may_command(inp.source_sysid):
            return
        if "arm_toggle" in p:
            if self.armed:
                self._disarm(f"disarmed by operator (sysid {inp.source_sysid})")
            else:
                v = self._arm(inp.source_sysid, inp)
                if not v.ok:
                    self.link.statustext(SEV_WARNING, v.reason)
        if "fault_reset" in p:
            v = self._fault_reset(inp.source_sysid, inp)
            if not v.ok:
                self.link.statustext(SEV_WARNING, v.reason)
        if self.teleop.mode != "joint":   # in joint mode the preset buttons are held for eq. 1 (teleop)
            for name in PRESET_NAMES:
                if f"preset_{name}" in p:
                    self.coordinator.start(None, (self.teleop.arm,), name, self.q_setpoint)

    def _teleop_input(self, inp: OperatorInput | None) -> OperatorInput | None:
        """Outside joint mode a preset press starts a planned switch (paper 4.4): teleop does not see it."""
        if self.teleop.mode == "joint":
            return inp
        return _without_presets(inp)

    def _fault_reset(self, sysid: int, inp: OperatorInput | None):
        """Explicit fault reset (CiA 402 fault-reset edge; never automatic): drive faults, protective stops and
        internal errors. The drives stopped where they were, so the supervisor restarts from the measured
        positions (no jump back to the old setpoint) and motion needs neutral sticks and a fresh deadman."""
        op = self.supervisor.operator
        drive_faults = _drive_faults(self.master.faults)
        had = op.fault or (str(drive_faults[0]) if drive_faults else "")
        v = op.reset_fault(sysid, inp)
        if not v.ok:
            self.event("WARNING", v.reason)
            return v
        if not had:
            self.master.fault_reset()   # clears nothing latched here; the drives kept following
            self.event("INFO", f"fault reset by sysid {sysid}: no fault was latched")
            return v
        if not op.estop_latched:
            self._stopping = ""
            self._reenable()
        self.event("WARNING", f"fault reset by sysid {sysid} ({had}); the drives re-enable, then the setpoints "
                              "are re-seeded from the measured positions")
        return v

    def _home(self, sysid: int, inp: OperatorInput | None, joint: str | None) -> tuple[int, str | None]:
        """Operator request: reference the unreferenced joints (or ``joint``) by their homing method
        (``DriveMaster.home``). Only from rest: no e-stop latched, no switch running, sticks neutral and no
        motion button held, no drive fault other than "not referenced" (that one needs a fault reset first).
        Homing walks every drive back to OPERATION ENABLED; the setpoints are then re-seeded from the measured
        positions, as after a fault reset. Returns (MAV_RESULT, reason)."""
        op = self.supervisor.operator
        if op.estop_latched:
            return MAV_RESULT_TEMPORARILY_REJECTED, "homing refused: e-stop latched (release and reset it first)"
        if self.coordinator.running:
            return MAV_RESULT_TEMPORARILY_REJECTED, "homing refused: a configuration switch is running"
        why = quiet(inp, op.neutral_tolerance)
        if why:
            return MAV_RESULT_TEMPORARILY_REJECTED, f"homing refused: {why}"
        others = [str(f) for f in _drive_faults(self.master.faults) if f.reason is not FaultReason.NOT_REFERENCED]
        if op.fault and op.fault != DRIVE_FAULT:
            others.insert(0, f"{op.fault}: {op.fault_detail}")
        if others:
            return MAV_RESULT_TEMPORARILY_REJECTED, f"homing refused: fault reset first ({others[0]})"[:120]
        fb = self.master.feedback()
        before = {j for j, r in zip(fb.joint_names, fb.referenced, strict=False) if not r}
        try:
            started = self.master.home([joint] if joint is not None else None)
        except MotorsError as e:   # e.g. no drive configured for that joint
            return MAV_RESULT_DENIED, f"homing refused: {e}"
        if not started:
            what = (f"{joint} is referenced already or has no homing method (referencing = \"homing\")"
                    if joint is not None else "no joint needs homing")
            return MAV_RESULT_FAILED, f"homing: {what}"
        self._homing = ({joint} if joint is not None else before) | self._homing
        if op.fault:
            op.reset_fault(sysid, inp)   # the NOT_REFERENCED latch; a failed homing latches it again
        self._stopping = ""
        self._reseed_when_enabled = True
        self.event("WARNING", f"homing started by sysid {sysid}: {', '.join(sorted(self._homing))}")
        return MAV_RESULT_ACCEPTED, "homing started"

    def _watch_homing(self, fb) -> None:
        """Report each homed joint once it is referenced (a failed homing is a drive fault, reported as one)."""
        if not self._homing:
            return
        unreferenced = {j for j, r in zip(fb.joint_names, fb.referenced, strict=False) if not r}
        failed = {f.joint for f in fb.faults if f.reason is FaultReason.NOT_REFERENCED}
        for j in sorted(self._homing - unreferenced):
            self.event("INFO", f"{j} referenced (homing done)")
            self.link.statustext(SEV_INFO, f"{j} referenced")
        self._homing -= (self._homing - unreferenced) | failed

    def _arm(self, sysid: int, inp: OperatorInput | None):
        op = self.supervisor.operator
        v = op.arm(sysid, inp, heartbeat_ok=self.link.heartbeat_age_s(sysid) <= self.cfg.safety.link_lost_s,
                   drive_fault=bool(_drive_faults(self.master.faults)))
        if not v.ok:
            self.event("WARNING", v.reason)
            return v
        self.link.set_armed(True, sysid)
        self.event("INFO", f"armed by sysid {sysid}")
        return v

    def _disarm(self, why: str) -> None:
        if not self.armed:
            return
        self.supervisor.operator.disarm(why)
        self.link.set_armed(False)
        self.coordinator.cancel(why)
        self.event("WARNING", why)
        self.link.statustext(SEV_WARNING, why)

    # ------------------------------------------------------------------ parameters
    def _apply_persisted_params(self) -> None:
        """Persisted parameter values (checked against the whole configuration when they were registered) are
        part of the configuration from the start: applied before the supervisor enforces anything."""
        from onboard.service.service_params import apply_changes, params_for

        if self.params.last_load_error:
            self.event("WARNING", f"parameters: {self.params.last_load_error}")
        table = params_for(self.cfg)
        values = {k: v for k, v in self.params.values().items() if k in table}
        new = apply_changes(self.cfg, values)
        if new != self.cfg:
            self.cfg = new
            self.supervisor.reconfigure(new.safety)
            self.teleop.reconfigure(new.teleop)
            over = {n: v for n, v in self.params.persisted_overrides().items() if n in table}
            self.event("WARNING", f"parameters from {self.param_file} override the configuration: "
                       + ", ".join(f"{n} = {v:g} (configuration {d:g})" for n, (v, d) in sorted(over.items())))
            self.reporter.config(self.cfg.to_log_dict(), source=f"models/default.toml + {self.param_file}")

    def _apply_param_changes(self) -> None:
        """Accepted PARAM_SETs, applied between two ticks to every layer at once. The store accepted them
        against the whole configuration (service_params.configuration_problem); should a layer still refuse,
        the old configuration stays and the operator is told why."""
        changes = self.params.take_changes()
        if not changes:
            return
        from onboard.service.service_params import apply_changes

        try:
            new = apply_changes(self.cfg, changes)
            self.supervisor.reconfigure(new.safety)
            try:
                self.switch.reconfigure(new.safety)   # planned paths inside the same walls as the supervisor's
            except Exception:
                self.supervisor.reconfigure(self.cfg.safety)   # every layer on one configuration: the old one
                raise
        except (ConfigError, ValueError) as e:
            self.event("ERROR", f"parameters {', '.join(changes)} not applied: {e}")
            self.link.statustext(SEV_WARNING, f"params not applied: {e}")
            return
        self.cfg = new
        self.teleop.reconfigure(new.teleop)
        self.event("INFO", "parameters changed: " + ", ".join(f"{k}={v}" for k, v in changes.items()))
        self._record_params(changed=list(changes))
        self.reporter.config(self.cfg.to_log_dict(), source="PARAM_SET")

    # ------------------------------------------------------------------ reporting
    def event(self, level: str, message: str) -> None:
        if self.reporter is not None:
            self.reporter.event(level, message)
        elif level in ("WARNING", "ERROR", "FATAL"):
            print(f"[onboard] {level}: {message}", flush=True)

    def record(self, topic: str, msg: dict) -> None:
        if self.reporter is not None:
            self.reporter.record(topic, msg)

    def _record_params(self, changed: list[str] | None = None) -> None:
        self.reporter.params(self.params.values(), changed or [])

    def _report(self, stamp_ns: int, now: float, out, fb, request: MotionRequest, inp, hb_age: float) -> None:
        st = out.status
        self.reporter.tick(stamp_ns, now, self.tick, self.dt_s, st, request.source, self.teleop.mode,
                           self.teleop.arm, self.armed, self.q_setpoint, self.track_setpoint, fb)
        faults = _drive_faults(fb.faults)
        if len(faults) > self._fault_reported:
            for f in faults[self._fault_reported:]:
                self.event("ERROR", f"drive fault: {f}")
                self.link.statustext(SEV_CRITICAL, str(f))
            self._fault_reported = len(faults)
            self.coordinator.cancel("drive fault")
        elif not faults:
            self._fault_reported = 0
        if now - self._last_telemetry_s >= 1.0 / self.cfg.link.telemetry_rate_hz:
            self._last_telemetry_s = now
            self.link.send_telemetry(telemetry_snapshot(
                self.model, self.q_setpoint, st, fb, inp, hb_age, mode=self.teleop.mode, arm=self.teleop.arm,
                safety_cfg=self.cfg.safety, estop=self.supervisor.operator.estop_latched,
                switch_status=self.switch.status(), master=self.master, max_tick_s=self.stats.max_tick_s,
                dt_s=self.dt_s, joint_names=self.robot_info.joints))

    # ------------------------------------------------------------------ shutdown
    def shutdown(self) -> None:
        """Hold, disable the drives, stop the threads, close the log. Each step runs whatever the ones before it
        raised (a failed start has no setpoint to hold: the drives, the link and the twin's thread must still be
        released, or they keep running in this process); the first error is raised after the log is closed."""
        errors: list[BaseException] = []

        def step(fn) -> None:  # noqa: ANN001
            try:
                fn()
            except Exception as e:  # noqa: BLE001 - raised after the rest is released
                errors.append(e)

        def hold() -> None:
            for _ in range(3):
                self.master.cycle(np.where(self._csp, self.q_setpoint[np.maximum(self._master_idx, 0)],
                                           np.nan), np.where(self._csp, np.nan, 0.0))

        try:
            if self.master is not None:
                if self.q_setpoint.size and self._master_idx.size:   # brought up: hold where it is
                    step(hold)
                step(self.master.disable)
                step(self.master.shutdown)
            if self.switch is not None:
                step(lambda: self.switch.cancel("service shutdown"))
            if self.link is not None:
                step(self.link.stop)
            if self.sim_robot is not None:
                step(self.sim_robot.stop)
                for b in getattr(self, "_sim_buses", {}).values():
                    step(b.shutdown)
            for b in getattr(self, "_owned_buses", []):
                step(b.shutdown)
        finally:
            if self.recorder is not None:
                ticks, over = self.stats.ticks, self.stats.overruns
                self.event("INFO", f"shutdown: {ticks} ticks, {over} overruns, worst tick "
                                   f"{self.stats.max_tick_s * 1e3:.2f} ms; {self.stats.summary()}")
                if self.sim_robot is not None:
                    r = self.sim_robot
                    self.event("INFO", f"twin: {r.steps} iterations ({r.assists} by the loop, {r.coalesced_syncs} "
                                       f"SYNCs answered by a later one), {r.physics_steps} "
                                       f"physics steps, longest "
                                       f"gap {r.max_gap_s * 1e3:.1f} ms, {r.overruns} stalls beyond the catch-up "
                                       f"({r.lost_s:.3f} s given up)")
                self.recorder.close()
                self.recorder = None
        if errors:
            raise errors[0]


_PRESET_EDGES = frozenset(f"preset_{n}" for n in PRESET_NAMES)


def _without_presets(inp: OperatorInput | None) -> OperatorInput | None:
    """Preset buttons start a planned switch (paper 4.4), so teleop does not see them."""
    if inp is None or not (inp.pressed & _PRESET_EDGES):
        return inp
    import dataclasses

    return dataclasses.replace(inp, pressed=inp.pressed - _PRESET_EDGES)


def _drive_faults(faults) -> list:
    """The master's latched faults that are the drives' own: the quick stop the service commanded (e-stop,
    protective stop) is latched by the master too, but it is the operator's stop, reset by its own reset."""
    return [f for f in faults if f.reason is not FaultReason.QUICK_STOP_COMMANDED]


def _replace_url(link_cfg, url: str):
    import dataclasses

    return dataclasses.replace(link_cfg, url=url)
