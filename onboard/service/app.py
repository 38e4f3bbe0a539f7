"""The onboard service: wiring of every layer and the fixed-rate control loop.

One process. The control loop (this module, one thread) owns the robot state and is the only writer of motor
setpoints; every tick it
1. takes the drive feedback of the last CAN cycle, the latest operator input and any commands;
2. asks the motion source for a request: the planner's trajectory executor while a configuration switch runs,
   otherwise the teleop controller (Cartesian, joint or base mode);
3. passes the request through the safety supervisor (the last stage for every source);
4. sends the supervisor's setpoints to the drives (SYNC + RPDO) and reads their TPDOs;
5. hands status, setpoints and joint states to the recorder (non-blocking) and telemetry to the link.
MAVLink I/O, the planner, the recorder and the simulator run in their own threads and never block the loop.
"""

from __future__ import annotations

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
    MAV_RESULT_CANCELLED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_WARNING,
)
from onboard.link.endpoint import MavlinkEndpoint
from onboard.link.modes import PRESET_RANDOM
from onboard.link.params import ParamStore
from onboard.link.telemetry import TelemetrySnapshot
from onboard.model import ARMS, TRACK_JOINTS, Presets, RobotModel
from onboard.motors.master import DriveMaster
from onboard.planning.request import SwitchRequest
from onboard.planning.switch import DONE, EXECUTING, FAILED, PAUSED, PLANNING, ConfigurationSwitch
from onboard.record import topics as T
from onboard.record.recorder import Recorder
from onboard.safety.motion_request import MotionRequest
from onboard.safety.status import INTERNAL_ERROR, PROTECTIVE_STOP
from onboard.safety.supervisor import Supervisor
from onboard.service import status_report as SR
from onboard.service.config import ServiceConfig
from onboard.service.service_params import register_service_params
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput

SEV_WARNING, SEV_CRITICAL = MAV_SEVERITY_WARNING, MAV_SEVERITY_CRITICAL
PRESET_NAMES = ("folded", "extended")
MODE_BY_NUMBER = {0: "cartesian", 1: "joint", 2: "base"}
MODE_NUMBER = {v: k for k, v in MODE_BY_NUMBER.items()}
TRAJECTORY_LAG_RAD = 2e-3   # the supervisor's output within this of the trajectory sample: the trajectory runs on
TRAJECTORY_BLOCKED_S = 3.0  # held back this long: the switch is aborted with the supervisor's reason
# statuses under which a planned trajectory pauses (it resumes when they clear)
BLOCKING_CODES = {"DEADMAN_RELEASED", "ESTOP_LATCHED", "STALE_INPUT", "LINK_LOST", "DISARMED", "WAIT_FOR_NEUTRAL",
                  "FAULT"}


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

    def add_phase(self, name: str, dt_s: float) -> None:
        lst = self.phase_s.setdefault(name, [])
        if len(lst) < 200_000:
            lst.append(dt_s)


