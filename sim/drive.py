"""One emulated CiA 402 servo drive: NMT slave, SDO server, heartbeat producer and consumer, PDOs, state
machine.

Protocol behaviour (CiA 301 v4.2, CiA 402-2 v4.1):
- NMT (7.2.8.3.1): boot-up message after reset, PRE-OPERATIONAL (SDO only), OPERATIONAL (PDOs), STOPPED.
  Reset communication restores 0x1000..0x1FFF; reset node restores everything and the CiA 402 state.
- SDO server, expedited only (7.2.4.3.3/6), with abort codes for unknown objects, read-only objects, wrong
  lengths, invalid values and PDO mapping changed while the PDO is valid (7.2.2.2 mapping procedure).
- Synchronous PDOs (7.2.2.4): RPDO data received between two SYNCs takes effect at the next SYNC; at each
  SYNC the
  drive samples its actual values and sends every valid TPDO whose transmission type n (1..240) is due.
- Heartbeat producer 0x1017 and consumer 0x1016 (7.2.8.3.2.2); a consumer timeout sends EMCY 0x8130 and
  runs the
  abort connection option 0x6007 (CiA 402-2 6.1.1): 1 fault, 2 disable voltage, 3 quick stop. Leaving
  OPERATIONAL (NMT stop, pre-operational, reset) runs it too.
- CiA 402 state machine (``onboard.motors.cia402.next_state``), CSP (8) with linear interpolation of the
  target
  over the measured SYNC interval, CSV (9). Quick stop and disabled states hold the position (brake).

No I/O here: frames come in through ``handle_*``, frames to send are collected in ``outbox`` as
``(cob_id, bytes)``, and the robot loop (``sim/robot.py``) moves them and the motor commands to pybullet.
"""

from __future__ import annotations

from collections import deque

from onboard.motors import cia301, cia402, emcy, pdo, sdo
from onboard.motors.cia301 import NmtCommand, NmtState
from onboard.motors.cia402 import Cia402State
from sim.object_dictionary import Entry, ObjectDictionary, pack_format
from sim.physics import JointLimits

_S = Cia402State
_FAULT_REACTION_S = 0.002  # time spent in FAULT REACTION ACTIVE before FAULT
EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210


class _CompiledPdo:
    def __init__(self, cob_id: int, entries: list[Entry], sync_every: int) -> None:
        self.cob_id = cob_id
        self.entries = entries
        self.struct = pack_format([e.kind for e in entries])
        self.sync_every = max(1, sync_every)
        self.sync_count = 0
        self.pending: tuple[int, ...] | None = None


