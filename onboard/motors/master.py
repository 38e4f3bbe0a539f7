"""CiA 402 master over python-can: the lifecycle (bring-up, enable, disable, quick stop, fault reset, homing,
shutdown) of the drives, each step guarded by what the drives report. The parts, as ros2_canopen splits
master, driver and lifecycle: configuration is generated in ``configuration.py`` (from the EDS + joint
configuration, no bus) and run per drive by ``bringup.py``; the cyclic exchange is ``cyclic.py``; receive and
monitoring ``monitoring.py``; homing ``homing.py``; units ``units.py``; the drive and bus images ``images.py``.

Cycle (called by the control loop at ``cycle_hz``; CiA 301 7.2.5 SYNC, 7.2.2 PDO)::

    drain   every frame received since the last cycle (TPDOs sampled at the last SYNC, heartbeats, EMCY, SDO)
    monitor heartbeat consumer times, EMCY, statusword state, following error, missing TPDOs -> latch faults
    send    one RPDO per node (controlword + target), then SYNC (unless the kernel produces it); synchronous
            RPDO data takes effect at that SYNC, at which the drives also sample what they answer (TPDO)
    produce the master heartbeat every ``master_heartbeat_s`` (drives watch it through 0x1016 and quick-stop
            through 0x6007 = 3 when it stops, i.e. when the control loop stops calling cycle())

Stops (IEC 60204-1 categories). Every latched fault, and :meth:`DriveMaster.quick_stop`, sends the CiA 402
quick-stop command to every drive: with 0x605A = 2 each drive ramps down on its 0x6085 deceleration, then
closes its holding brake and ends SWITCH ON DISABLED (category 1). :meth:`DriveMaster.disable` sends shutdown:
with 0x605B = 1 the drive ramps (0x6084), closes the brake, then cuts the torque (category 2 then 0-safe hold).
Nothing is reset automatically: :meth:`fault_reset` (rising-edge fault reset) and :meth:`enable` (after a
commanded quick stop only) are the caller's decisions.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import can
import canopen
import numpy as np

from onboard.config import MODELS_DIR
from onboard.motors import cia301
from onboard.motors.bringup import DriveBringUp
from onboard.motors.bus_load import BusLoad, check_bus_load
from onboard.motors.cia301 import NmtCommand, NmtState
from onboard.motors.cia402 import Cia402State
from onboard.motors.config import MotorsConfig
from onboard.motors.cyclic import Targets, heartbeat, send_cycle, take_targets
from onboard.motors.errors import (
    BringUpError,
    DriveDidNotEnable,
    FaultDuringBringUp,
    NodeNotResponding,
    UnknownJoint,
)
from onboard.motors.faults import Fault, FaultReason, MotorWarning
from onboard.motors.feedback import Feedback, FrameCounters
from onboard.motors.homing import finish_homing, start_homing
from onboard.motors.images import BusImage, DriveImage
from onboard.motors.monitoring import Monitor
from onboard.motors.sdo_client import DriveSdo, SdoFailed
from onboard.motors.timing import PeriodicSync, check_txqueuelen, resolve_sync_source
from onboard.motors.units import DriveUnits
from onboard.motors.urdf_limits import DEFAULT_URDF, UrdfLimit, urdf_limits
from onboard.motors.virtual_bus import open_bus

FrameHook = Callable[[str, Literal["rx", "tx"], can.Message], None]

_S = Cia402State


class DriveMaster:
    """CiA 402 master for the configured drives; see the module docstring.

    ``buses``: already opened python-can buses by bus name (tests and the simulator pass ``virtual`` ones); any
    bus not given is opened from the configuration and closed again by :meth:`shutdown`. ``frame_hook`` is
    called for every frame received and sent (a copy for sent frames), e.g. for recording; its exceptions are
    counted in ``hook_errors`` and never reach the loop. ``clock`` is the monotonic time source in seconds.
    ``following_error_window_rad``: per-joint following-error windows (rad; m for grippers) that override
    ``motors.nodes.<joint>.following_error_window`` (e.g. from the safety margins); written to 0x6065 in drive
    units at bring-up. ``urdf_path``: the URDF whose limits the drives get as backstops (0x607D, 0x6072, 0x6080).
    """

    def __init__(
        self,
        config: MotorsConfig,
        buses: Mapping[str, can.BusABC] | None = None,
        frame_hook: FrameHook | None = None,
        clock: Callable[[], float] = time.monotonic,
        following_error_window_rad: Mapping[str, float] | None = None,
        urdf_path: str | Path | None = None,
    ) -> None:
        config.validate()
        self.config = config
        self.bus_loads: dict[str, BusLoad] = check_bus_load(config)
        self.joint_names: tuple[str, ...] = config.joint_names
        self._clock = clock
        self._hook = frame_hook
        self.hook_errors = 0
        fe = dict(following_error_window_rad or {})
        unknown = sorted(set(fe) - set(self.joint_names))
        if unknown:
            raise UnknownJoint(f"following_error_window_rad names unknown joint(s) {', '.join(unknown)}")
        self._fe_window = fe
        limits = urdf_limits(urdf_path or DEFAULT_URDF)
        missing = [j for j in self.joint_names if j not in limits]
        if missing:
            raise UnknownJoint(f"joint(s) {', '.join(missing)} not in the URDF {urdf_path or DEFAULT_URDF}")
        self._limits: dict[str, UrdfLimit] = limits
        given = dict(buses or {})
        self._buses: dict[str, BusImage] = {}
        for name, bc in config.buses.items():
            if name in given:
                bus, owned = given[name], False
            else:
                bus, owned = open_bus(bc.interface, bc.channel, bc.bitrate), True
            self._buses[name] = BusImage(name, bus, owned, bc.interface, bc.channel, bc.bitrate)
        self._nodes: list[DriveImage] = []
        for i, joint in enumerate(self.joint_names):
            nc = config.nodes[joint]
            dt = config.drive_types[nc.drive]
            eds = Path(dt.eds)
            od = canopen.objectdictionary.import_od(str(eds if eds.is_absolute() else MODELS_DIR / eds), nc.node_id)
            node = DriveImage(joint, i, nc, od, dt.brake_status_bit)
            b = self._buses[nc.bus]
            node.sdo = DriveSdo(nc.node_id, od, self._sender(b), config.sdo_timeout_s)
            self._nodes.append(node)
            b.nodes.append(node)
        for b in self._buses.values():
            if b.interface == "socketcan":
                check_txqueuelen(b.name, b.channel, len(b.nodes))
            b.sync_source = resolve_sync_source(config.sync_source, b.interface)
        self._by_joint = {n.joint: n for n in self._nodes}
        n = len(self._nodes)
        self._pos = np.zeros(n)
        self._vel = np.zeros(n)
        self._eff = np.zeros(n)
        self._sw = np.zeros(n, dtype=np.uint16)
        self._fresh = np.zeros(n, dtype=bool)
        self._brakes = np.ones(n, dtype=bool)
        self._cmd_pos = np.full(n, np.nan)
        self._cmd_vel = np.full(n, np.nan)
        self._csv_mask = np.array([not nd.csp for nd in self._nodes], dtype=bool)
        self._faults: list[Fault] = []
        self._fault_keys: set[tuple[FaultReason, str | None]] = set()
        self._warnings: list[MotorWarning] = []
        self._armed = False
        self._want_enabled = False
        self._hb_msg = can.Message(
            arbitration_id=cia301.HEARTBEAT_BASE + config.master_node_id,
            is_extended_id=False,
            data=bytearray([NmtState.OPERATIONAL]),
        )
        self._last_hb_sent_s: float | None = None
        self._cycle = 0
        self._last_feedback: Feedback | None = None
        self._closed = False
        self.bringup_report: dict[str, Any] = {}
        self.bringup_phases_s: dict[str, float] = {}   # seconds per bring-up phase (last bring-up)
        self._enable_timeout_s: float | None = None     # during bring-up: its phase timeout (else the config's)
        self._monitor = Monitor(self)

    # ------------------------------------------------------------------ public API

    @property
    def counters(self) -> dict[str, FrameCounters]:
        return {name: b.counters for name, b in self._buses.items()}

    @property
    def faults(self) -> tuple[Fault, ...]:
        return tuple(self._faults)

    @property
    def warnings(self) -> tuple[MotorWarning, ...]:
        return tuple(self._warnings)

    def units(self, joint: str) -> DriveUnits | None:
        return self._by_joint[joint].units

    def bring_up(self, timeout_s: float | None = None, reset_faults: bool = False,
                 allow_unreferenced: bool = False) -> Feedback:
        """NMT reset communication, configuration of every drive (identity first; every write read back),
        referencing check, NMT start, SYNC, CiA 402 walk to OPERATION ENABLED. Drives are configured
        concurrently (a worker thread per drive while this thread drains the buses). Raises a
        :class:`~onboard.motors.errors.BringUpError` subclass naming bus, node, joint (and object and values
        for a mismatch). ``reset_faults`` sends a fault-reset edge to drives found in FAULT (an operator
        decision). ``allow_unreferenced``: when the only latched faults are NOT_REFERENCED, return the feedback
        with every drive held disabled (``Feedback.enabled`` False, ``referenced`` naming the joints) instead
        of raising, so the operator can see them and ask for homing (``home()``). ``bringup_report`` holds
        what was checked and set per drive afterwards. ``timeout_s`` (default ``bring_up_timeout_s``) is given to
        each of the three phases (boot-up, configuration, enabling) in turn, so a slow configuration of many
        drives does not eat the enabling's time; ``bringup_phases_s`` holds how long each took."""
        timeout_s = self.config.bring_up_timeout_s if timeout_s is None else timeout_s
        t_phase = self._clock()
        deadline = t_phase + timeout_s
        self.bringup_phases_s = {}
        self._stop_periodic_sync()
        self._armed = False
        self._want_enabled = False
        self._faults.clear()
        self._fault_keys.clear()
        self._cmd_pos[:] = np.nan
        self._cmd_vel[:] = np.nan
        # 1. NMT reset communication; wait for every boot-up (CiA 301 7.2.8.3.1, 7.2.8.3.2.3)
        for node in self._nodes:
            node.booted = False
            node.nmt = NmtState.UNKNOWN
            node.state = _S.UNKNOWN
            node.last_heartbeat_s = None
            self._send_nmt(node, NmtCommand.RESET_COMMUNICATION)
        while not all(n.booted for n in self._nodes):
            self._poll()
            missing = [n for n in self._nodes if not n.booted]
            if missing and self._clock() > deadline:
                n = missing[0]
                raise NodeNotResponding(
                    f"{n.name} did not answer the NMT reset within {timeout_s:.2f} s "
                    f"({len(missing)} of {len(self._nodes)} nodes silent); check power, wiring, bitrate "
                    "and node id",
                    n.joint,
                    n.bus,
                    n.node_id,
                )
        now = self._clock()
        self.bringup_phases_s["boot-up"], t_phase = now - t_phase, now
        # 2. configuration, every drive in its own worker; this thread drains the buses
        self._configure(self._nodes, now + timeout_s)
        self.bringup_report = self._make_report()
        now = self._clock()
        self.bringup_phases_s["configuration"], t_phase = now - t_phase, now
        deadline = now + timeout_s
        # 3. NMT start -> OPERATIONAL, SYNC, then 4. CiA 402 state machine through RPDO controlwords
        for node in self._nodes:
            self._send_nmt(node, NmtCommand.START)
        now = self._clock()
        for node in self._nodes:
            node.recovering_since_s = now
            node.missed_cycles = 0
            node.last_heartbeat_s = now if node.last_heartbeat_s is None else node.last_heartbeat_s
            node.reset_edge = False
            node.needs_start = False
            node.start_when_configured = False
        self._armed = True
        self._start_periodic_sync()
        self._want_enabled = True
        for node in self._nodes:
            if node.report is not None and node.report.referenced is False and node.cfg.referencing != "none":
                self._latch(
                    FaultReason.NOT_REFERENCED,
                    node,
                    "position not referenced (0x2010 = 0); run homing before enabling"
                    if node.cfg.referencing == "homing"
                    else "absolute encoder reports no valid position (0x2010 = 0); check the encoder and its "
                    "battery, then reference the joint",
                    now,
                )
        period = self.config.cycle_period_s
        next_t = self._clock()
        reset_sent: set[str] = set()
        fresh_cycles = np.zeros(len(self._nodes), dtype=int)   # cycles with actual values, per drive
        # the monitor's ENABLE_TIMEOUT waits twice as long as this phase, so the phase's own error below
        # (DriveDidNotEnable, naming the state) is what a drive that never enables gets
        self._enable_timeout_s = 2 * timeout_s
        try:
            while True:
                if reset_faults:
                    for node in self._nodes:
                        if node.state is _S.FAULT and node.joint not in reset_sent:
                            node.reset_edge = True
                            reset_sent.add(node.joint)
                fb = self.cycle()
                fresh_cycles += fb.fresh.astype(bool)
                if self._faults and allow_unreferenced and all(
                        f.reason is FaultReason.NOT_REFERENCED for f in self._faults):
                    # held, not raised: once every drive has sent its actual values twice since NMT start,
                    # on a cycle where each one's are fresh (the caller seeds from this feedback's positions)
                    if np.all(fresh_cycles >= 2) and np.all(fb.fresh):
                        self.bringup_phases_s["enabling"] = self._clock() - t_phase
                        return fb
                elif self._faults:
                    f = self._faults[0]
                    n = self._by_joint.get(f.joint or "") or self._nodes[0]
                    raise FaultDuringBringUp(
                        f"bring-up stopped by a fault: {f}; check the named drive, then call bring_up() again",
                        n.joint,
                        n.bus,
                        n.node_id,
                    )
                if fb.enabled:
                    self.bringup_phases_s["enabling"] = self._clock() - t_phase
                    return fb
                if self._clock() > deadline:
                    stuck = [n for n in self._nodes if n.state is not _S.OPERATION_ENABLED]
                    n = stuck[0]
                    emcy = f"; last {n.last_emcy.description}" if n.last_emcy else ""
                    hint = (
                        "call fault_reset() or bring_up(reset_faults=True) after clearing the cause"
                        if n.state is _S.FAULT
                        else "check the drive's enable inputs (STO) and its fault log"
                    )
                    others = ", ".join(f"{m.joint}={m.state.value}" for m in stuck)
                    raise DriveDidNotEnable(
                        f"{n.name} stuck in {n.state.value} after {timeout_s:.2f} s{emcy}; {hint} "
                        f"(not enabled: {others})",
                        n.joint,
                        n.bus,
                        n.node_id,
                        n.state.value,
                    )
                next_t = self._next_cycle(next_t, period)
                self._sleep_until(next_t)
        finally:
            self._enable_timeout_s = None

    def cycle(self, position_targets: Targets = None, velocity_targets: Targets = None) -> Feedback:
        """One synchronous cycle (module docstring). Non-blocking.

        ``position_targets`` (rad / m) are used for CSP joints, ``velocity_targets`` (rad/s) for CSV joints;
        each a mapping joint -> value (missing joints keep their previous target) or a full-length array in
        ``joint_names`` order (entries of the other mode are ignored). Non-finite values are rejected and
        counted (the previous target stays). Targets only reach drives that are OPERATION ENABLED with nothing
        latched; otherwise the drive holds its actual position (CSP) or zero velocity (CSV).
        """
        now = self._clock()
        for b in self._buses.values():
            self._monitor.drain(b, now)
        finish_homing(self, now)
        if self._armed:
            self._monitor.check(now)
        self._take_targets(self._cmd_pos, position_targets, csv=False)
        self._take_targets(self._cmd_vel, velocity_targets, csv=True)
        self._send_cycle(now)
        self._heartbeat(now)
        self._cycle += 1
        self._last_feedback = self._make_feedback(now)
        return self._last_feedback

    def feedback(self) -> Feedback:
        """The feedback of the last cycle (before any cycle: zeros and UNKNOWN states)."""
        return self._last_feedback or self._make_feedback(self._clock())

    def quick_stop(self, detail: str = "commanded by the service") -> None:
        """E-stop, stop category 1: latch QUICK_STOP_COMMANDED; from the next cycle every drive gets the CiA 402
        quick-stop controlword, ramps down on its 0x6085 deceleration and ends SWITCH ON DISABLED with the
        holding brake applied (0x605A = 2). :meth:`enable` (no other fault latched) or :meth:`fault_reset`
        resumes."""
        self._latch(FaultReason.QUICK_STOP_COMMANDED, None, detail, self._clock())

    def fault_reset(self) -> None:
        """Clear the latched faults (an operator command; never called automatically), send the CiA 402 fault-
        reset edge to drives in FAULT, start drives that rebooted and have been reconfigured, and walk every
        drive back to OPERATION ENABLED. Commanded targets are forgotten: drives hold their actual position
        until the caller sends new targets. A drive that does not re-enable within ``bring_up_timeout_s``
        latches ENABLE_TIMEOUT; a rebooted drive whose reconfiguration failed latches
        RECONFIGURATION_FAILED again."""
        now = self._clock()
        self._faults.clear()
        self._fault_keys.clear()
        self._cmd_pos[:] = np.nan
        self._cmd_vel[:] = np.nan
        self._want_enabled = True
        for node in self._nodes:
            node.reset_edge = node.state in (_S.FAULT, _S.FAULT_REACTION_ACTIVE)
            node.recovering_since_s = now
            node.missed_cycles = 0
            if node.needs_start:
                # started now if its reconfiguration is done, else as soon as it is (the monitor's cycle)
                node.start_when_configured = True
                self.start_if_reconfigured(node, now)

    def start_if_reconfigured(self, node: DriveImage, now: float) -> None:
        """A rebooted drive the operator has reset (``start_when_configured``): NMT start once its
        reconfiguration worker has finished, or RECONFIGURATION_FAILED with the worker's error."""
        if not (node.needs_start and node.start_when_configured) or node.reconfig is None \
                or node.reconfig.is_alive():
            return
        node.start_when_configured = False
        if node.reconfig_error is None:
            node.last_heartbeat_s = now   # its configured producer runs from here (monitoring.py)
            node.recovering_since_s = now  # its enable timeout runs from its start, not from the reset
            self._send_nmt(node, NmtCommand.START)
            node.needs_start = False
            node.reconfig = None
        else:
            self._latch(
                FaultReason.RECONFIGURATION_FAILED,
                node,
                f"{node.reconfig_error}; power-cycle the drive or call bring_up() again",
                now,
            )

    def home(self, joints: Sequence[str] | None = None, timeout_s: float = 10.0) -> bool:
        """Operator request: homing on the unreferenced ``referencing = "homing"`` joints (``homing.py``)."""
        return start_homing(self, joints, timeout_s)

    def disable(self) -> None:
        """Power stages off (controlword shutdown, CiA 402 transition 8 -> READY TO SWITCH ON) from the next
        cycle; not a fault. With 0x605B = 1 each drive ramps down on 0x6084, closes its brake, then cuts the
        torque. :meth:`enable` walks them back."""
        self._want_enabled = False

    def enable(self) -> bool:
        """Re-enable after :meth:`disable` or after a commanded quick stop (e-stop reset): clears a latched
        QUICK_STOP_COMMANDED and walks every drive from SWITCH ON DISABLED / READY TO SWITCH ON back to
        OPERATION ENABLED; targets are forgotten (drives hold where they are). Returns False and changes
        nothing while any other fault is latched: that needs :meth:`fault_reset`."""
        if any(f.reason is not FaultReason.QUICK_STOP_COMMANDED for f in self._faults):
            return False
        now = self._clock()
        self._faults.clear()
        self._fault_keys.clear()
        self._cmd_pos[:] = np.nan
        self._cmd_vel[:] = np.nan
        self._want_enabled = True
        for node in self._nodes:
            node.recovering_since_s = now
        return True

    def shutdown(self, timeout_s: float = 0.5) -> None:
        """Disable the drives (ramp, brake, a few cycles up to ``timeout_s``), clear each drive's heartbeat
        consumer 0x1016 (so the drives do not time out into a fault once we are gone and the next start can
        resume without a power cycle), put every node PRE-OPERATIONAL, stop the master heartbeat and SYNC, and
        close the buses this master opened. Idempotent."""
        if self._closed:
            return
        try:
            if self._armed:
                self._want_enabled = False
                deadline = self._clock() + timeout_s
                next_t = self._clock()
                while self._clock() < deadline:
                    self.cycle()
                    if all(
                        n.state not in (_S.OPERATION_ENABLED, _S.QUICK_STOP_ACTIVE) and n.statusword & n.brake_mask
                        or n.state is _S.UNKNOWN
                        for n in self._nodes
                    ):
                        break
                    next_t = self._next_cycle(next_t, self.config.cycle_period_s)
                    self._sleep_until(next_t)
            self._stop_periodic_sync()
            if self.config.clear_consumer_on_shutdown:
                self._clear_consumers(self._clock() + timeout_s)
            for node in self._nodes:
                self._send_nmt(node, NmtCommand.ENTER_PRE_OPERATIONAL)
        finally:
            self._armed = False
            self._closed = True
            for b in self._buses.values():
                if b.owned:
                    b.bus.shutdown()

    # ------------------------------------------------------------------ configuration

    def _configure(self, nodes: list[DriveImage], deadline: float) -> None:
        errors: dict[str, BaseException] = {}

        def work(node: DriveImage) -> None:
            try:
                self._configure_one(node)
            except BaseException as e:  # noqa: BLE001 - reported by the caller, by node order
                errors[node.joint] = e

        threads = [threading.Thread(target=work, args=(n,), name=f"bringup-{n.joint}", daemon=True) for n in nodes]
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            self._poll()
            if self._clock() > deadline + 2 * self.config.sdo_timeout_s:
                break
        for n in nodes:
            if n.joint in errors:
                raise errors[n.joint]
        stuck = [n for n, t in zip(nodes, threads, strict=True) if t.is_alive()]
        if stuck:
            n = stuck[0]
            raise BringUpError(
                f"{n.name}: configuration did not finish within the bring-up timeout "
                f"({len(stuck)} drive(s) still busy); raise motors.bring_up_timeout_s or check the bus load",
                n.joint,
                n.bus,
                n.node_id,
            )

    def _configure_one(self, node: DriveImage) -> None:
        assert node.sdo is not None
        job = DriveBringUp(
            node.joint,
            node.bus,
            node.cfg,
            self.config,
            node.od,
            node.sdo,
            self._limits[node.joint],
            self._fe_window.get(node.joint),
        )
        node.report = job.run()
        node.units = node.report.units

    def reconfigure_in_background(self, node: DriveImage) -> None:
        """A rebooted drive: configure it again in a worker (responses arrive through the cycle's drain); it
        is started (NMT) and re-enabled only by :meth:`fault_reset`."""
        if node.reconfig is not None and node.reconfig.is_alive():
            return
        node.needs_start = True
        node.start_when_configured = False
        node.reconfig_error = None

        def work() -> None:
            try:
                self._configure_one(node)
            except BaseException as e:  # noqa: BLE001 - latched on the next fault_reset
                node.reconfig_error = e

        node.reconfig = threading.Thread(target=work, name=f"reconfig-{node.joint}", daemon=True)
        node.reconfig.start()

    def _clear_consumers(self, deadline: float) -> None:
        def work(node: DriveImage) -> None:
            try:
                assert node.sdo is not None
                node.sdo.write(0x1016, 1, 0)
            except SdoFailed:
                pass  # a drive that does not answer is gone anyway

        threads = [threading.Thread(target=work, args=(n,), daemon=True) for n in self._nodes if n.booted]
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads) and self._clock() < deadline:
            self._poll()

    def _make_report(self) -> dict[str, Any]:
        return {
            "cycle_period_s": self.config.cycle_period_s,
            "sync_source": {b.name: b.sync_source for b in self._buses.values()},
            "drives": {n.joint: n.report.as_dict() for n in self._nodes if n.report is not None},
        }

    # ------------------------------------------------------------------ SYNC

    def _start_periodic_sync(self) -> None:
        for b in self._buses.values():
            if b.sync_source == "kernel" and b.nodes and b.periodic is None:
                b.periodic = PeriodicSync(b.bus, self.config.cycle_period_s)

    def _stop_periodic_sync(self) -> None:
        for b in self._buses.values():
            if b.periodic is not None:
                b.periodic.stop()
                b.periodic = None

    # ------------------------------------------------------------------ faults

    def _latch(
        self, reason: FaultReason, node: DriveImage | None, detail: str, now: float, bus: str | None = None
    ) -> None:
        key = (reason, node.joint if node else bus)
        if key in self._fault_keys:
            return
        self._fault_keys.add(key)
        self._faults.append(
            Fault(
                reason,
                node.joint if node else None,
                node.bus if node else bus,
                node.node_id if node else None,
                detail,
                now,
            )
        )

    def _warn(self, node: DriveImage | None, detail: str, now: float, bus: str | None = None) -> None:
        self._warnings.append(
            MotorWarning(
                node.joint if node else None,
                node.bus if node else bus,
                node.node_id if node else None,
                detail,
                now,
            )
        )
        del self._warnings[:-32]

    # ------------------------------------------------------------------ transmit

    def _take_targets(self, dest: np.ndarray, targets: Targets, csv: bool) -> None:
        take_targets(self, dest, targets, csv)

    def _send_cycle(self, now: float) -> None:
        send_cycle(self, now)

    def _heartbeat(self, now: float) -> None:
        heartbeat(self, now)

    def _sender(self, b: BusImage) -> Callable[[int, bytes], None]:
        def send(cob_id: int, data: bytes) -> None:
            self._send(b, can.Message(arbitration_id=cob_id, is_extended_id=False, data=data))

        return send

    def _send(self, b: BusImage, msg: can.Message) -> None:
        try:
            with b.send_lock:
                b.bus.send(msg, timeout=0.0)
        except can.CanError:
            b.counters.tx_errors += 1
            b.tx_failed_now = True
            return
        b.counters.tx_frames += 1
        b.counters.tx_bytes += len(msg.data)
        if self._hook is not None:
            self._call_hook(
                b.name,
                "tx",
                can.Message(
                    timestamp=time.time(),
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=False,
                    data=bytes(msg.data),
                    is_rx=False,
                ),
            )

    def _send_nmt(self, node: DriveImage, command: NmtCommand) -> None:
        self._send(
            self._buses[node.bus],
            can.Message(
                arbitration_id=cia301.NMT_COB_ID, is_extended_id=False, data=bytes([command, node.node_id])
            ),
        )

    def _call_hook(self, bus: str, direction: Literal["rx", "tx"], msg: can.Message) -> None:
        try:
            self._hook(bus, direction, msg)  # type: ignore[misc]
        except Exception:  # noqa: BLE001 - a recorder's failure must never stop the motors
            self.hook_errors += 1

    def _poll(self) -> None:
        """Bring-up and shutdown: drain every bus, produce the heartbeat, sleep a little if nothing arrived."""
        now = self._clock()
        before = sum(b.counters.rx_frames for b in self._buses.values())
        for b in self._buses.values():
            self._monitor.drain(b, now)
        self._heartbeat(now)
        if sum(b.counters.rx_frames for b in self._buses.values()) == before:
            time.sleep(0.0003)

    def _next_cycle(self, next_t: float, period: float) -> float:
        """The next bring-up or shutdown cycle's start: one period on, or now if that is already past. After a
        stall the missed cycles are dropped, not run back to back: each cycle without a TPDO counts towards
        PDO_TIMEOUT, and a burst of cycles that the drives cannot answer in between would count time that did
        not pass (the service's loop drops them too)."""
        return max(next_t + period, self._clock())

    def _sleep_until(self, t: float) -> None:
        dt = t - self._clock()
        if dt > 0:
            time.sleep(dt)

    # ------------------------------------------------------------------ feedback

    def _make_feedback(self, now: float) -> Feedback:
        faults = tuple(self._faults)   # read once: enabled and the list reported agree
        enabled = (
            self._armed
            and self._want_enabled
            and not faults
            and all(n.state is _S.OPERATION_ENABLED and n.recovering_since_s is None for n in self._nodes)
        )
        return Feedback(
            t_s=now,
            cycle=self._cycle,
            joint_names=self.joint_names,
            positions=self._pos.copy(),
            velocities=self._vel.copy(),
            effort_fraction=self._eff.copy(),
            statuswords=self._sw.copy(),
            fresh=self._fresh.copy(),
            states=tuple(n.state for n in self._nodes),
            nmt_states=tuple(n.nmt for n in self._nodes),
            enabled=enabled,
            faults=faults,
            brakes=self._brakes.copy(),
            warnings=tuple(self._warnings),
            quick_stop_commanded=any(f.reason is FaultReason.QUICK_STOP_COMMANDED for f in faults),
            referenced=tuple(n.referenced for n in self._nodes),
        )