def parse_can_spec(spec: str) -> tuple[str, list[str]]:
    """``socketcan:can0,can1`` -> ("socketcan", ["can0", "can1"])."""
    if ":" not in spec:
        raise StartupError(f"--can {spec!r}: expected INTERFACE:CH1[,CH2], e.g. socketcan:can0,can1")
    iface, chans = spec.split(":", 1)
    channels = [c for c in chans.split(",") if c]
    if iface not in ("socketcan", "virtual") or not channels:
        raise StartupError(f"--can {spec!r}: interface must be socketcan or virtual, with at least one channel")
    return iface, channels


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
        self._last_codes: frozenset[str] = frozenset()
        self._last_input_seq = -1
        self._preset_cmd: Command | None = None
        self._last_progress_ack_s = 0.0
        self._last_tf_s = 0.0
        self._last_telemetry_s = 0.0
        self._fault_reported = 0
        self._last_status = None
        self._traj_time = 0.0
        self._traj_blocked_s = 0.0
        self._traj_request: np.ndarray | None = None
        self._last_tick_start = 0.0
        self._reseeded = False
        self.sim_robot = None
        self.master: DriveMaster | None = None
        self.link: MavlinkEndpoint | None = None
        self.recorder: Recorder | None = None
        self.switch: ConfigurationSwitch | None = None
        self._switch_cmd: Command | None = None
        self._switch_rid = 0
        self._switch_state = ""
        self._switch_t0 = 0.0
        self._switch_status = None
        self._switch_failed_s = -math.inf
        self._stopping = ""              # why the drives were quick-stopped (e-stop, protective stop, error)
        self._reseed_when_enabled = False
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
        cfg = self.cfg
        try:
            self.model = RobotModel(cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf))
            self.presets = Presets(self.model, cfg.model.path(cfg.model.presets))
        except Exception as e:
            raise StartupError(f"robot model: {e}") from e
        self.recorder = Recorder(self.log_path, cfg.record).start() if cfg.record.enabled else None
        self._record_start()
        q0 = self.presets.configuration("folded", "folded")
        q0[self.model.q_index("long_arm_gripper")] = self.presets.gripper_open_m
        q0[self.model.q_index("short_arm_gripper")] = self.presets.gripper_open_m
        buses = self._open_buses(q0)
        self.master = DriveMaster(cfg.motors, buses=buses, frame_hook=self._can_hook)
        self._master_idx = np.array([self.model.q_index(j) if j in self.model.joint_names else -1
                                     for j in self.master.joint_names])
        self._csp = self._master_idx >= 0
        self._track_idx = [self.master.joint_names.index(j) for j in TRACK_JOINTS]
        for load in self.master.bus_loads.values():
            self.event("INFO", load.describe())
        self.supervisor = Supervisor(self.model, cfg.safety, self.dt_s)
        self.teleop = TeleopController(self.model, self.presets, cfg.teleop, self.dt_s)
        # the planner gets its own model: RobotModel keeps scratch data and is not thread-safe
        self.switch = ConfigurationSwitch(
            self.model, self.presets, cfg.planning, threshold_m=cfg.safety.threshold_m,
            ground_threshold_m=cfg.safety.ground_threshold_m,
            planner_model=RobotModel(cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)),
            safety=cfg.safety)
        self.params = ParamStore(path=Path(self.param_file) if self.param_file else None)
        register_service_params(self.params, cfg)
        self._apply_persisted_params()
        try:
            self.link = MavlinkEndpoint(_replace_url(cfg.link, self.mavlink_url), self.params,
                                        signing_key=self.signing_key, packet_hook=self._mavlink_hook)
        except OSError as e:
            raise StartupError(f"MAVLink {self.mavlink_url}: {e}") from e
        self.link.start()
        self._record_params()
        # Everything allocated so far (model, URDF, dialect, numpy, pybullet bindings) moves to the permanent
        # generation: a full collection then scans only what the run itself allocates (measured: a 49 ms gen-2
        # pause without this). Done before bring-up: the collection itself takes long enough to miss heartbeats.
        gc.collect()
        gc.freeze()
        # bring-up last: from here on the drives watch the master's heartbeat, which the loop produces
        try:
            fb = self.master.bring_up()
        except Exception as e:
            raise StartupError(f"drive bring-up: {e}") from e
        q_meas = self._measured_q(fb, q0)
        self.supervisor.seed(q_meas)
        derived = {"following_error_window": dict(zip(self.model.joint_names,
                                                      self.supervisor.following_error_bounds.tolist(), strict=True))}
        self.record("/config", T.config_message(time.time_ns(), {**self.cfg.to_log_dict(), "derived": derived},
                                                source="configuration + derived (onboard/safety/measured.py)"))
        self.q_setpoint = q_meas.copy()
        self.q_measured = q_meas.copy()
        self.track_setpoint = np.zeros(2)
        self.startup_s = time.monotonic() - t0
        self.event("INFO", f"ready in {self.startup_s:.2f} s: {len(self.master.joint_names)} drives enabled, "
                           f"MAVLink on {self.mavlink_url}, log {self.log_path}")
        return self.startup_s

    def _open_buses(self, q0: np.ndarray) -> dict[str, can.BusABC] | None:
        if self.sim:
            from sim.robot import SimulatedRobot

            # python-can's virtual interface: one channel per bus, unique to this process and run
            run = uuid.uuid4().hex[:8]
            chans = {name: f"sim-{run}-{name}" for name in self.cfg.motors.buses}
            master_buses = {n: can.Bus(interface="virtual", channel=c, receive_own_messages=False)
                            for n, c in chans.items()}
            sim_buses = {n: can.Bus(interface="virtual", channel=c, receive_own_messages=False)
                         for n, c in chans.items()}
            initial = {j: float(q0[self.model.q_index(j)]) for j in self.model.joint_names}
            self.sim_robot = SimulatedRobot(self.cfg.motors, buses=sim_buses, realtime=self.sim_realtime,
                                            initial_positions=initial,
                                            physics_hz=self.cfg.loop.sim_physics_hz).start()
            self._sim_buses = sim_buses
            self.sim_channels = chans  # bus name -> virtual channel (tests and benchmarks listen there)
            self._owned_buses = list(master_buses.values())
            return master_buses
        if self.can_spec:
            iface, channels = parse_can_spec(self.can_spec)
            names = list(self.cfg.motors.buses)
            if len(channels) != len(names):
                raise StartupError(f"--can gives {len(channels)} channel(s) for {len(names)} configured bus(es) "
                                   f"({', '.join(names)})")
            try:
                buses = {n: can.Bus(interface=iface, channel=c,
                                    bitrate=self.cfg.motors.buses[n].bitrate) for n, c in zip(names, channels,
                                                                                               strict=True)}
            except Exception as e:
                raise StartupError(f"CAN: cannot open {self.can_spec}: {e}") from e
            self._owned_buses = list(buses.values())
            return buses
        self._owned_buses = []
        return None

    def _measured_q(self, fb, base: np.ndarray) -> np.ndarray:
        q = np.array(base, dtype=float)
        q[self._master_idx[self._csp]] = fb.positions[self._csp]
        return q

    # ------------------------------------------------------------------ the loop
    def request_stop(self) -> None:
        self._stop.set()

    def run(self) -> int:
        """The fixed-rate loop until stopped (signal, ``--duration``); then shut down. Returns the exit code."""
        period = self.dt_s
        sys.setswitchinterval(self.cfg.loop.gil_switch_interval_s)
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
            self.shutdown()
        return self.exit_code

    def step(self, now: float) -> None:
        """One tick (see the module docstring)."""
        assert self.master is not None and self.link is not None and self.switch is not None
        self.tick += 1
        stamp_ns = time.time_ns()
        clock = time.perf_counter
        t0 = clock()
        fb = self.master.feedback()
        self.q_measured = self._measured_q(fb, self.q_setpoint)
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
        if fb.faults and not op.fault:
            op.report_drive_fault(str(fb.faults[0]))
        self._after_stop(fb)
        t1 = clock()
        # motion source: the planned trajectory while a switch runs, otherwise teleop
        request = self._planner_request(now, inp)
        if request is None:
            request = self.teleop.step(self._teleop_input(inp), self.q_setpoint)
        t2 = clock()
        # the measured configuration is guarded while the drives follow (not during a stop or a re-enable)
        following = fb.enabled and not self._stopping and not self._reseed_when_enabled
        out = self.supervisor.tick(request, inp, now, hb_age, self.q_measured if following else None)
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
        vel_targets[self._track_idx] = self.track_setpoint
        fb = self.master.cycle(pos_targets, vel_targets)
        t4 = clock()
        self._report(stamp_ns, now, out, fb, request, inp, hb_age)
        t5 = clock()
        st = self.stats
        st.add_phase("input_commands", t1 - t0)
        st.add_phase("motion_source", t2 - t1)
        st.add_phase("supervisor", t3 - t2)
        st.add_phase("can_cycle", t4 - t3)
        st.add_phase("report", t5 - t4)

    def _add_service_codes(self, st, fb, now: float) -> None:
        """Reasons for holding that the service knows and the supervisor does not: drive faults, planning."""
        if fb.faults:
            st.add("DRIVE_FAULT")
        sw = self._switch_status
        if sw is not None:
            if sw.state == PLANNING:
                st.add("PLANNING")
            elif sw.state in (EXECUTING, PAUSED):
                st.add("PLANNED_MOTION")
            elif sw.state == FAILED and now - self._switch_failed_s < 5.0:
                st.add("PLANNER_FAILED")

    # ------------------------------------------------------------------ stops
    def _quick_stop(self, why: str) -> None:
        """Stop category 1 (IEC 60204-1 9.2.2): quick stop at the drives (controlword quick stop, ramp 0x6085,
        option 0x605A), after which they disable with the brakes applied; the planned switch is cancelled."""
        self._stopping = why
        self.master.quick_stop(why)
        self.switch.cancel(why)
        self.event("WARNING", f"quick stop at the drives: {why}")
        self.link.statustext(SEV_CRITICAL, f"STOP: {why}"[:50])

    def _after_stop(self, fb) -> None:
        """While stopped, the setpoints follow the measurement (the drives stopped where their ramp ended);
        once the operator has reset and the drives are enabled again, the supervisor restarts from there."""
        op = self.supervisor.operator
        if self._stopping:
            self.q_setpoint = self.q_measured.copy()
            if not (op.estop_latched or op.fault):   # reset by the operator: bring the drives back
                self._stopping = ""
                self._reenable()
        if self._reseed_when_enabled and fb.enabled:
            self._reseed_when_enabled = False
            self.supervisor.seed(self.q_measured)
            self.q_setpoint = self.supervisor.q_setpoint
            self._reseeded = True
            self.event("INFO", "drives enabled again; setpoints re-seeded from the measured positions "
                               "(motion needs neutral sticks and a fresh deadman press)")

    def _reenable(self) -> None:
        if self.master.faults:
            self.master.fault_reset()
        else:
            self.master.enable()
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
                self.link.statustext(SEV_CRITICAL, f"internal error: {type(e).__name__}"[:50])
            except Exception:
                pass
        try:
            if not self._stopping:
                self._quick_stop(f"{INTERNAL_ERROR}: {type(e).__name__}: {e}")
            hold = np.where(self._csp, self.q_measured[np.maximum(self._master_idx, 0)], np.nan)
            self.master.cycle(hold, np.where(self._csp, np.nan, 0.0))   # keep SYNC and the heartbeat going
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
        elif cmd.kind == "preset":
            self._preset_from_command(cmd)
        elif cmd.kind == "cancel":
            self._cancel_switch(cmd)
        else:
            self.link.ack(cmd, MAV_RESULT_DENIED, text=f"command {cmd.kind} not handled")

    def _cancel_switch(self, cmd: Command) -> None:
        st = self.switch.status()
        if st.state not in (PLANNING, EXECUTING, PAUSED):
            self.link.ack(cmd, MAV_RESULT_FAILED, text="no configuration switch is running")
            return
        self.switch.cancel(f"cancelled by sysid {cmd.source_sysid}")
        # COMMAND_CANCEL has no ACK of its own: the cancelled command is answered with CANCELLED
        self.link.ack(cmd, MAV_RESULT_CANCELLED, text="switch cancelled")
        self._switch_cmd = None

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
                    self.link.statustext(SEV_WARNING, v.reason[:50])
        if "fault_reset" in p:
            v = self._fault_reset(inp.source_sysid, inp)
            if not v.ok:
                self.link.statustext(SEV_WARNING, v.reason[:50])
        if self.teleop.mode != "joint":   # in joint mode the preset buttons are held for eq. 1 (teleop)
            for name in PRESET_NAMES:
                if f"preset_{name}" in p:
                    self._start_preset(None, (self.teleop.arm,), name)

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
        had = op.fault or (str(self.master.faults[0]) if self.master.faults else "")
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

    def _arm(self, sysid: int, inp: OperatorInput | None):
        op = self.supervisor.operator
        v = op.arm(sysid, inp, heartbeat_ok=self.link.heartbeat_age_s(sysid) <= self.cfg.safety.link_lost_s,
                   drive_fault=bool(self.master.faults))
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
        self.switch.cancel(why)
        self.event("WARNING", why)
        self.link.statustext(SEV_WARNING, why[:50])

    # ------------------------------------------------------------------ configuration switches
    def _start_preset(self, cmd: Command | None, arms: tuple[str, ...], name: str,
                      req: SwitchRequest | None = None) -> None:
        """Plan (OMPL RRT-Connect, both arms' joint space) and then execute a switch of ``arms`` to preset
        ``name``; ``cmd`` is the MAVLink command to answer, None for a gamepad button."""
        st = self.switch.status()
        if st.state in (PLANNING, EXECUTING, PAUSED):
            if cmd is not None:
                self.link.ack(cmd, MAV_RESULT_TEMPORARILY_REJECTED, text="a configuration switch is already running")
            return
        req = req or SwitchRequest(**{a: name for a in arms})
        rid = self.switch.request(self.q_setpoint, req)
        self._switch_cmd, self._switch_rid, self._switch_state = cmd, rid, PLANNING
        self._switch_t0 = time.monotonic()
        self.record("/planner", T.planner_event(time.time_ns(), rid, "request", arms=list(arms), preset=name,
                                                start=self.q_setpoint.tolist()))
        self.event("INFO", f"configuration switch {rid}: {req.describe()}")
        if cmd is not None:
            self.link.ack(cmd, MAV_RESULT_IN_PROGRESS, progress=0.0, text=f"planning {'+'.join(arms)} -> {name}")

    def _preset_from_command(self, cmd: Command) -> None:
        arms = {0: ("long_arm",), 1: ("short_arm",), 2: ARMS}.get(cmd.arm if cmd.arm is not None else -1)
        if cmd.preset == PRESET_RANDOM:
            seed = int(cmd.params[2]) if len(cmd.params) > 2 and math.isfinite(cmd.params[2]) else self.tick
            self._start_preset(cmd, ARMS, "random", SwitchRequest(random_seed=seed))
            return
        name = PRESET_NAMES[cmd.preset] if cmd.preset is not None and 0 <= cmd.preset < len(PRESET_NAMES) else None
        if arms is None or name is None:
            self.link.ack(cmd, MAV_RESULT_DENIED, text=f"unknown arm {cmd.arm} or preset {cmd.preset}")
            return
        self._start_preset(cmd, arms, name)

    def _planner_request(self, now: float, inp: OperatorInput | None) -> MotionRequest | None:
        """The switch as a motion source: hold while planning, the trajectory while executing; None when no
        switch runs (teleop drives)."""
        st = self.switch.status()
        self._switch_status = st
        self._report_switch(st, now)
        if st.state == PLANNING:
            return MotionRequest(source="hold", q_desired=self.q_setpoint.copy())
        if st.state in (EXECUTING, PAUSED):
            last = self._last_status.codes if self._last_status is not None else ()
            allowed = (inp is not None and "deadman" in inp.held and self.armed
                       and not set(last) & BLOCKING_CODES)
            # Trajectory time is loop time (ticks x period), and it only runs while the supervisor passes the
            # trajectory: a late tick or a supervisor that slows the motion (e.g. scaling an approach inside the
            # threshold) slows the trajectory instead of letting it run ahead of the arms.
            if self._traj_request is not None:
                lag = float(np.max(np.abs(self.q_setpoint - self._traj_request)))
                if lag <= TRAJECTORY_LAG_RAD:
                    self._traj_time += self.dt_s
                    self._traj_blocked_s = 0.0
                else:
                    self._traj_blocked_s += self.dt_s
                    if self._traj_blocked_s > TRAJECTORY_BLOCKED_S:
                        self.switch.abort(f"the supervisor held the planned path for {TRAJECTORY_BLOCKED_S:.0f} s "
                                          f"({', '.join(last) or 'no code'}); switch aborted")
                        self._traj_request = None
                        return MotionRequest(source="hold", q_desired=self.q_setpoint.copy())
            else:
                self._traj_time += self.dt_s
            q_des = self.switch.step(self._traj_time, self.q_setpoint, allowed)
            if q_des is None:
                self._traj_request = None
                return MotionRequest(source="hold", q_desired=self.q_setpoint.copy())
            self._traj_request = np.asarray(q_des, dtype=float)
            return MotionRequest(source="trajectory", q_desired=q_des,
                                 group=tuple(int(i) for i in self.model.planning_q_indices))
        self._traj_request = None
        return None

    def _report_switch(self, st, now: float) -> None:
        """Answer the preset command (IN_PROGRESS with progress, then ACCEPTED or FAILED) and log results."""
        if st.request_id != self._switch_rid or self._switch_rid == 0:
            return
        cmd = self._switch_cmd
        if st.state != self._switch_state:
            prev, self._switch_state = self._switch_state, st.state
            elapsed = time.monotonic() - self._switch_t0
            fields = {"state": st.state, "reason": st.reason, "elapsed_s": elapsed}
            if st.path is not None and prev == PLANNING:
                fields.update(path_length_rad=float(st.path.length_rad), waypoints=st.path.waypoints,
                              **{k: v for k, v in getattr(st.path, "timings", {}).items()})
            self.record("/planner", T.planner_event(time.time_ns(), st.request_id, "result", **fields))
            if st.state == FAILED:
                self._switch_failed_s = now
            level = "WARNING" if st.state == FAILED else "INFO"
            self.event(level, f"configuration switch {st.request_id}: {st.state}: {st.reason}")
            if st.state in (DONE, FAILED):
                if cmd is not None:
                    ok = st.state == DONE
                    self.link.ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_FAILED,
                                  text=("switch done" if ok else f"switch failed: {st.reason}")[:50])
                elif st.state == FAILED:
                    self.link.statustext(SEV_WARNING, f"switch failed: {st.reason}"[:50])
                self._switch_rid = 0
                return
        if cmd is not None and now - self._last_progress_ack_s >= 0.5:
            self._last_progress_ack_s = now
            self.link.ack(cmd, MAV_RESULT_IN_PROGRESS, progress=float(st.progress))

    # ------------------------------------------------------------------ parameters
    def _apply_persisted_params(self) -> None:
        """Persisted parameter values (checked against the whole configuration when they were registered) are
        part of the configuration from the start: applied before the supervisor enforces anything."""
        from onboard.service.service_params import PARAMS, apply_changes

        if self.params.last_load_error:
            self.event("WARNING", f"parameters: {self.params.last_load_error}")
        values = {k: v for k, v in self.params.values().items() if k in PARAMS}
        new = apply_changes(self.cfg, values)
        if new != self.cfg:
            self.cfg = new
            self.supervisor.reconfigure(new.safety)
            self.teleop.reconfigure(new.teleop)
            self.event("INFO", "persisted parameters applied at start-up")
            self.record("/config", T.config_message(time.time_ns(), self.cfg.to_log_dict(),
                                                    source=f"models/default.toml + {self.param_file}"))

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
        except ConfigError as e:
            self.event("ERROR", f"parameters {', '.join(changes)} not applied: {e}")
            self.link.statustext(SEV_WARNING, f"params not applied: {e}"[:50])
            return
        self.cfg = new
        self.teleop.reconfigure(new.teleop)
        self.event("INFO", "parameters changed: " + ", ".join(f"{k}={v}" for k, v in changes.items()))
        self._record_params(changed=list(changes))
        self.record("/config", T.config_message(time.time_ns(), self.cfg.to_log_dict(), source="PARAM_SET"))

    # ------------------------------------------------------------------ reporting
    def event(self, level: str, message: str) -> None:
        self.record("/events", T.log_event(time.time_ns(), level, message))
        if level in ("WARNING", "ERROR", "FATAL"):
            print(f"[onboard] {level}: {message}", flush=True)

    def record(self, topic: str, msg: dict) -> None:
        if self.recorder is not None:
            self.recorder.write(topic, msg)

    def _record_start(self) -> None:
        now = time.time_ns()
        srdf = self.cfg.model.path(self.cfg.model.srdf)
        self.record("/robot_description", T.robot_description(self.model.urdf_text, srdf.read_text()))
        self.record("/config", T.config_message(now, self.cfg.to_log_dict(), source="models/default.toml"))

    def _record_params(self, changed: list[str] | None = None) -> None:
        self.record("/params", T.params(time.time_ns(), self.params.values(), changed or []))

    def _can_hook(self, bus: str, direction: str, msg: can.Message) -> None:
        if self.recorder is not None:
            self.recorder.write(T.can_topic(bus, direction), T.can_frame_from_message(time.time_ns(), bus, msg))

    def _mavlink_hook(self, direction: str, msg, raw: bytes, signing: str) -> None:
        """Every packet in and out, raw bytes and decoded fields, with the signing result in the recorder's
        vocabulary (the link says ok/signed, off/unsigned, or why a signature failed)."""
        if self.recorder is None:
            return
        result = _SIGNING_RESULT.get(signing, "invalid")
        try:
            msg_id, fields = msg.get_msgId(), msg.to_dict()
        except Exception:  # BAD_DATA and other undecodable input: raw bytes only
            msg_id, fields = -1, {}
        self.recorder.write(f"/mavlink/{direction}", T.mavlink_packet(
            time.time_ns(), raw, msg_id, msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(),
            msg.get_seq(), fields, result))

    def _report(self, stamp_ns: int, now: float, out, fb, request: MotionRequest, inp, hb_age: float) -> None:
        st = out.status
        codes = frozenset(st.codes)
        self.record("/supervisor/status", SR.status_message(stamp_ns, self.tick, st, mode=self.teleop.mode,
                                                            arm=self.teleop.arm, armed=self.armed,
                                                            source=request.source))
        sp = T.setpoints(stamp_ns, self.tick, self.dt_s, self.model.joint_names, self.q_setpoint,
                         TRACK_JOINTS, self.track_setpoint, source=request.source)
        sp["group"] = [self.model.joint_names[i] for i in st.group]   # what the motion source commanded
        if self._reseeded:
            sp["reseeded"] = True
            self._reseeded = False
        if st.quick_stop:
            sp["quick_stop"] = True  # an emergency brake of the final check: the log check applies that limit
        self.record("/setpoints", sp)
        self.record("/joint_states", T.joint_states(stamp_ns, fb.joint_names, fb.positions, fb.velocities))
        if now - self._last_tf_s >= 0.05:
            self._last_tf_s = now
            self.record("/tf", T.frame_transforms(stamp_ns, self.model.link_poses(self.q_setpoint)))
        if codes != self._last_codes:
            added, removed = sorted(codes - self._last_codes), sorted(self._last_codes - codes)
            msg = "safety: " + " ".join([f"+{c}" for c in added] + [f"-{c}" for c in removed])
            self.event("INFO", msg)  # the link sends the operator its own rate-limited STATUSTEXT of the change
            self._last_codes = codes
        if len(fb.faults) > self._fault_reported:
            for f in fb.faults[self._fault_reported:]:
                self.event("ERROR", f"drive fault: {f}")
                self.link.statustext(SEV_CRITICAL, str(f)[:50])
            self._fault_reported = len(fb.faults)
            self.switch.cancel("drive fault")
        elif not fb.faults:
            self._fault_reported = 0
        if now - self._last_telemetry_s >= 1.0 / self.cfg.link.telemetry_rate_hz:
            self._last_telemetry_s = now
            self.link.send_telemetry(self._snapshot(out, fb, inp, hb_age))

    def _snapshot(self, out, fb, inp, hb_age: float) -> TelemetrySnapshot:
        st = out.status
        m = self.model
        m.forward(self.q_setpoint)
        arms = st.arms
        counters = self.master.counters
        loads = [bl.load for bl in self.master.bus_loads.values()]
        sw = self.switch.status()
        return TelemetrySnapshot(
            joint_positions=dict(zip(fb.joint_names, map(float, fb.positions), strict=True)),
            joint_velocities=dict(zip(fb.joint_names, map(float, fb.velocities), strict=True)),
            long_tool_m=tuple(m.frame_position("long_arm_tool")),
            short_tool_m=tuple(m.frame_position("short_arm_tool")),
            selected_arm=0 if self.teleop.arm == "long_arm" else 1,
            mode=MODE_NUMBER.get(self.teleop.mode, 0),
            active_codes=tuple(sorted(st.codes)),
            long_walls=frozenset(SR.wall_names(st, "long_arm")),
            short_walls=frozenset(SR.wall_names(st, "short_arm")),
            min_distance_m=tuple(arms[a].distance_m if a in arms else math.nan for a in ARMS),
            min_pair="|".join(SR.closest(st)[1] or ()),
            threshold_m=self.cfg.safety.threshold_m,
            collision_state=tuple(arms[a].collision_state if a in arms else 0 for a in ARMS),
            watchdog_ok=hb_age < self.cfg.safety.link_lost_s and inp is not None
            and (time.monotonic() - inp.stamp_s) < self.cfg.safety.stale_input_s,
            input_age_s=(time.monotonic() - inp.stamp_s) if inp is not None else math.inf,
            estop=self.supervisor.operator.estop_latched,
            deadman=inp is not None and "deadman" in inp.held,
            planner_state=_PLANNER_STATE.get(sw.state, "idle"),
            planner_progress=float(sw.progress),
            can_state="fault" if fb.faults else ("ok" if fb.enabled else "degraded"),
            can_bus_load=max(loads) if loads else 0.0,
            can_error_frames=sum(c.error_frames for c in counters.values()),
            can_emcy_count=sum(1 for f in fb.faults if "EMCY" in str(f)),
            can_nodes_ok_mask=int(sum(1 << i for i, s in enumerate(fb.fresh) if s)),
            can_nodes_expected=len(fb.joint_names),
            cpu_load=min(1.0, self.stats.max_tick_s / self.dt_s),
        )

    # ------------------------------------------------------------------ shutdown
    def shutdown(self) -> None:
        """Hold, disable the drives, stop the threads, close the log."""
        try:
            if self.master is not None:
                try:
                    for _ in range(3):
                        self.master.cycle(np.where(self._csp, self.q_setpoint[np.maximum(self._master_idx, 0)],
                                                   np.nan), np.where(self._csp, np.nan, 0.0))
                    self.master.disable()
                finally:
                    self.master.shutdown()
            if self.switch is not None:
                self.switch.cancel("service shutdown")
            if self.link is not None:
                self.link.stop()
            if self.sim_robot is not None:
                self.sim_robot.stop()
                for b in getattr(self, "_sim_buses", {}).values():
                    b.shutdown()
            for b in getattr(self, "_owned_buses", []):
                b.shutdown()
        finally:
            if self.recorder is not None:
                ticks, over = self.stats.ticks, self.stats.overruns
                self.event("INFO", f"shutdown: {ticks} ticks, {over} overruns, worst tick "
                                   f"{self.stats.max_tick_s * 1e3:.2f} ms")
                self.recorder.close()
                self.recorder = None


_SIGNING_RESULT = {"ok": "valid", "signed": "valid", "valid": "valid", "unsigned": "unsigned", "off": "unsigned",
                   "not_checked": "not_checked"}
_PLANNER_STATE = {PLANNING: "planning", EXECUTING: "moving", PAUSED: "moving", DONE: "succeeded",
                  FAILED: "failed"}
_PRESET_EDGES = frozenset(f"preset_{n}" for n in PRESET_NAMES)


def _without_presets(inp: OperatorInput | None) -> OperatorInput | None:
    """Preset buttons start a planned switch (paper 4.4), so teleop does not see them."""
    if inp is None or not (inp.pressed & _PRESET_EDGES):
        return inp
    import dataclasses

    return dataclasses.replace(inp, pressed=inp.pressed - _PRESET_EDGES)


def _replace_url(link_cfg, url: str):
    import dataclasses

    return dataclasses.replace(link_cfg, url=url)