class DriveEmulator:
    """Emulated drive of one joint (``counts_per_unit`` is its firmware scaling, as in the master's
    config)."""

    def __init__(
        self,
        joint: str,
        node_id: int,
        counts_per_unit: float,
        limits: JointLimits,
        initial_position: float = 0.0,
    ) -> None:
        self.joint, self.node_id, self.counts, self.limits = joint, node_id, counts_per_unit, limits
        self.od = ObjectDictionary(node_id)
        self.outbox: list[tuple[int, bytes]] = []
        self.nmt = NmtState.BOOT_UP
        self.state = _S.NOT_READY_TO_SWITCH_ON
        self.prev_controlword = 0
        self.q, self.dq, self.tau_fraction = initial_position, 0.0, 0.0
        self.hold_position = initial_position
        self.interp_from = self.interp_to = initial_position
        self.interp_t0 = 0.0
        self.sync_period_s = 0.005
        self.last_sync_s: float | None = None
        self.velocity_target = 0.0
        self.rpdos: list[_CompiledPdo] = []
        self.tpdos: list[_CompiledPdo] = []
        self.rx_version = 0  # bumped when the RPDO COB-IDs change (the robot re-routes)
        self._hb_last_sent_s: float | None = None
        self._consumer_last_s: float | None = None  # None = consumer not (yet) active
        self._fault_reaction_since_s: float | None = None
        # fault injection (set by SimulatedRobot)
        self.heartbeat_stopped = False
        self.refuse_enable = False
        self.jammed_at: float | None = None
        # observations for tests
        self.events: deque[tuple[float, str]] = deque(maxlen=2000)
        self.quick_stop_at_s: float | None = None
        self.consumer_timeout_at_s: float | None = None
        self.last_master_heartbeat_s: float | None = None
        self.malformed = 0
        self.pdo_length_errors = 0
        self._set_state(_S.SWITCH_ON_DISABLED, 0.0)  # transition 1: initialisation done
        self._boot(0.0)

    # ------------------------------------------------------------------ frames in

    def rx_cob_ids(self) -> dict[int, str]:
        """COB-IDs this node consumes besides the broadcasts (NMT, SYNC, heartbeats)."""
        ids = {cia301.SDO_RX_BASE + self.node_id: "sdo"}
        for p in self.rpdos:
            ids[p.cob_id] = "rpdo"
        return ids

    def handle_nmt(self, data: bytes, now: float) -> None:
        if len(data) != 2:
            self.malformed += 1
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        was_operational = self.nmt is NmtState.OPERATIONAL
        if cmd == NmtCommand.START:
            self.nmt = NmtState.OPERATIONAL
        elif cmd == NmtCommand.STOP:
            self.nmt = NmtState.STOPPED
        elif cmd == NmtCommand.ENTER_PRE_OPERATIONAL:
            self.nmt = NmtState.PRE_OPERATIONAL
        elif cmd == NmtCommand.RESET_NODE:
            self._abort_connection(now, "NMT reset node")
            self.od.reset_application()
            self._set_state(_S.SWITCH_ON_DISABLED, now)
            self._boot(now)
            return
        elif cmd == NmtCommand.RESET_COMMUNICATION:
            if was_operational:
                self._abort_connection(now, "NMT reset communication")
            self.od.reset_communication()
            self._boot(now)
            return
        else:
            self.malformed += 1
            return
        if was_operational and self.nmt is not NmtState.OPERATIONAL:
            self._abort_connection(now, f"NMT {self.nmt.name}")
        self.events.append((now, f"nmt {self.nmt.name}"))

    def handle_heartbeat(self, producer_id: int, data: bytes, now: float) -> None:
        consumer = self.od.get(pdo.OD_CONSUMER_HEARTBEAT, 1)
        if len(data) != 1 or producer_id != (consumer >> 16) & 0x7F or consumer & 0xFFFF == 0:
            return
        self._consumer_last_s = now  # first heartbeat activates the consumer (CiA 301 7.2.8.3.2.2)
        self.last_master_heartbeat_s = now

    def handle_sdo(self, data: bytes, now: float) -> None:
        f = sdo.decode(data)
        if f is None:
            self.malformed += 1
            return
        if f.command == sdo.CS_ABORT:
            return
        if f.command == sdo.CCS_UPLOAD_INITIATE:
            r = self.od.read(f.index, f.subindex)
            self._send_sdo(
                sdo.abort(f.index, f.subindex, r)
                if isinstance(r, int)
                else sdo.upload_response(f.index, f.subindex, r)
            )
            return
        if f.command != sdo.CCS_DOWNLOAD_INITIATE or not f.expedited:
            self._send_sdo(sdo.abort(f.index, f.subindex, sdo.ABORT_COMMAND_UNKNOWN))
            return
        code = self.od.write(f.index, f.subindex, f.data, self._write_hook)
        if code:
            self._send_sdo(sdo.abort(f.index, f.subindex, code))
            return
        self._after_write(f.index, f.subindex, now)
        self._send_sdo(sdo.download_response(f.index, f.subindex))

    def handle_rpdo(self, cob_id: int, data: bytes, now: float) -> None:
        if self.nmt is not NmtState.OPERATIONAL:
            return
        for p in self.rpdos:
            if p.cob_id == cob_id:
                if len(data) < p.struct.size:  # CiA 301 7.2.2.2: too short -> EMCY, not processed
                    self.pdo_length_errors += 1
                    self._emcy(EMCY_PDO_LENGTH, now)
                    return
                p.pending = p.struct.unpack_from(data)
                return

    def handle_sync(self, now: float) -> None:
        if self.nmt is not NmtState.OPERATIONAL:
            return
        if self.last_sync_s is not None:
            self.sync_period_s = min(max(now - self.last_sync_s, 0.0005), 0.1)
        self.last_sync_s = now
        controlword = None
        for p in self.rpdos:
            if p.pending is None:
                continue
            for e, v in zip(p.entries, p.pending, strict=True):
                e.value = v
                if e is self.od.entries[(pdo.OD_CONTROLWORD, 0)]:
                    controlword = v
            p.pending = None
        if controlword is not None:
            self._apply_controlword(controlword, now)
        if self.state is _S.OPERATION_ENABLED and self.jammed_at is None:
            if self.mode == pdo.MODE_CSP:
                q_now = self._interpolated(now)[0]
                self.interp_from = q_now
                target = self.od.get(pdo.OD_TARGET_POSITION) / self.counts
                self.interp_to = self._clamp(target)
                self.interp_t0 = now
            elif self.mode == pdo.MODE_CSV:
                v = self.od.get(pdo.OD_TARGET_VELOCITY) / self.counts
                self.velocity_target = min(max(v, -self.limits.velocity), self.limits.velocity)
        self._sample_actuals()
        for p in self.tpdos:
            p.sync_count += 1
            if p.sync_count >= p.sync_every:
                p.sync_count = 0
                self.outbox.append((p.cob_id, p.struct.pack(*(e.value for e in p.entries))))

    # ------------------------------------------------------------------ time

    def tick(self, now: float) -> None:
        period_ms = self.od.get(pdo.OD_PRODUCER_HEARTBEAT)
        if period_ms and not self.heartbeat_stopped and self.nmt is not NmtState.BOOT_UP:
            if self._hb_last_sent_s is None or now - self._hb_last_sent_s >= period_ms / 1000.0:
                self._hb_last_sent_s = now
                self.outbox.append((cia301.HEARTBEAT_BASE + self.node_id, bytes([self.nmt])))
        consumer = self.od.get(pdo.OD_CONSUMER_HEARTBEAT, 1)
        timeout_s = (consumer & 0xFFFF) / 1000.0
        if self._consumer_last_s is not None and timeout_s > 0 and now - self._consumer_last_s > timeout_s:
            self._consumer_last_s = None  # re-armed by the next heartbeat
            self.consumer_timeout_at_s = now
            self.events.append((now, "heartbeat consumer timeout"))
            self._emcy(EMCY_HEARTBEAT, now)
            self._abort_connection(now, "master heartbeat lost")
        if self.state is _S.FAULT_REACTION_ACTIVE and self._fault_reaction_since_s is not None:
            if now - self._fault_reaction_since_s >= _FAULT_REACTION_S:
                self._set_state(_S.FAULT, now)  # transition 14

    def update_actual(self, q: float, dq: float, tau_fraction: float) -> None:
        self.q, self.dq, self.tau_fraction = q, dq, tau_fraction

    def motor_command(self, now: float) -> tuple[str, float, float]:
        """("pos", q, dq_feedforward) or ("vel", dq, 0) for the physics step at ``now``."""
        if self.jammed_at is not None:
            return ("pos", self.jammed_at, 0.0)
        csv = self.mode == pdo.MODE_CSV
        if self.state is _S.OPERATION_ENABLED:
            if csv:
                return ("vel", self.velocity_target, 0.0)
            if self.mode == pdo.MODE_CSP:
                q, dq = self._interpolated(now)
                return ("pos", q, dq)
        if csv or self.limits.continuous:
            return ("vel", 0.0, 0.0)
        return ("pos", self.hold_position, 0.0)

    # ------------------------------------------------------------------ fault injection

    def inject_emcy(self, code: int, now: float, enter_fault: bool = True) -> None:
        self._emcy(code, now)
        if enter_fault and code != 0 and self.state is not _S.FAULT:
            self._fault_reaction_since_s = now
            self._set_state(_S.FAULT_REACTION_ACTIVE, now)  # transition 13

    # ------------------------------------------------------------------ internals

    @property
    def mode(self) -> int:
        return self.od.get(pdo.OD_MODES_OF_OPERATION)

    def _interpolated(self, now: float) -> tuple[float, float]:
        alpha = (now - self.interp_t0) / self.sync_period_s
        if alpha >= 1.0:
            return self.interp_to, 0.0
        alpha = max(alpha, 0.0)
        span = self.interp_to - self.interp_from
        return self.interp_from + alpha * span, span / self.sync_period_s

    def _clamp(self, q: float) -> float:
        lim = self.limits
        return q if lim.continuous else min(max(q, lim.lower), lim.upper)

    def _sample_actuals(self) -> None:
        od = self.od
        od.set(pdo.OD_STATUSWORD, 0, cia402.statusword_for(self.state))
        od.set(pdo.OD_POSITION_ACTUAL, 0, _i32(round(self.q * self.counts)))
        od.set(pdo.OD_VELOCITY_ACTUAL, 0, _i32(round(self.dq * self.counts)))
        od.set(pdo.OD_TORQUE_ACTUAL, 0, max(-32768, min(32767, round(self.tau_fraction * 1000))))

    def _apply_controlword(self, cw: int, now: float) -> None:
        prev, self.prev_controlword = self.prev_controlword, cw
        if self.state is _S.FAULT_REACTION_ACTIVE:
            return
        new = cia402.next_state(self.state, cw, prev)
        if self.refuse_enable and self.state is _S.SWITCH_ON_DISABLED:
            new = self.state  # e.g. safe torque off input open
        if self.mode not in (pdo.MODE_CSP, pdo.MODE_CSV) and new is _S.OPERATION_ENABLED:
            new = self.state  # no mode of operation selected: refuse to enable
        if new is _S.SWITCH_ON_DISABLED and self.state is _S.FAULT:
            self.od.set(pdo.OD_ERROR_CODE, 0, 0)
            self.od.set(pdo.OD_ERROR_REGISTER, 0, 0)
            self.outbox.append((cia301.EMCY_BASE + self.node_id, emcy.encode(0, 0)))  # error reset
        self._set_state(new, now)

    def _set_state(self, new: Cia402State, now: float) -> None:
        old = self.state
        if new is old:
            return
        if old is _S.OPERATION_ENABLED:
            self.hold_position = self._clamp(self.q)
            self.velocity_target = 0.0
        if new is _S.OPERATION_ENABLED:
            self.interp_from = self.interp_to = self._clamp(self.q)
            self.interp_t0 = now
            self.quick_stop_at_s = None
        if new is _S.QUICK_STOP_ACTIVE:
            self.quick_stop_at_s = now
        self.state = new
        self.events.append((now, f"state {new.value}"))

    def _abort_connection(self, now: float, why: str) -> None:
        """CiA 402-2 0x6007 abort connection option code."""
        option = self.od.get(pdo.OD_ABORT_CONNECTION_OPTION)
        self.events.append((now, f"abort connection ({why}): option {option}"))
        if option == 1:
            self._enter_fault(now)
        elif option == 2:
            self._set_state(
                cia402.next_state(self.state, cia402.CMD_DISABLE_VOLTAGE, self.prev_controlword), now
            )
        elif option == 3:
            self._set_state(cia402.next_state(self.state, cia402.CMD_QUICK_STOP, self.prev_controlword), now)

    def _enter_fault(self, now: float) -> None:
        if self.state not in (_S.FAULT, _S.FAULT_REACTION_ACTIVE):
            self._fault_reaction_since_s = now
            self._set_state(_S.FAULT_REACTION_ACTIVE, now)

    def _emcy(self, code: int, now: float) -> None:
        reg = emcy.error_register_bit_for(code)
        self.od.set(pdo.OD_ERROR_CODE, 0, code)
        self.od.set(pdo.OD_ERROR_REGISTER, 0, reg)
        if self.nmt is not NmtState.STOPPED:
            self.outbox.append((cia301.EMCY_BASE + self.node_id, emcy.encode(code, reg)))
        self.events.append((now, f"emcy 0x{code:04X}"))

    def _boot(self, now: float) -> None:
        self.nmt = NmtState.PRE_OPERATIONAL
        self._consumer_last_s = None
        self._hb_last_sent_s = now
        self._compile_pdos()
        self.outbox.append((cia301.HEARTBEAT_BASE + self.node_id, bytes([NmtState.BOOT_UP])))
        self.events.append((now, "boot-up"))

    def _send_sdo(self, payload: bytes) -> None:
        self.outbox.append((cia301.SDO_TX_BASE + self.node_id, payload))

    def _write_hook(self, index: int, sub: int, value: int) -> int:
        od = self.od
        if index == pdo.OD_MODES_OF_OPERATION:
            return 0 if value in (pdo.MODE_CSP, pdo.MODE_CSV) else sdo.ABORT_INVALID_VALUE
        if index == pdo.OD_ABORT_CONNECTION_OPTION:
            return 0 if 0 <= value <= 3 else sdo.ABORT_INVALID_VALUE
        comm = _pdo_comm(index)
        if comm is not None:
            if sub == 1:
                current = od.get(index, 1)
                if value & 0x2000_0000 or value & 0x1FFF_F800:
                    return sdo.ABORT_INVALID_VALUE  # 29-bit ids are not supported
                both_valid = not current & cia301.PDO_COB_ID_INVALID and not value & cia301.PDO_COB_ID_INVALID
                if both_valid and (current & 0x7FF) != (value & 0x7FF):
                    return sdo.ABORT_INVALID_VALUE  # change the id of a valid PDO: disable it first
                if not value & cia301.PDO_COB_ID_INVALID:
                    code = self._check_mapping(comm[0], comm[1], od.get(comm[1], 0))
                    if code:
                        return code
            elif sub == 2 and not 0 <= value <= 240:
                return sdo.ABORT_INVALID_VALUE  # only synchronous PDOs are emulated
            return 0
        mapping = _pdo_mapping(index)
        if mapping is not None:
            direction, comm_index = mapping
            if not od.get(comm_index, 1) & cia301.PDO_COB_ID_INVALID:
                return sdo.ABORT_DEVICE_STATE  # mapping may only change while the PDO is invalid
            if sub == 0:
                if value > 8:
                    return sdo.ABORT_INVALID_VALUE
                return self._check_mapping(direction, index, value)
            if od.get(index, 0) != 0:
                return sdo.ABORT_DEVICE_STATE  # sub-index 0 must be 0 while entries change
            r = od.mappable_bits(value, direction)
            return r if isinstance(r, int) else 0
        return 0

    def _check_mapping(self, direction: str, mapping_index: int, count: int) -> int:
        bits = 0
        for s in range(1, count + 1):
            r = self.od.mappable_bits(self.od.get(mapping_index, s), direction)
            if isinstance(r, int):
                return r
            bits += r[1]
        return sdo.ABORT_PDO_TOO_LONG if bits > 64 else 0

    def _after_write(self, index: int, sub: int, now: float) -> None:
        if index == pdo.OD_MODES_OF_OPERATION:
            self.od.set(pdo.OD_MODES_OF_OPERATION_DISPLAY, 0, self.od.get(index))
        elif index == pdo.OD_CONTROLWORD:
            self._apply_controlword(self.od.get(index), now)
        elif index == pdo.OD_PRODUCER_HEARTBEAT:
            self._hb_last_sent_s = now
        elif index == pdo.OD_CONSUMER_HEARTBEAT:
            self._consumer_last_s = None
        if _pdo_comm(index) is not None or _pdo_mapping(index) is not None:
            self._compile_pdos()

    def _compile_pdos(self) -> None:
        od = self.od
        self.rpdos, self.tpdos = [], []
        for n in range(4):
            for comm, mapping, out, direction in (
                (pdo.OD_RPDO_COMM + n, pdo.OD_RPDO_MAPPING + n, self.rpdos, "rpdo"),
                (pdo.OD_TPDO_COMM + n, pdo.OD_TPDO_MAPPING + n, self.tpdos, "tpdo"),
            ):
                cob = od.get(comm, 1)
                if cob & cia301.PDO_COB_ID_INVALID:
                    continue
                entries = []
                for s in range(1, od.get(mapping, 0) + 1):
                    r = od.mappable_bits(od.get(mapping, s), direction)
                    if not isinstance(r, int):
                        entries.append(r[0])
                if entries:
                    out.append(_CompiledPdo(cob & 0x7FF, entries, od.get(comm, 2)))
        self.rx_version += 1


def _pdo_comm(index: int) -> tuple[str, int] | None:
    """(direction, mapping parameter index) for a PDO communication parameter index."""
    if pdo.OD_RPDO_COMM <= index < pdo.OD_RPDO_COMM + 4:
        return ("rpdo", pdo.OD_RPDO_MAPPING + index - pdo.OD_RPDO_COMM)
    if pdo.OD_TPDO_COMM <= index < pdo.OD_TPDO_COMM + 4:
        return ("tpdo", pdo.OD_TPDO_MAPPING + index - pdo.OD_TPDO_COMM)
    return None


def _pdo_mapping(index: int) -> tuple[str, int] | None:
    if pdo.OD_RPDO_MAPPING <= index < pdo.OD_RPDO_MAPPING + 4:
        return ("rpdo", pdo.OD_RPDO_COMM + index - pdo.OD_RPDO_MAPPING)
    if pdo.OD_TPDO_MAPPING <= index < pdo.OD_TPDO_MAPPING + 4:
        return ("tpdo", pdo.OD_TPDO_COMM + index - pdo.OD_TPDO_MAPPING)
    return None


def _i32(v: int) -> int:
    return max(-(2**31), min(2**31 - 1, v))
