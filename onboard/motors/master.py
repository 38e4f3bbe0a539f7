"""CiA 402 master over python-can: bring-up, the synchronous cycle, monitoring, faults.

Cycle (called by the control loop at ``cycle_hz``; CiA 301 7.2.5 SYNC, 7.2.2 PDO)::

    drain   every frame received since the last cycle (TPDOs sampled at the last SYNC, heartbeats, EMCY)
    monitor heartbeat consumer times, EMCY, statusword state, following error, missing TPDOs -> latch faults
    send    one RPDO per node (controlword + target), then SYNC; synchronous RPDO data takes effect at this
            SYNC, at which the drives also sample the actual values they answer with (TPDO)
    produce the master heartbeat every ``master_heartbeat_s`` (drives watch it through 0x1016 and quick-stop
            through 0x6007 = 3 when it stops, i.e. when the control loop stops calling cycle())

Receive is a non-blocking drain, ``bus.recv(timeout=0)`` until empty, in the caller's thread, rather than a
``can.Notifier``: the loop is the only reader and writer of drive state, so there are no locks, no per-frame
thread hand-off and no GIL contention with a receive thread, and the work per cycle is bounded by the frames
that actually arrived. The frames wait in the interface's own queue in between (the kernel socket buffer for
SocketCAN, the channel queue for ``virtual``), which at 200 Hz holds one cycle of traffic (~25 frames per
bus).

Faults are latched (:class:`Fault`, with node, joint and reason); on the first one every drive gets the
quick-stop command and keeps getting it until :meth:`DriveMaster.fault_reset` is called. Nothing is reset
automatically.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Literal

import can
import numpy as np

from onboard.motors import cia301, pdo, sdo
from onboard.motors import emcy as emcy_codec
from onboard.motors.bus_load import BusLoad, check_bus_load
from onboard.motors.cia301 import NmtCommand, NmtState
from onboard.motors.cia402 import (
    CMD_DISABLE_VOLTAGE,
    CMD_FAULT_RESET,
    CMD_QUICK_STOP,
    CMD_SHUTDOWN,
    Cia402State,
    controlword_toward_enabled,
    state_from_statusword,
)
from onboard.motors.config import MotorsConfig, NodeConfig
from onboard.motors.errors import (
    ConfigurationMismatch,
    DriveDidNotEnable,
    FaultDuringBringUp,
    NodeNotResponding,
    SdoAborted,
    SdoTimeout,
    UnknownJoint,
)
from onboard.motors.faults import Fault, FaultReason
from onboard.motors.feedback import Feedback, FrameCounters

FrameHook = Callable[[str, Literal["rx", "tx"], can.Message], None]
Targets = Mapping[str, float] | Sequence[float] | np.ndarray | None

_TPDO, _HEARTBEAT, _EMCY, _SDO = range(4)
_MAX_DRAIN_FRAMES = 4096  # per bus and cycle: a flooding bus cannot keep the loop in the drain
_TX_FAIL_CYCLES = 3  # consecutive cycles with failed sends before BUS_TX_FAILED
_S = Cia402State


class _Node:
    """Master-side image of one drive."""

    def __init__(self, joint: str, index: int, bus: str, cfg: NodeConfig) -> None:
        self.joint, self.index, self.bus, self.cfg = joint, index, bus, cfg
        self.node_id = cfg.node_id
        self.layout = pdo.LAYOUTS[cfg.mode]
        self.csp = cfg.mode == "csp"
        self.counts = cfg.counts_per_unit
        self.rpdo = can.Message(
            arbitration_id=cia301.RPDO_BASE[0] + cfg.node_id,
            is_extended_id=False,
            data=bytearray(self.layout.rpdo_struct.size),
        )
        self.state = _S.UNKNOWN
        self.statusword = 0
        self.nmt = NmtState.UNKNOWN
        self.last_heartbeat_s: float | None = None
        self.tpdo_count = 0  # TPDOs since the last SYNC was sent
        self.missed_cycles = 0
        self.value_counts = 0  # position (csp) or velocity (csv) actual, counts or counts/s
        self.torque_permille = 0
        self.sample_sync_s: float | None = None
        self.hold_counts = 0  # target while not commanded: the actual position
        self.target_counts = 0  # sent with the last SYNC
        self.prev_target_counts = 0  # sent with the SYNC before (what the last sample should match)
        self.fe_since_s: float | None = None
        self.reset_edge = False
        self.recovering_since_s: float | None = None
        self.last_emcy: emcy_codec.Emcy | None = None
        self.booted = False
        self.sdo_reply: sdo.SdoFrame | None = None
        self.sdo_waiting = False

    @property
    def name(self) -> str:
        return f"CAN node {self.node_id} ({self.joint}) on bus {self.bus}"


class _Bus:
    def __init__(self, name: str, bus: can.BusABC, owned: bool) -> None:
        self.name, self.bus, self.owned = name, bus, owned
        self.nodes: list[_Node] = []
        self.dispatch: dict[int, tuple[int, _Node]] = {}
        self.sync = can.Message(arbitration_id=cia301.SYNC_COB_ID, is_extended_id=False, data=b"")
        self.counters = FrameCounters()
        self.last_sync_s: float | None = None
        self.tx_failed_cycles = 0
        self.tx_failed_now = False


class DriveMaster:
    """CiA 402 master for the configured drives; see the module docstring for the cycle.

    ``buses``: already opened python-can buses by bus name (tests and the simulator pass ``virtual`` ones);
    any
    bus not given is opened from the configuration and closed again by :meth:`shutdown`. ``frame_hook`` is
    called
    for every frame received and sent (a copy for sent frames), e.g. for recording; its exceptions are
    counted in
    ``hook_errors`` and never reach the loop. ``clock`` is the monotonic time source in seconds.
    """

    def __init__(
        self,
        config: MotorsConfig,
        buses: Mapping[str, can.BusABC] | None = None,
        frame_hook: FrameHook | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        config.validate()
        self.config = config
        self.bus_loads: dict[str, BusLoad] = check_bus_load(config)
        self.joint_names: tuple[str, ...] = config.joint_names
        self._clock = clock
        self._hook = frame_hook
        self.hook_errors = 0
        given = dict(buses or {})
        self._buses: dict[str, _Bus] = {}
        for name, bc in config.buses.items():
            if name in given:
                self._buses[name] = _Bus(name, given[name], owned=False)
            else:
                self._buses[name] = _Bus(
                    name, can.Bus(interface=bc.interface, channel=bc.channel, bitrate=bc.bitrate), owned=True
                )
        self._nodes: list[_Node] = []
        for i, joint in enumerate(self.joint_names):
            nc = config.nodes[joint]
            node = _Node(joint, i, nc.bus, nc)
            self._nodes.append(node)
            b = self._buses[nc.bus]
            b.nodes.append(node)
            b.dispatch[cia301.TPDO_BASE[0] + node.node_id] = (_TPDO, node)
            b.dispatch[cia301.HEARTBEAT_BASE + node.node_id] = (_HEARTBEAT, node)
            b.dispatch[cia301.EMCY_BASE + node.node_id] = (_EMCY, node)
            b.dispatch[cia301.SDO_TX_BASE + node.node_id] = (_SDO, node)
        self._by_joint = {n.joint: n for n in self._nodes}
        n = len(self._nodes)
        self._pos = np.zeros(n)
        self._vel = np.zeros(n)
        self._eff = np.zeros(n)
        self._sw = np.zeros(n, dtype=np.uint16)
        self._fresh = np.zeros(n, dtype=bool)
        self._cmd_pos = np.full(n, np.nan)
        self._cmd_vel = np.full(n, np.nan)
        self._csv_mask = np.array([not nd.csp for nd in self._nodes], dtype=bool)
        self._faults: list[Fault] = []
        self._fault_keys: set[tuple[FaultReason, str | None]] = set()
        self._armed = False  # monitoring active (after NMT start in bring-up)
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

    # ------------------------------------------------------------------ public API

    @property
    def counters(self) -> dict[str, FrameCounters]:
        return {name: b.counters for name, b in self._buses.items()}

    @property
    def faults(self) -> tuple[Fault, ...]:
        return tuple(self._faults)

    def bring_up(self, timeout_s: float | None = None, reset_faults: bool = False) -> Feedback:
        """NMT reset communication, SDO configuration, NMT start, CiA 402 walk to OPERATION ENABLED.

        SDO configuration per node (CiA 301 7.2.2 PDO mapping procedure, CiA 402-2 6.3): producer heartbeat
        0x1017, consumer heartbeat 0x1016:1 watching the master, 0x6007 = 3 (quick stop on heartbeat loss),
        0x6060 mode (read back through 0x6061), RPDO1/TPDO1 disabled, mapped, set synchronous and enabled,
        PDOs
        2..4 disabled. Nodes are configured concurrently (one SDO outstanding per node). Raises a
        :class:`~onboard.motors.errors.BringUpError` subclass naming the node and joint that did not come up.
        ``reset_faults`` sends a fault-reset edge to drives found in FAULT (an explicit operator decision).
        """
        timeout_s = self.config.bring_up_timeout_s if timeout_s is None else timeout_s
        deadline = self._clock() + timeout_s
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
            self._send_nmt(node, NmtCommand.RESET_COMMUNICATION)
        while not all(n.booted for n in self._nodes):
            self._poll(deadline)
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
        # 2. SDO configuration
        self._configure_all(deadline, timeout_s)
        # 3. NMT start -> OPERATIONAL, then 4. CiA 402 state machine through RPDO controlwords
        for node in self._nodes:
            self._send_nmt(node, NmtCommand.START)
        now = self._clock()
        for node in self._nodes:
            node.recovering_since_s = now
            node.missed_cycles = 0
            node.last_heartbeat_s = now if node.last_heartbeat_s is None else node.last_heartbeat_s
            node.reset_edge = False
        self._armed = True
        self._want_enabled = True
        period = self.config.cycle_period_s
        next_t = self._clock()
        reset_sent: set[str] = set()
        while True:
            if reset_faults:
                for node in self._nodes:
                    if node.state is _S.FAULT and node.joint not in reset_sent:
                        node.reset_edge = True
                        reset_sent.add(node.joint)
            fb = self.cycle()
            if self._faults:
                f = self._faults[0]
                n = self._by_joint.get(f.joint or "") or self._nodes[0]
                raise FaultDuringBringUp(
                    f"bring-up stopped by a fault: {f}; check the named drive, then call bring_up() again",
                    n.joint,
                    n.bus,
                    n.node_id,
                )
            if fb.enabled:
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
            next_t += period
            self._sleep_until(next_t)

    def cycle(self, position_targets: Targets = None, velocity_targets: Targets = None) -> Feedback:
        """One synchronous cycle (module docstring). Non-blocking.

        ``position_targets`` (rad / m) are used for CSP joints, ``velocity_targets`` (rad/s) for CSV joints;
        each a mapping joint -> value (missing joints keep their previous target) or a full-length array in
        ``joint_names`` order (entries of the other mode are ignored). Non-finite values are rejected and
        counted
        (the previous target stays). Targets only reach drives that are OPERATION ENABLED with nothing
        latched;
        otherwise the drive holds its actual position (CSP) or zero velocity (CSV).
        """
        now = self._clock()
        for b in self._buses.values():
            self._drain(b, now)
        if self._armed:
            self._monitor(now)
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
        """Latch a QUICK_STOP_COMMANDED fault: every drive gets the quick-stop command from the next cycle."""
        self._latch(FaultReason.QUICK_STOP_COMMANDED, None, detail, self._clock())

    def fault_reset(self) -> None:
        """Clear the latched faults (an operator command; never called automatically), send the CiA 402 fault-
        reset edge to drives in FAULT, and walk every drive back to OPERATION ENABLED. Commanded targets are
        forgotten: drives hold their actual position until the caller sends new targets. A drive that does not
        re-enable within ``bring_up_timeout_s`` latches ENABLE_TIMEOUT."""
        now = self._clock()
        self._faults.clear()
        self._fault_keys.clear()
        self._cmd_pos[:] = np.nan
        self._cmd_vel[:] = np.nan
        self._want_enabled = True
        for node in self._nodes:
            node.reset_edge = node.state in (_S.FAULT, _S.FAULT_REACTION_ACTIVE)
            node.recovering_since_s = now
            node.fe_since_s = None
            node.missed_cycles = 0

    def disable(self) -> None:
        """Power stages off (controlword shutdown, CiA 402 transition 8 -> READY TO SWITCH ON) from the next
        cycle; not a fault. :meth:`enable` walks them back."""
        self._want_enabled = False

    def enable(self) -> None:
        now = self._clock()
        self._cmd_pos[:] = np.nan
        self._cmd_vel[:] = np.nan
        self._want_enabled = True
        for node in self._nodes:
            node.recovering_since_s = now

    def shutdown(self, timeout_s: float = 0.2) -> None:
        """Disable the drives (a few cycles, up to ``timeout_s``), put every node PRE-OPERATIONAL (PDOs stop),
        stop the master heartbeat and close the buses this master opened. Idempotent."""
        if self._closed:
            return
        try:
            if self._armed:
                self._want_enabled = False
                deadline = self._clock() + timeout_s
                next_t = self._clock()
                while self._clock() < deadline:
                    self.cycle()
                    if all(n.state not in (_S.OPERATION_ENABLED, _S.QUICK_STOP_ACTIVE) for n in self._nodes):
                        break
                    next_t += self.config.cycle_period_s
                    self._sleep_until(next_t)
            for node in self._nodes:
                self._send_nmt(node, NmtCommand.ENTER_PRE_OPERATIONAL)
        finally:
            self._armed = False
            self._closed = True
            for b in self._buses.values():
                if b.owned:
                    b.bus.shutdown()

    # ------------------------------------------------------------------ receive

    def _drain(self, b: _Bus, now: float) -> None:
        bus, c = b.bus, b.counters
        for _ in range(_MAX_DRAIN_FRAMES):
            try:
                msg = bus.recv(timeout=0.0)
            except can.CanError:
                c.error_frames += 1
                return
            if msg is None:
                return
            c.rx_frames += 1
            c.rx_bytes += len(msg.data)
            if self._hook is not None:
                self._call_hook(b.name, "rx", msg)
            if msg.is_error_frame:
                c.error_frames += 1
                continue
            if msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                c.malformed += 1
                continue
            entry = b.dispatch.get(msg.arbitration_id)
            if entry is None:
                c.unknown += 1
                continue
            kind, node = entry
            data = msg.data
            if kind == _TPDO:
                if len(data) != node.layout.tpdo_struct.size:
                    c.malformed += 1
                    continue
                node.tpdo_count += 1
                if node.tpdo_count > 1:
                    c.out_of_order += 1
                sw, value, torque = node.layout.tpdo_struct.unpack(data)
                node.nmt = NmtState.OPERATIONAL  # PDOs flow only in OPERATIONAL (CiA 301 7.3.2.2)
                node.statusword, node.value_counts, node.torque_permille = sw, value, torque
            elif kind == _HEARTBEAT:
                if len(data) != 1 or (data[0] & 0x7F) not in cia301.HEARTBEAT_STATES:
                    c.malformed += 1
                    continue
                state = NmtState(data[0] & 0x7F)  # bit 7 is the (unused here) toggle bit
                if state is NmtState.BOOT_UP:
                    if self._armed and node.nmt is NmtState.OPERATIONAL:
                        self._latch(
                            FaultReason.NMT_STATE,
                            node,
                            "the drive rebooted (boot-up message while OPERATIONAL); check its supply",
                            now,
                        )
                    node.booted = True
                node.nmt = state
                node.last_heartbeat_s = now
            elif kind == _EMCY:
                e = emcy_codec.decode(data)
                if e is None:
                    c.malformed += 1
                    continue
                node.last_emcy = e
                if e.is_error and self._armed:
                    self._latch(FaultReason.EMCY, node, e.description, now)
            else:  # SDO server -> client
                frame = sdo.decode(data)
                if frame is None:
                    c.malformed += 1
                    continue
                if not node.sdo_waiting:
                    c.out_of_order += 1
                    continue
                node.sdo_reply = frame

    # ------------------------------------------------------------------ monitoring

    def _monitor(self, now: float) -> None:
        period = self.config.cycle_period_s
        for b in self._buses.values():
            if b.tx_failed_cycles >= _TX_FAIL_CYCLES:
                self._latch(
                    FaultReason.BUS_TX_FAILED,
                    None,
                    f"frames could not be sent for {b.tx_failed_cycles} "
                    "cycles; check the CAN cable, termination and that the bus is not bus-off",
                    now,
                    bus=b.name,
                )
            for node in b.nodes:
                i = node.index
                cfg = node.cfg
                if node.tpdo_count:
                    node.missed_cycles = 0
                    self._fresh[i] = True
                    self._sw[i] = node.statusword
                    node.state = state_from_statusword(node.statusword)
                    self._eff[i] = node.torque_permille / 1000.0
                    sync_s = b.last_sync_s if b.last_sync_s is not None else now
                    if node.csp:
                        pos = node.value_counts / node.counts
                        if node.sample_sync_s is not None and sync_s > node.sample_sync_s:
                            self._vel[i] = (pos - self._pos[i]) / (sync_s - node.sample_sync_s)
                        self._pos[i] = pos
                    else:
                        vel = node.value_counts / node.counts
                        dt = sync_s - node.sample_sync_s if node.sample_sync_s is not None else 0.0
                        self._pos[i] += vel * min(max(dt, 0.0), 10 * period)
                        self._vel[i] = vel
                    node.sample_sync_s = sync_s
                else:
                    self._fresh[i] = False
                    node.missed_cycles += 1
                    b.counters.missed_tpdo += 1
                    if node.missed_cycles >= self.config.pdo_timeout_cycles:
                        self._latch(
                            FaultReason.PDO_TIMEOUT,
                            node,
                            f"no TPDO for {node.missed_cycles} cycles "
                            f"({node.missed_cycles * period * 1000:.0f} ms); check the node's NMT state "
                            "and PDO configuration",
                            now,
                        )
                node.tpdo_count = 0
                if (
                    node.last_heartbeat_s is not None
                    and now - node.last_heartbeat_s > cfg.heartbeat_timeout_s
                ):
                    self._latch(
                        FaultReason.HEARTBEAT_LOST,
                        node,
                        f"no heartbeat for {1000 * (now - node.last_heartbeat_s):.0f} ms (consumer time "
                        f"{1000 * cfg.heartbeat_timeout_s:.0f} ms); check power and wiring",
                        now,
                    )
                if node.recovering_since_s is None and node.nmt not in (
                    NmtState.OPERATIONAL,
                    NmtState.UNKNOWN,
                ):
                    self._latch(
                        FaultReason.NMT_STATE,
                        node,
                        f"heartbeat reports {node.nmt.name}, not OPERATIONAL",
                        now,
                    )
                if node.state in (_S.FAULT, _S.FAULT_REACTION_ACTIVE) and not node.reset_edge:
                    if node.recovering_since_s is None:
                        emcy = f" after {node.last_emcy.description}" if node.last_emcy else ""
                        self._latch(
                            FaultReason.DRIVE_FAULT,
                            node,
                            f"statusword 0x{node.statusword:04X} reports {node.state.value}{emcy}",
                            now,
                        )
                if node.recovering_since_s is not None:
                    if node.state is _S.OPERATION_ENABLED:
                        node.recovering_since_s = None
                        node.hold_counts = node.value_counts if node.csp else 0
                        node.target_counts = node.prev_target_counts = node.hold_counts
                    elif (
                        self._want_enabled and now - node.recovering_since_s > self.config.bring_up_timeout_s
                    ):
                        self._latch(
                            FaultReason.ENABLE_TIMEOUT,
                            node,
                            f"still {node.state.value} "
                            f"{now - node.recovering_since_s:.2f} s after the enable command",
                            now,
                        )
                        node.recovering_since_s = None
                elif (
                    self._want_enabled
                    and not self._faults
                    and node.state is not _S.OPERATION_ENABLED
                    and node.state is not _S.UNKNOWN
                ):
                    self._latch(
                        FaultReason.DRIVE_LEFT_ENABLED,
                        node,
                        f"left OPERATION ENABLED on its own, now "
                        f"{node.state.value} (statusword 0x{node.statusword:04X})",
                        now,
                    )
                self._check_following_error(node, now)

    def _check_following_error(self, node: _Node, now: float) -> None:
        """|target latched one SYNC before the sample - sampled actual| > bound for longer than the allowed
        time (the master-side equivalent of CiA 402 0x6065 following error window / 0x6066 time out).
        A cycle without a fresh sample neither starts nor clears the timer."""
        cfg = node.cfg
        if node.state is not _S.OPERATION_ENABLED or node.recovering_since_s is not None:
            node.fe_since_s = None
            return
        if not self._fresh[node.index]:
            return
        if node.csp:
            err = abs(node.prev_target_counts - node.value_counts) / node.counts
        else:
            err = abs(node.prev_target_counts / node.counts - self._vel[node.index])
        if err <= cfg.following_error_bound:
            node.fe_since_s = None
            return
        if node.fe_since_s is None:
            node.fe_since_s = now
        if now - node.fe_since_s >= cfg.following_error_time_s:
            unit = ("m" if "gripper" in node.joint else "rad") if node.csp else "rad/s"
            self._latch(
                FaultReason.FOLLOWING_ERROR,
                node,
                f"following error {err:.4f} {unit} > bound "
                f"{cfg.following_error_bound:g} {unit} for {1000 * (now - node.fe_since_s):.0f} ms; "
                "check for an obstruction or a jammed joint",
                now,
            )

    def _latch(
        self, reason: FaultReason, node: _Node | None, detail: str, now: float, bus: str | None = None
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

    # ------------------------------------------------------------------ transmit

    def _take_targets(self, dest: np.ndarray, targets: Targets, csv: bool) -> None:
        if targets is None:
            return
        if isinstance(targets, Mapping):
            for joint, value in targets.items():
                node = self._by_joint.get(joint)
                if node is None:
                    raise UnknownJoint(
                        f"no drive configured for joint {joint!r}; configured: {', '.join(self.joint_names)}"
                    )
                if node.csp == csv:
                    continue
                try:
                    v = float(value)
                except (TypeError, ValueError):
                    v = math.nan
                if math.isfinite(v):
                    dest[node.index] = v
                else:
                    self._buses[node.bus].counters.rejected_targets += 1
            return
        arr = np.asarray(targets, dtype=float)
        if arr.shape != dest.shape:
            raise ValueError(
                f"targets must have shape {dest.shape} (one per joint in joint_names), got {arr.shape}"
            )
        mask = self._csv_mask if csv else ~self._csv_mask
        ok = mask & np.isfinite(arr)
        bad = mask & ~np.isfinite(arr)
        if bad.any():
            for i in np.flatnonzero(bad):
                self._buses[self._nodes[i].bus].counters.rejected_targets += 1
        dest[ok] = arr[ok]

    def _send_cycle(self, now: float) -> None:
        latched = bool(self._faults)
        for b in self._buses.values():
            b.tx_failed_now = False
            for node in b.nodes:
                if latched:
                    cw = CMD_QUICK_STOP
                elif node.reset_edge:
                    cw = CMD_FAULT_RESET
                    node.reset_edge = False
                elif self._want_enabled:
                    cw = controlword_toward_enabled(node.state)
                else:
                    cw = CMD_SHUTDOWN if node.state is not _S.UNKNOWN else CMD_DISABLE_VOLTAGE
                commanded = (
                    not latched
                    and self._want_enabled
                    and node.state is _S.OPERATION_ENABLED
                    and node.recovering_since_s is None
                )
                if node.csp:
                    if not commanded:
                        node.hold_counts = node.value_counts
                    cmd = self._cmd_pos[node.index]
                else:
                    node.hold_counts = 0
                    cmd = self._cmd_vel[node.index]
                if commanded and not math.isnan(cmd):
                    target = round(cmd * node.counts)
                    if not pdo.INT32_MIN <= target <= pdo.INT32_MAX:
                        b.counters.rejected_targets += 1
                        target = min(max(target, pdo.INT32_MIN), pdo.INT32_MAX)
                else:
                    target = node.hold_counts
                node.prev_target_counts = node.target_counts
                node.target_counts = target
                node.layout.rpdo_struct.pack_into(node.rpdo.data, 0, cw, target)
                self._send(b, node.rpdo)
            if b.nodes and self._armed:
                self._send(b, b.sync)
                b.last_sync_s = now
            b.tx_failed_cycles = b.tx_failed_cycles + 1 if b.tx_failed_now else 0

    def _heartbeat(self, now: float) -> None:
        if (
            self._last_hb_sent_s is None
            or now - self._last_hb_sent_s >= self.config.master_heartbeat_s - 1e-4
        ):
            self._last_hb_sent_s = now
            for b in self._buses.values():
                self._send(b, self._hb_msg)

    def _send(self, b: _Bus, msg: can.Message) -> None:
        try:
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

    def _send_nmt(self, node: _Node, command: NmtCommand) -> None:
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

    # ------------------------------------------------------------------ bring-up helpers

    def _poll(self, deadline: float) -> None:
        """Bring-up only: drain every bus, produce the heartbeat, sleep a little if nothing arrived."""
        now = self._clock()
        before = sum(b.counters.rx_frames for b in self._buses.values())
        for b in self._buses.values():
            self._drain(b, now)
        self._heartbeat(now)
        if sum(b.counters.rx_frames for b in self._buses.values()) == before:
            time.sleep(0.0005)

    def _sdo_script(self, node: _Node) -> list[tuple[str, int, int, bytes]]:
        cfg, nid, lay = node.cfg, node.node_id, node.layout
        u8, u16, u32 = (
            (lambda v: struct.pack("<B", v)),
            (lambda v: struct.pack("<H", v)),
            (lambda v: struct.pack("<I", v)),
        )
        i8, i16 = (lambda v: struct.pack("<b", v)), (lambda v: struct.pack("<h", v))
        consumer = (self.config.master_node_id << 16) | round(cfg.master_heartbeat_timeout_s * 1000)
        steps: list[tuple[str, int, int, bytes]] = [
            ("w", pdo.OD_PRODUCER_HEARTBEAT, 0, u16(round(cfg.heartbeat_producer_s * 1000))),
            ("w", pdo.OD_CONSUMER_HEARTBEAT, 1, u32(consumer)),
            ("w", pdo.OD_ABORT_CONNECTION_OPTION, 0, i16(pdo.ABORT_OPTION_QUICK_STOP)),
            ("w", pdo.OD_MODES_OF_OPERATION, 0, i8(pdo.MODE_CODES[cfg.mode])),
        ]
        for comm, mapping, base, entries in (
            (pdo.OD_RPDO_COMM, pdo.OD_RPDO_MAPPING, cia301.RPDO_BASE[0], lay.rpdo),
            (pdo.OD_TPDO_COMM, pdo.OD_TPDO_MAPPING, cia301.TPDO_BASE[0], lay.tpdo),
        ):
            steps.append(("w", comm, 1, u32(cia301.PDO_COB_ID_INVALID | (base + nid))))
            steps.append(("w", comm, 2, u8(pdo.TRANSMISSION_SYNC_EVERY)))
            steps.append(("w", mapping, 0, u8(0)))
            steps += [("w", mapping, k + 1, u32(e)) for k, e in enumerate(entries)]
            steps.append(("w", mapping, 0, u8(len(entries))))
            steps.append(("w", comm, 1, u32(base + nid)))
        for k in (1, 2, 3):
            steps.append(
                ("w", pdo.OD_RPDO_COMM + k, 1, u32(cia301.PDO_COB_ID_INVALID | (cia301.RPDO_BASE[k] + nid)))
            )
            steps.append(
                ("w", pdo.OD_TPDO_COMM + k, 1, u32(cia301.PDO_COB_ID_INVALID | (cia301.TPDO_BASE[k] + nid)))
            )
        steps.append(("r", pdo.OD_MODES_OF_OPERATION_DISPLAY, 0, i8(pdo.MODE_CODES[cfg.mode])))
        return steps

    def _configure_all(self, deadline: float, timeout_s: float) -> None:
        scripts = {n.joint: self._sdo_script(n) for n in self._nodes}
        pos = dict.fromkeys(scripts, 0)
        sent_at: dict[str, float] = {}
        for n in self._nodes:
            n.sdo_waiting, n.sdo_reply = False, None
        try:
            while True:
                now = self._clock()
                busy = False
                for n in self._nodes:
                    steps = scripts[n.joint]
                    if pos[n.joint] >= len(steps):
                        continue
                    busy = True
                    kind, index, sub, data = steps[pos[n.joint]]
                    if not n.sdo_waiting:
                        payload = (
                            sdo.download_request(index, sub, data)
                            if kind == "w"
                            else sdo.upload_request(index, sub)
                        )
                        n.sdo_reply, n.sdo_waiting = None, True
                        sent_at[n.joint] = now
                        self._send(
                            self._buses[n.bus],
                            can.Message(
                                arbitration_id=cia301.SDO_RX_BASE + n.node_id,
                                is_extended_id=False,
                                data=payload,
                            ),
                        )
                        continue
                    reply = n.sdo_reply
                    where = f"0x{index:04X}:{sub:02X}"
                    if reply is None:
                        if now - sent_at[n.joint] > self.config.sdo_timeout_s or now > deadline:
                            raise SdoTimeout(
                                f"{n.name} did not answer the SDO {'write' if kind == 'w' else 'read'} "
                                f"of {where} within {1000 * self.config.sdo_timeout_s:.0f} ms; check "
                                "the node id and that the drive is in PRE-OPERATIONAL",
                                n.joint,
                                n.bus,
                                n.node_id,
                            )
                        continue
                    n.sdo_reply = None
                    if reply.index != index or reply.subindex != sub:
                        self._buses[n.bus].counters.out_of_order += 1
                        continue
                    if reply.command == sdo.CS_ABORT:
                        raise SdoAborted(
                            f"{n.name} refused the SDO {'write' if kind == 'w' else 'read'} of {where}: "
                            f"abort 0x{reply.abort_code:08X} ({sdo.abort_text(reply.abort_code)}); "
                            "check that the drive supports this object and value",
                            n.joint,
                            n.bus,
                            n.node_id,
                            reply.abort_code,
                        )
                    expected_cs = sdo.SCS_DOWNLOAD_INITIATE if kind == "w" else sdo.SCS_UPLOAD_INITIATE
                    if reply.command != expected_cs:
                        self._buses[n.bus].counters.out_of_order += 1
                        continue
                    if kind == "r" and reply.data != data:
                        raise ConfigurationMismatch(
                            f"{n.name} reports {reply.data.hex()} in {where}, expected {data.hex()}; "
                            "the drive did not accept the configured mode of operation",
                            n.joint,
                            n.bus,
                            n.node_id,
                        )
                    n.sdo_waiting = False
                    pos[n.joint] += 1
                if not busy:
                    return
                self._poll(deadline)
        finally:
            for n in self._nodes:
                n.sdo_waiting = False

    def _sleep_until(self, t: float) -> None:
        dt = t - self._clock()
        if dt > 0:
            time.sleep(dt)

    # ------------------------------------------------------------------ feedback

    def _make_feedback(self, now: float) -> Feedback:
        enabled = (
            self._armed
            and self._want_enabled
            and not self._faults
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
            faults=tuple(self._faults),
        )
