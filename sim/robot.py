"""The simulated robot: one CiA 402 drive emulator per configured node, on the configured CAN buses, driving
the pybullet joints of models/dualarm/dualarm.urdf, all stepped by one thread at ``physics_hz`` (1 kHz by default).

Each loop iteration (one physics step of 1/physics_hz s):
  1. run queued fault-injection commands (so they act in the loop thread, no locks on drive state);
  2. drain every bus (``recv(timeout=0)``) and route frames: NMT, SYNC and heartbeats to every drive on the
  bus,
     SDO requests and RPDOs by COB-ID; SYNC makes the drives latch their RPDO data and answer with TPDOs (of
     several SYNCs drained at once only the last is answered: the physics has not moved between them);
  3. tick every drive (heartbeat producer, heartbeat consumer / 0x6007 reaction, fault reaction);
  4. hand every drive's motor command to pybullet, step, and give the drives their new actual values;
  5. send the frames the drives produced.
With ``realtime=True`` the loop is paced to the wall clock and the physics keeps the wall clock's time: an
iteration that comes late (the host is loaded, or the GIL is held by the service sharing this process) steps
the physics once per period it owes, with the drives' latest motor commands, before it samples the actual
values; so a starved twin still moves its joints as far as real drives would have in that time instead of
falling behind its own targets (which the supervisor would rightly see as a following error). At most
``_MAX_CATCH_UP`` periods are made up in one iteration; a longer stall restarts the schedule and is counted in
``overruns`` (and ``lost_s``, the physics time given up). A thread sharing the twin's interpreter can be starved
of the GIL for 100 ms and more (measured in the service: the twin's thread waiting while the loop ran); the
service's loop therefore calls :meth:`SimulatedRobot.assist` every tick, which runs the iteration itself when the
twin's thread has not run one for 10 ms (one iteration at a time, under a lock; ``assists`` counts them). With
``backup_after_s`` set (the service's loop sets it while it runs) the loop drives the twin every tick and the
twin's own thread is only the backup: a thread starved of the GIL in the middle of its iteration would
otherwise hold the lock, and the twin with it, for as long as it waits.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import can

from onboard.motors.virtual_bus import open_bus
from sim import protocol
from sim.cia402 import State
from sim.drive import DriveEmulator
from sim.hardware import JointHardware, hardware_from_config
from sim.physics import DEFAULT_URDF, JointPhysics
from sim.protocol import NmtState

_MAX_CATCH_UP = 50  # periods made up in one late iteration (100 ms at the default 500 Hz)


class SimulatedRobot:
    """Emulated drives + physics. ``config``: the ``[motors]`` section, of which the twin reads only the wiring
    (buses) and the physical facts of each joint (:func:`sim.hardware.hardware_from_config`); ``hardware``
    overrides those facts per joint (a test's wrong wiring or a different motor). ``buses``: opened python-can
    buses by bus name (default: open the configured interface and channel). ``initial_positions``: joint ->
    rad (m) at start. Use as a context manager or call :meth:`start` / :meth:`stop`."""

    def __init__(
        self,
        config: Any,
        buses: Mapping[str, can.BusABC] | None = None,
        realtime: bool = True,
        initial_positions: Mapping[str, float] | None = None,
        physics_hz: float = 1000.0,
        urdf_path: str = str(DEFAULT_URDF),
        gravity: bool = True,
        hardware: Mapping[str, JointHardware] | None = None,
        gravity_compensated: Sequence[str] = (),
    ) -> None:
        """``gravity_compensated``: joints whose gravity load the robot carries outside the drives
        (``[robot].gravity_compensated``, ``sim/physics.py``)."""
        if not 240.0 <= physics_hz <= 10_000.0:
            raise ValueError(f"physics_hz = {physics_hz}: must be in [240, 10000]")
        self.config = config
        self.realtime = realtime
        self.dt_s = 1.0 / physics_hz
        self.hardware = {**hardware_from_config(config), **dict(hardware or {})}
        self.joint_names = tuple(self.hardware)
        self.physics = JointPhysics(self.joint_names, initial_positions, self.dt_s, urdf_path, gravity,
                                    gravity_compensated)
        self.drives: dict[str, DriveEmulator] = {}
        for k, joint in enumerate(self.joint_names):
            d = DriveEmulator(self.hardware[joint], self.physics.limits[k], float(self.physics.q[k]))
            d.dt_s = self.dt_s
            self.drives[joint] = d
        given = dict(buses or {})
        self._owned: list[can.BusABC] = []
        self.buses: dict[str, can.BusABC] = {}
        for name, bc in config.buses.items():
            if name in given:
                self.buses[name] = given[name]
            else:
                b = open_bus(bc.interface, bc.channel, bc.bitrate)
                self.buses[name] = b
                self._owned.append(b)
        self._on_bus: dict[str, list[tuple[int, DriveEmulator]]] = {name: [] for name in self.buses}
        for k, joint in enumerate(self.joint_names):
            self._on_bus[self.hardware[joint].bus].append((k, self.drives[joint]))
        self._routes: dict[str, dict[int, tuple[str, DriveEmulator]]] = {}
        self._route_versions: dict[str, int] = {}
        self._commands: queue.SimpleQueue[Callable[[float], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._snapshot_q: list[float] = self.physics.q.tolist()
        self._drive_list = list(self.drives.values())
        self.steps = 0
        self.overruns = 0
        self.lost_s = 0.0        # physics time given up in stalls longer than _MAX_CATCH_UP periods
        self.physics_steps = 0   # physics periods simulated (steps counts loop iterations)
        self.max_gap_s = 0.0     # the longest time between the starts of two iterations
        self.assists = 0         # iterations run by assist() from another thread
        self.assist_skips = 0    # assist() calls that found the twin's thread iterating (and did not wait long enough)
        # None: the twin's thread runs every physics period. A float: another thread drives the twin with
        # assist() (the service's loop, every tick) and the twin's thread only runs an iteration when none ran
        # for that long (while the loop waits on something, at start-up, at shut-down)
        self.backup_after_s: float | None = None
        self.coalesced_syncs = 0  # SYNCs answered by a later one of the same drained batch
        self._iter_lock = threading.Lock()   # one iteration at a time: the twin's thread or assist()
        self._next_t = 0.0       # the physics time at the end of the next step
        self._last_iter_s = 0.0
        self.rx_frames = 0
        self.tx_frames = 0
        self.tx_errors = 0
        self.unrouted_frames = 0
        self.error: BaseException | None = None
        # the twin's own time (s); the wall clock unless a lockstep run (step_period) held it back: then the
        # wall clock minus the time the twin was held, so its time goes on without a jump when it is released
        self._clock_offset_s = 0.0
        self.lockstep = False      # while True the twin's thread and assist() leave it to step_period()
        self._lock_t = 0.0
        self._lock_due = 0.0       # in lockstep: the twin time the periods given so far add up to

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> SimulatedRobot:
        if self._thread is not None:
            raise RuntimeError("SimulatedRobot already started")
        self._thread = threading.Thread(target=self._run, name="sim-robot", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._iter_lock:   # an assist() from another thread finishes its iteration first
            for b in self._owned:
                b.shutdown()
            self._owned.clear()
            self.physics.close()

    def __enter__(self) -> SimulatedRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ observation (thread-safe snapshots)

    def joint_positions(self) -> dict[str, float]:
        with self._lock:
            return dict(zip(self.joint_names, self._snapshot_q, strict=True))

    def drive_state(self, joint: str) -> State:
        return self.drives[joint].state

    def brake_applied(self, joint: str) -> bool:
        return self.drives[joint].brake_applied

    def power_cycle(self, joint: str) -> None:
        """The drive loses its supply for a moment: defaults restored, boot-up sent, brake closed."""
        d = self.drives[joint]
        self._commands.put(d.power_cycle)

    def nmt_state(self, joint: str) -> NmtState:
        return self.drives[joint].nmt

    # ------------------------------------------------------------------ fault injection (act in the loop
    # thread)

    def stop_heartbeat(self, joint: str, stopped: bool = True) -> None:
        """The node stops (or resumes) producing its heartbeat; everything else keeps working."""
        d = self.drives[joint]
        self._commands.put(lambda now: setattr(d, "heartbeat_stopped", stopped))

    def send_emcy(self, joint: str, code: int, enter_fault: bool = True) -> None:
        """The node sends EMCY ``code`` and (by default) goes through FAULT REACTION ACTIVE to FAULT; with
        ``enter_fault=False`` it is a warning: error register 0, the drive keeps running."""
        d = self.drives[joint]
        self._commands.put(lambda now: d.inject_emcy(code, now, enter_fault))

    def store_other_value(self, joint: str, index: int, sub: int, stored: int) -> None:
        """A firmware quirk: the drive acknowledges writes to (index, sub) but keeps ``stored``."""
        d = self.drives[joint]
        self._commands.put(lambda now: d.quirks.__setitem__((index, sub), stored))

    def inject_following_error(self, joint: str, jammed: bool = True) -> None:
        """The joint jams where it is (an obstruction): it no longer follows targets, the encoder stays
        honest."""
        d = self.drives[joint]
        self._commands.put(lambda now: setattr(d, "jammed_at", d.q if jammed else None))

    def refuse_enable(self, joint: str, refuse: bool = True) -> None:
        """The drive stays in SWITCH ON DISABLED whatever the controlword says (e.g. safe torque off open)."""
        d = self.drives[joint]
        self._commands.put(lambda now: setattr(d, "refuse_enable", refuse))

    # ------------------------------------------------------------------ loop

    def _run(self) -> None:
        try:
            with self._iter_lock:
                self._next_t = self._last_iter_s = self.clock()
            while not self._stop.is_set():
                if self.lockstep:
                    time.sleep(0.001)
                    continue
                with self._iter_lock:
                    if self.lockstep:
                        continue
                    now = self.clock()
                    backup = self.backup_after_s
                    if backup is not None and self.realtime:    # another thread drives the twin (assist)
                        due = now - self._last_iter_s >= backup
                    else:
                        due = not self.realtime or now >= self._next_t   # not yet due when assist() just ran it
                    if due:
                        self._pass(now)
                    wake = self._next_t if backup is None else self._last_iter_s + backup
                if self.realtime:
                    delay = wake - self.clock()
                    if delay > 0:
                        time.sleep(delay)
        except BaseException as e:  # noqa: BLE001 - kept for the test or service to report
            self.error = e
            raise

    def _pass(self, now: float) -> None:
        """One iteration with the physics periods owed since ``_next_t`` (caller holds ``_iter_lock``)."""
        self.max_gap_s = max(self.max_gap_s, now - self._last_iter_s)
        self._last_iter_s = now
        steps = 1
        if self.realtime and now > self._next_t:
            owed = int((now - self._next_t) / self.dt_s)  # whole periods the physics is behind the clock
            steps += min(owed, _MAX_CATCH_UP)
            if owed > _MAX_CATCH_UP:  # a stall: give the rest up, restart the schedule
                self.overruns += 1
                self.lost_s += (owed - _MAX_CATCH_UP) * self.dt_s
                self._next_t = now - _MAX_CATCH_UP * self.dt_s
        self._iteration(now, steps)
        self._next_t += steps * self.dt_s

    def assist(self, now: float | None = None, after_s: float = 0.01, wait_s: float = 0.0) -> bool:
        """Run one iteration from the caller's thread if the twin's own thread has not run one for ``after_s``
        (it is starved of the GIL by the process it shares, e.g. the service's loop with ``onboard run --sim``):
        real drives do not wait for the master's interpreter. While the twin's thread is iterating, wait up to
        ``wait_s`` for it to finish (0: skip): the waiting caller gives up the GIL, so a thread starved of it in
        the middle of its iteration gets it back and finishes (measured in the paced demo on a loaded host: the
        loop skipped for 155 ms while the twin's thread held the lock, its physics lost 105 ms, a following
        error stopped the arm). Nothing before start and after stop. True if it ran one."""
        if self._thread is None or self._stop.is_set() or not self.realtime or self.lockstep:
            return False
        if not self._iter_lock.acquire(blocking=False):
            if wait_s <= 0.0 or not self._iter_lock.acquire(timeout=wait_s):
                self.assist_skips += 1
                return False
            now = None   # waited: the clock has moved on
        try:
            now = self.clock() if now is None or self._clock_offset_s else now
            if self._stop.is_set() or self.lockstep or now - self._last_iter_s < after_s:
                return False
            self._pass(now)
            self.assists += 1
            return True
        finally:
            self._iter_lock.release()

    def clock(self) -> float:
        """The twin's time (s): monotonic, the wall clock's pace outside lockstep runs, the time step_period()
        reached inside them (a master given this clock then sees exactly the twin's time)."""
        if self.lockstep:
            return self._lock_t
        return time.monotonic() - self._clock_offset_s

    def begin_lockstep(self) -> float:
        """Hold the twin's own pacing: from now on only :meth:`step_period` moves it, by exactly the time it is
        given, however long the caller takes (a rig test's cycle on a host too slow to run it in real time).
        Returns the twin's time. The drives and physics are the same; only whose clock paces them changes."""
        with self._iter_lock:
            self.lockstep = True
            self._lock_t = max(self.clock(), self._next_t - self.dt_s)
            self._lock_due = self._lock_t
            for d in self._drive_list:
                d.restart_sync_timing()
            return self._lock_t

    def step_period(self, period_s: float) -> float:
        """In lockstep: run the iterations (one physics step each) that fill ``period_s`` of twin time, the first
        of which drains what the master sent. Returns the twin's time after them. A period that is not a whole
        number of physics steps (5 ms at 500 Hz) carries its remainder to the next call: the twin's time stays
        within half a step of the periods given (rounding each call alone ran 4 ms of physics per 5 ms tick)."""
        if not self.lockstep:
            raise RuntimeError("step_period() outside begin_lockstep() / end_lockstep()")
        with self._iter_lock:
            self._lock_due += period_s
            for _ in range(max(1, round((self._lock_due - self._lock_t) / self.dt_s))):
                self._lock_t += self.dt_s
                self.max_gap_s = max(self.max_gap_s, self._lock_t - self._last_iter_s)
                self._last_iter_s = self._lock_t
                self._iteration(self._lock_t, 1)
            self._next_t = self._lock_t + self.dt_s
            return self._lock_t

    def end_lockstep(self) -> None:
        """Back to the wall clock's pace, the twin's time going on from where the lockstep left it."""
        with self._iter_lock:
            if not self.lockstep:
                return
            self._clock_offset_s = time.monotonic() - self._lock_t
            self.lockstep = False

    def _iteration(self, now: float, steps: int = 1) -> None:
        """One pass of the loop (module docstring); ``steps`` physics periods (more than one to catch up)."""
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                break
            cmd(now)
        for name, bus in self.buses.items():
            self._drain(name, bus, now)
        ph = self.physics
        for k, d in enumerate(self._drive_list):
            d.tick(now)
            cmd = d.motor_command(now)
            kind = cmd[0]
            if kind == "pos":
                ph.command_position(k, cmd[1], cmd[2], cmd[3])
            elif kind == "vel":
                ph.command_velocity(k, cmd[1], cmd[2])
            elif kind == "brake":
                ph.command_brake(k, cmd[1], cmd[2])
            else:
                ph.command_free(k)
        for _ in range(steps - 1):
            ph.advance()
        ph.step()
        self.physics_steps += steps
        q, dq, tau = ph.q.tolist(), ph.dq.tolist(), ph.tau.tolist()
        for d, qk, dqk, tk in zip(self._drive_list, q, dq, tau, strict=True):
            d.update_actual(qk, dqk, tk)
        self.steps += 1
        self._snapshot_q = q  # one reference swap: readers take the whole list
        for name, bus in self.buses.items():
            for _, d in self._on_bus[name]:
                if d.outbox:
                    self._send(bus, d.outbox)
                    d.outbox.clear()

    def _route(self, name: str) -> dict[int, tuple[str, DriveEmulator]]:
        version = sum(d.rx_version for _, d in self._on_bus[name])
        if self._route_versions.get(name) != version:
            table: dict[int, tuple[str, DriveEmulator]] = {}
            for _, d in self._on_bus[name]:
                for cob, kind in d.rx_cob_ids().items():
                    table[cob] = (kind, d)
            self._routes[name] = table
            self._route_versions[name] = version
        return self._routes[name]

    def _drain(self, name: str, bus: can.BusABC, now: float) -> None:
        drives = self._on_bus[name]
        batch = []
        for _ in range(4096):
            try:
                msg = bus.recv(timeout=0.0)
            except can.CanError:
                break
            if msg is None:
                break
            batch.append(msg)
        # a late iteration drains several cycles at once: only the last SYNC of the batch samples and answers
        # (DriveEmulator.handle_sync); the earlier ones latch their RPDOs in order
        last_sync = max((k for k, m in enumerate(batch) if m.arbitration_id == protocol.SYNC
                         and not (m.is_error_frame or m.is_remote_frame or m.is_extended_id)), default=-1)
        for k, msg in enumerate(batch):
            self.rx_frames += 1
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                self.unrouted_frames += 1
                continue
            cob, data = msg.arbitration_id, bytes(msg.data)
            if cob == protocol.NMT:
                for _, d in drives:
                    d.handle_nmt(data, now)
            elif cob == protocol.SYNC:
                self.coalesced_syncs += k != last_sync
                for _, d in drives:
                    stamp = None if self.lockstep or self._clock_offset_s else (msg.timestamp or None)
                    d.handle_sync(now, stamp, respond=k == last_sync)
            elif protocol.HEARTBEAT < cob <= protocol.HEARTBEAT + 127:
                for _, d in drives:
                    d.handle_heartbeat(cob - protocol.HEARTBEAT, data, now)
            else:
                hit = self._route(name).get(cob)
                if hit is None:
                    self.unrouted_frames += 1
                elif hit[0] == "sdo":
                    hit[1].handle_sdo(data, now)
                else:
                    hit[1].handle_rpdo(cob, data, now)

    def _send(self, bus: can.BusABC, frames: list[tuple[int, bytes]]) -> None:
        for cob, data in frames:
            try:
                bus.send(can.Message(arbitration_id=cob, is_extended_id=False, data=data), timeout=0.0)
                self.tx_frames += 1
            except can.CanError:
                self.tx_errors += 1
