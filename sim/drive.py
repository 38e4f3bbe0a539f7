"""One emulated CiA 402 servo drive, started from its EDS vendor defaults: NMT slave, SDO server (expedited and
segmented), heartbeat producer and consumer, PDOs, the CiA 402 state machine with its stop options, a holding
brake and the factor group.

What the twin does that a master must configure (every default comes from the drive's EDS):
- Units (CiA 402-2 6.4, factor group): positions in encoder increments scaled by 0x6091 gear ratio and 0x6092
  feed constant (where the drive has them), velocities in 0x60A9 (rpm of the motor shaft by default; the
  prefix byte selects 0.1 / 0.01 rpm), accelerations in velocity units per second. 0x608F holds the motor
  encoder's resolution (commissioned; read-only over CAN).
- Interpolation (0x60C2): a CSP target is approached linearly over the interpolation period; the drive
  compares the median and the mean of 32 SYNC intervals with that period and faults (EMCY 0xFF01) when both
  differ by more than ``sync_period_factor`` (4x; a loaded host's loop may run at half its rate or catch up in
  bursts; a wrong 0x60C2 is off by a power of ten or more; a twin on a CPU-starved VM is given 8x).
- SYNC monitoring (0x1006): with a cycle period set, no SYNC for 100 periods while enabled is a fault (0xFF02).
- Stopping: quick stop 0x605A (0 coast, 1 slow-down ramp 0x6084, 2/3 quick-stop ramp 0x6085, each then SWITCH
  ON DISABLED; 5/6/7/8 the same ramps and stay in QUICK STOP ACTIVE, from where transition 16 re-enables),
  shutdown 0x605B and disable operation 0x605C (0 coast, 1 ramp 0x6084), fault reaction 0x605E (0 coast,
  1 ramp 0x6084, 2 ramp 0x6085), disable voltage always coasts. Coasting cuts the torque at once and the
  holding brake closes after its closing delay (0x2011): a gravity-loaded joint sags in between. A ramp ends
  with the brake closed while the motor still holds, then the torque is cut. Statusword bit 14 = brake applied.
- Limits: 0x607D software position limits clamp CSP targets (statusword bit 11), 0x6080 max motor speed,
  0x6072 max torque (per mille of 0x6076) is the force the joint can exert.
- Following error (0x6065 window in position units, 0x6066 time in ms; 0xFFFFFFFF = off): statusword bit 13,
  EMCY 0x8611, fault.
- Heartbeat consumer 0x1016 with abort connection option 0x6007 (0 nothing, 1 fault, 2 disable voltage,
  3 quick stop); TPDO COB-IDs refuse a write that clears bit 30 (the drive does not support RTR).
- Referencing: 0x2010 = 1 with a multi-turn absolute encoder, else 0 until homed (mode 6, methods 35/37: the
  current position becomes 0x607C; statusword bit 12 "homing attained").

No I/O here: frames come in through ``handle_*``, frames to send are collected in ``outbox`` as
``(cob_id, bytes)``; ``sim/robot.py`` moves them and the motor commands to pybullet.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections import deque

from sim import cia402
from sim import protocol as p
from sim.cia402 import State
from sim.hardware import JointHardware
from sim.object_dictionary import Entry, ObjectDictionary, in_range, pack_format
from sim.physics import JointLimits

_FAULT_REACTION_MIN_S = 0.002
_SYNC_WINDOW = 32  # SYNC intervals averaged for the 0x60C2 check
_SYNC_LOST_PERIODS = 100  # 0x1006 monitoring: no SYNC for this many periods (after the heartbeat consumer)
_BRAKE_TORQUE_FACTOR = 3.0  # holding brake torque, in multiples of the motor's peak joint torque
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_SYNC_PERIOD = 0xFF01  # manufacturer-specific: SYNC interval does not match 0x60C2
EMCY_SYNC_LOST = 0xFF02  # manufacturer-specific: no SYNC within 100 x 0x1006
RPM_UNIT = 0xB44700  # 0x60A9 bits 23..0: revolutions (0xB4) per minute (0x47)
MODE_HOMING, MODE_CSP, MODE_CSV = 6, 8, 9


class _Pdo:
    def __init__(self, number: int, cob_id: int, entries: list[Entry], ttype: int, inhibit: int, timer: int):
        self.number, self.cob_id, self.entries, self.ttype = number, cob_id, entries, ttype
        self.struct = pack_format([e.kind for e in entries])
        self.inhibit_s, self.timer_s = inhibit * 1e-4, timer * 1e-3
        self.sync_count = 0
        self.pending: tuple[int, ...] | None = None
        self.last_data: bytes | None = None
        self.last_sent_s = -math.inf


class DriveEmulator:
    """The drive of one joint, built from ``hw`` (the physical facts) and its EDS."""

    def __init__(self, hw: JointHardware, limits: JointLimits, initial_position: float = 0.0) -> None:
        self.hw, self.limits = hw, limits
        self.joint, self.node_id = hw.joint, hw.node_id
        self.od = ObjectDictionary(hw.eds, hw.node_id)
        self._cache: tuple | None = None  # see _params()
        self._commission()
        self.outbox: list[tuple[int, bytes]] = []
        self.nmt = p.NmtState.BOOT_UP
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.prev_controlword = 0
        self.q, self.dq, self.tau = initial_position, 0.0, 0.0
        self.raw_offset = 0.0
        self._power_up_encoder()
        self._homing: str | None = None  # None, "running", "attained"
        # power stage: "off" (no torque), "follow" (mode of operation), "ramp" (stopping), "hold" (torque on,
        # standing still), "closing" (torque on, brake closing), "coast" (no torque, brake closing)
        self.phase = "off"
        self.brake_applied = True
        self.brake_position = initial_position
        self._phase_since_s = 0.0
        self._after_stop: State | None = None  # state entered when a ramp (+ brake) is done
        self._ramp_decel = 0.0
        self.last_ramp: dict[str, float] = {}  # the last stopping ramp: start/end time, position, speed, decel
        self.demand_q, self.demand_v = initial_position, 0.0
        self._interp_from = self._interp_to = initial_position
        self._interp_t0 = 0.0
        self.velocity_target = 0.0
        self.last_sync_s: float | None = None
        self._sync_intervals: deque[float] = deque(maxlen=_SYNC_WINDOW)
        self.sync_period_factor = 4.0   # 0xFF01 when the SYNC interval is off 0x60C2 by more than this factor
        self._fe_since_s: float | None = None
        self.following_error = False
        self.limit_active = False
        self.rpdos: list[_Pdo] = []
        self.tpdos: list[_Pdo] = []
        self.rx_version = 0
        self._hb_last_s: float | None = None
        self._consumers: dict[int, float | None] = {}
        self._fault_since_s: float | None = None
        self._sdo_session: tuple | None = None
        self.heartbeat_stopped = False
        self.refuse_enable = False
        self.jammed_at: float | None = None
        self.events: deque[tuple[float, str]] = deque(maxlen=4000)
        self.malformed = 0
        self.pdo_length_errors = 0
        self.dt_s = 0.001  # the physics step (set by the robot)
        self.last_master_heartbeat_s: float | None = None
        self.quirks: dict[tuple[int, int], int] = {}  # (index, sub) -> value kept whatever is written
        self._last_sync_stamp: float | None = None
        self._event_tpdos: list[_Pdo] = []
        self._set_state(State.SWITCH_ON_DISABLED, 0.0)  # transition 1
        self._boot(0.0)

    # ------------------------------------------------------------------ construction

    def _commission(self) -> None:
        """What the vendor's commissioning tool stores for this motor: the encoder resolution, the serial."""
        for key, value in (((0x608F, 1), self.hw.encoder_counts), ((0x1018, 4), self.hw.serial_number)):
            if key in self.od and value:
                e = self.od.entries[key]
                e.value = value
                e.obj = dataclasses.replace(e.obj, default=value)

    def power_cycle(self, now: float) -> None:
        """Supply interruption: every object back to its default, state machine restarts, boot-up sent."""
        self.od.reset_application()
        self._power_up_encoder()
        self._homing = None
        self.state = State.NOT_READY_TO_SWITCH_ON
        self._power_off(now, brake_now=True)
        self._set_state(State.SWITCH_ON_DISABLED, now)
        self.prev_controlword = 0
        self._boot(now)

    # ------------------------------------------------------------------ units (CiA 402-2 6.4, own code)

    def _compute_user_per_increment(self) -> float:
        od = self.od
        if not od.has(0x6092):
            return 1.0
        res = od.get(0x608F, 1) / od.get(0x608F, 2)
        gear = od.get(0x6091, 1) / od.get(0x6091, 2)
        feed = od.get(0x6092, 1) / od.get(0x6092, 2)
        return feed / (res * gear)

    def _compute_inc_per_joint(self) -> float:
        hw = self.hw
        res = self.od.get(0x608F, 1) / self.od.get(0x608F, 2)
        return hw.direction * hw.joint_rev_per_unit * hw.gear_ratio * res

    def _increments(self, q: float) -> float:
        return self._inc_per_joint() * q + self.raw_offset

    def position_user(self, q: float) -> float:
        return self._increments(q) * self._user_per_increment()

    def position_joint(self, user: float) -> float:
        inc = user / self._user_per_increment()
        return (inc - self.raw_offset) / self._inc_per_joint()

    def _power_up_encoder(self) -> None:
        """Multi-turn absolute: the raw reading at the joint's zero is fixed. Incremental: counts from 0 where
        the joint is at power-up, unreferenced until homed."""
        self._cache = None
        self.referenced = self.hw.absolute
        self.raw_offset = float(self.hw.zero_offset_counts) if self.hw.absolute else -self._inc_per_joint() * self.q

    def _compute_velocity_user_per_joint(self) -> float:
        """Velocity units per joint unit/s: motor revolutions per minute (or second) / 10^prefix."""
        si = self.od.get(0x60A9)
        prefix = struct.unpack("b", bytes([si >> 24]))[0]
        per_s = ((si >> 8) & 0xFF) == 0x03
        motor_rev_per_joint = self.hw.joint_rev_per_unit * self.hw.gear_ratio
        return self.hw.direction * motor_rev_per_joint * (1.0 if per_s else 60.0) / 10.0**prefix

    def _accel_joint(self, user: int) -> float:
        return abs(user / self._velocity_user_per_joint())

    def _max_speed_joint(self) -> float:
        rpm = self.od.get(0x6080) if self.od.has(0x6080) else math.inf
        v_motor = rpm / 60.0 / (self.hw.joint_rev_per_unit * self.hw.gear_ratio)
        return min(v_motor, self.limits.velocity)

    def peak_force(self) -> float:
        """Joint torque (force) limit from 0x6072 max torque (per mille of 0x6076 rated torque, mN m)."""
        motor_nm = self.od.get(0x6072) / 1000.0 * self.od.get(0x6076) / 1000.0
        return motor_nm * self.hw.gear_ratio * 2.0 * math.pi * self.hw.joint_rev_per_unit

    def _compute_interpolation_period_s(self) -> float:
        return self.od.get(0x60C2, 1) * 10.0 ** self.od.get(0x60C2, 2)

    # ------------------------------------------------------------------ frames in

    def rx_cob_ids(self) -> dict[int, str]:
        ids = {p.SDO_RX + self.node_id: "sdo"}
        for pd in self.rpdos:
            ids[pd.cob_id] = "rpdo"
        return ids

    def handle_nmt(self, data: bytes, now: float) -> None:
        if len(data) != 2:
            self.malformed += 1
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        was_op = self.nmt is p.NmtState.OPERATIONAL
        if cmd == p.NmtCommand.START:
            self.nmt = p.NmtState.OPERATIONAL
        elif cmd == p.NmtCommand.STOP:
            self.nmt = p.NmtState.STOPPED
        elif cmd == p.NmtCommand.PRE_OPERATIONAL:
            self.nmt = p.NmtState.PRE_OPERATIONAL
        elif cmd == p.NmtCommand.RESET_NODE:
            self._abort_connection(now, "NMT reset node")
            self.od.reset_application()
            self._cache = None
            self.state = State.NOT_READY_TO_SWITCH_ON
            self._power_off(now, brake_now=False)
            self._set_state(State.SWITCH_ON_DISABLED, now)
            self._boot(now)
            return
        elif cmd == p.NmtCommand.RESET_COMMUNICATION:
            if was_op:
                self._abort_connection(now, "NMT reset communication")
            self.od.reset_communication()
            self._boot(now)
            return
        else:
            self.malformed += 1
            return
        self.events.append((now, f"nmt {self.nmt.name}"))
        if was_op and self.nmt is not p.NmtState.OPERATIONAL:
            self._abort_connection(now, f"NMT {self.nmt.name}")

    def handle_heartbeat(self, producer: int, data: bytes, now: float) -> None:
        if len(data) != 1:
            return
        for sub in range(1, self.od.get(0x1016, 0) + 1):
            v = self.od.get(0x1016, sub)
            if (v >> 16) & 0x7F == producer and v & 0xFFFF:
                self._consumers[sub] = now  # the first heartbeat arms the consumer (CiA 301 7.2.8.3.2.2)
                self.last_master_heartbeat_s = now

    def handle_sdo(self, data: bytes, now: float) -> None:
        if len(data) != 8:
            self.malformed += 1
            return
        head = data[0]
        cs = head >> 5
        index, sub = struct.unpack_from("<HB", data, 1)
        sess = self._sdo_session
        if cs == p.CS_ABORT:
            self._sdo_session = None
            return
        if cs == p.CCS_DOWNLOAD_SEGMENT and sess and sess[0] == "down":
            self._download_segment(data, sess, now)
            return
        if cs == p.CCS_UPLOAD_SEGMENT and sess and sess[0] == "up":
            self._upload_segment(data, sess)
            return
        self._sdo_session = None
        if cs == p.CCS_UPLOAD_INITIATE:
            r = self.od.read(index, sub)
            if isinstance(r, int):
                self._sdo(p.sdo_abort(index, sub, r))
            elif len(r) <= 4:
                n = 4 - len(r)
                self._sdo(struct.pack("<BHB", (p.SCS_UPLOAD_INITIATE << 5) | (n << 2) | 3, index, sub) + r + bytes(n))
            else:
                self._sdo_session = ("up", index, sub, r, 0, 0)
                self._sdo(struct.pack("<BHBI", (p.SCS_UPLOAD_INITIATE << 5) | 1, index, sub, len(r)))
            return
        if cs == p.CCS_DOWNLOAD_INITIATE:
            expedited, sized = bool(head & 2), bool(head & 1)
            if expedited:
                n = (head >> 2) & 3 if sized else 0
                self._finish_download(index, sub, bytes(data[4 : 8 - n]), now)
            else:
                size = struct.unpack_from("<I", data, 4)[0] if sized else None
                self._sdo_session = ("down", index, sub, bytearray(), 0, size)
                self._sdo(struct.pack("<BHB", p.SCS_DOWNLOAD_INITIATE << 5, index, sub) + bytes(4))
            return
        self._sdo(p.sdo_abort(index, sub, p.ABORT_COMMAND))

    def _download_segment(self, data: bytes, sess: tuple, now: float) -> None:
        _, index, sub, buf, toggle, size = sess
        head = data[0]
        if (head >> 4) & 1 != toggle:
            self._sdo_session = None
            self._sdo(p.sdo_abort(index, sub, p.ABORT_TOGGLE))
            return
        n = (head >> 1) & 7
        buf += data[1 : 8 - n]
        self._sdo(bytes([(p.SCS_DOWNLOAD_SEGMENT << 5) | (toggle << 4)]) + bytes(7))
        if head & 1:
            self._sdo_session = None
            if size is not None and size != len(buf):
                self._sdo(p.sdo_abort(index, sub, p.ABORT_LENGTH))
                return
            # the last segment's confirmation is the response; an error is reported as an abort after it
            code = self.od.write(index, sub, bytes(buf), self._write_hook)
            if code:
                self._sdo(p.sdo_abort(index, sub, code))
            else:
                self._after_write(index, sub, now)
        else:
            self._sdo_session = ("down", index, sub, buf, toggle ^ 1, size)

    def _upload_segment(self, data: bytes, sess: tuple) -> None:
        _, index, sub, payload, toggle, offset = sess
        if (data[0] >> 4) & 1 != toggle:
            self._sdo_session = None
            self._sdo(p.sdo_abort(index, sub, p.ABORT_TOGGLE))
            return
        chunk = payload[offset : offset + 7]
        last = offset + 7 >= len(payload)
        n = 7 - len(chunk)
        self._sdo(bytes([(p.SCS_UPLOAD_SEGMENT << 5) | (toggle << 4) | (n << 1) | int(last)]) + chunk + bytes(n))
        self._sdo_session = None if last else ("up", index, sub, payload, toggle ^ 1, offset + 7)

    def _finish_download(self, index: int, sub: int, payload: bytes, now: float) -> None:
        code = self.od.write(index, sub, payload, self._write_hook)
        if code:
            self._sdo(p.sdo_abort(index, sub, code))
            return
        self._after_write(index, sub, now)
        self._sdo(struct.pack("<BHB", p.SCS_DOWNLOAD_INITIATE << 5, index, sub) + bytes(4))

    def handle_rpdo(self, cob_id: int, data: bytes, now: float) -> None:
        if self.nmt is not p.NmtState.OPERATIONAL:
            return
        for pd in self.rpdos:
            if pd.cob_id != cob_id:
                continue
            if len(data) < pd.struct.size:  # CiA 301 7.2.2.2: too short -> EMCY, not processed
                self.pdo_length_errors += 1
                self._emcy(EMCY_PDO_LENGTH, now)
                return
            values = pd.struct.unpack_from(data)
            if pd.ttype <= 240:
                pd.pending = values
            else:
                self._apply_rpdo(pd, values, now)
            return

    def handle_sync(self, now: float, stamp: float | None = None, respond: bool = True) -> None:
        """``stamp``: the frame's receive timestamp (the interval check uses it, so a twin that drains several
        SYNCs in one late step still sees their real spacing). ``respond=False`` for a SYNC that a later one in
        the same drained batch follows: the RPDOs are latched and counted as usual, but no actual values are
        sampled and no TPDO is sent (the physics has not moved between the two: it would repeat the same data)."""
        if self.nmt is not p.NmtState.OPERATIONAL:
            return
        t = now if stamp is None else stamp
        if self._last_sync_stamp is not None:
            self._sync_intervals.append(t - self._last_sync_stamp)
        self._last_sync_stamp = t
        self.last_sync_s = now
        for pd in self.rpdos:
            if pd.pending is not None:
                values, pd.pending = pd.pending, None
                self._apply_rpdo(pd, values, now)
        if self.state is State.OPERATION_ENABLED and self.phase == "follow":
            self._check_sync_period(now)
        if respond:
            self._sample_actuals()
        for pd in self.tpdos:
            if pd.ttype == 0 or pd.ttype > 240:
                continue
            pd.sync_count += 1
            if pd.sync_count >= pd.ttype:
                pd.sync_count = 0
                if respond:
                    self._send_tpdo(pd, now)

    # ------------------------------------------------------------------ time

    def _params(self) -> tuple:
        """Per-step parameters from the OD, recomputed only after an SDO write or a reset: heartbeat period,
        consumer times, SYNC period, brake delay, peak force, and the unit scales."""
        if self._cache is None:
            od = self.od
            consumers = {s: (od.get(0x1016, s) & 0xFFFF) / 1000.0 for s in range(1, od.get(0x1016, 0) + 1)}
            self._cache = (
                od.get(0x1017) / 1000.0,
                consumers,
                od.get(0x1006) * 1e-6,
                od.get(0x2011) / 1000.0 if od.has(0x2011) else 0.0,
                self.peak_force(),
                self._compute_user_per_increment(),
                self._compute_inc_per_joint(),
                self._compute_velocity_user_per_joint(),
                self._compute_interpolation_period_s(),
                od.get(0x6065),
                od.get(0x6066) / 1000.0,
                od.get(0x6060),
            )
        return self._cache

    def _user_per_increment(self) -> float:
        return self._params()[5]

    def _inc_per_joint(self) -> float:
        return self._params()[6]

    def _velocity_user_per_joint(self) -> float:
        return self._params()[7]

    def _interpolation_period_s(self) -> float:
        return self._params()[8]

    def tick(self, now: float) -> None:
        prm = self._cache or self._params()
        hb_s, consumers, cycle_s = prm[0], prm[1], prm[2]
        if hb_s and not self.heartbeat_stopped and self.nmt is not p.NmtState.BOOT_UP:
            if self._hb_last_s is None or now - self._hb_last_s >= hb_s:
                self._hb_last_s = now
                self.outbox.append((p.HEARTBEAT + self.node_id, bytes([self.nmt])))
        if self._consumers:
            expired = [
                s for s, last in self._consumers.items()
                if last is not None and consumers.get(s, 0.0) > 0 and now - last > consumers[s]
            ]
            for sub in expired:
                self._consumers[sub] = None
                self.events.append((now, "heartbeat consumer timeout"))
                self._emcy(EMCY_HEARTBEAT, now)
                self._abort_connection(now, "heartbeat consumer timeout")
        if (
            cycle_s
            and self.state is State.OPERATION_ENABLED
            and self.last_sync_s is not None
            and now - self.last_sync_s > _SYNC_LOST_PERIODS * cycle_s
        ):
            self.events.append((now, "SYNC lost"))
            self._fault(EMCY_SYNC_LOST, now)
        if self.phase != "off":
            self._run_phase(now)
        if self.state is State.FAULT_REACTION_ACTIVE and self.phase == "off":
            if self._fault_since_s is not None and now - self._fault_since_s >= _FAULT_REACTION_MIN_S:
                self._set_state(State.FAULT, now)  # transition 14
        if self._event_tpdos and self.nmt is p.NmtState.OPERATIONAL:
            self._sample_actuals()
            for pd in self._event_tpdos:
                data = pd.struct.pack(*(e.value for e in pd.entries))
                due = pd.timer_s and now - pd.last_sent_s >= pd.timer_s
                if (data != pd.last_data or due) and now - pd.last_sent_s >= pd.inhibit_s:
                    self._send_tpdo(pd, now)

    def update_actual(self, q: float, dq: float, tau: float) -> None:
        self.q, self.dq, self.tau = q, dq, tau

    def motor_command(self, now: float) -> tuple:
        """For the physics step: ("pos", q, dq_ff, force), ("vel", dq, force), ("free",), ("brake", q, force)."""
        force = self._params()[4]
        if self.jammed_at is not None:
            return ("brake", self.jammed_at, 1e6)
        if self.brake_applied:
            return ("brake", self.brake_position, _BRAKE_TORQUE_FACTOR * max(force, self.limits.effort))
        if self.phase in ("off", "coast"):
            return ("free",)
        if self.phase == "follow" and self.mode == MODE_CSV:
            return ("vel", self.velocity_target, force)
        if self.phase == "follow" and self.mode == MODE_CSP:
            return ("pos", self.demand_q, self.demand_v, force)
        if self.limits.continuous and self.phase == "hold":
            return ("vel", 0.0, force)
        return ("pos", self.demand_q, self.demand_v, force)

    # ------------------------------------------------------------------ fault injection

    def inject_emcy(self, code: int, now: float, enter_fault: bool = True) -> None:
        if enter_fault and code:
            self._fault(code, now)
        else:
            self._emcy(code, now, register=0)  # a warning: the drive is not in an error state

    # ------------------------------------------------------------------ internals: motion

    @property
    def mode(self) -> int:
        return self._params()[11]

    def _interpolated(self, now: float) -> tuple[float, float]:
        period = max(self._interpolation_period_s(), 1e-4)
        alpha = (now - self._interp_t0) / period
        if alpha >= 1.0:
            return self._interp_to, 0.0
        span = self._interp_to - self._interp_from
        return self._interp_from + max(alpha, 0.0) * span, span / period

    def _new_position_target(self, user: int, now: float) -> None:
        lo, hi = self.od.get(0x607D, 1), self.od.get(0x607D, 2)
        self.limit_active = False
        if lo < hi and not lo <= user <= hi:
            user = min(max(user, lo), hi)
            self.limit_active = True
        q_now = self._interpolated(now)[0]
        self._interp_from, self._interp_to, self._interp_t0 = q_now, self.position_joint(user), now

    def _check_sync_period(self, now: float) -> None:
        if self.mode != MODE_CSP or len(self._sync_intervals) < _SYNC_WINDOW:
            return
        median = sorted(self._sync_intervals)[_SYNC_WINDOW // 2]
        mean = sum(self._sync_intervals) / len(self._sync_intervals)
        t_ip = self._interpolation_period_s()
        lo, hi = t_ip / self.sync_period_factor, self.sync_period_factor * t_ip
        # both out of range: a late master's catch-up burst moves only the median, a stall only the mean
        if not (lo <= median <= hi or lo <= mean <= hi):
            self.events.append(
                (now, f"SYNC interval median {1000 * median:.2f} ms, mean {1000 * mean:.2f} ms vs 0x60C2 "
                      f"{1000 * t_ip:.2f} ms")
            )
            self._fault(EMCY_SYNC_PERIOD, now)

    def _check_following_error(self, now: float) -> None:
        prm = self._params()
        window = prm[9]
        if self.phase != "follow" or prm[11] != MODE_CSP or window == 0xFFFFFFFF:
            self._fe_since_s = None
            return
        err = abs((self.demand_q - self.q) * prm[5] * prm[6])  # position units between demand and actual
        if err <= window:
            self._fe_since_s = None
            self.following_error = False
            return
        if self._fe_since_s is None:
            self._fe_since_s = now
            self.events.append((now, f"following error {err:.0f} > window {window}"))
        if now - self._fe_since_s > prm[10]:
            self.following_error = True
            self._fault(EMCY_FOLLOWING_ERROR, now)

    def _start_ramp(self, decel_user: int, now: float, then: State | None) -> None:
        self.phase = "ramp"
        self._phase_since_s = now
        self._after_stop = then
        self._ramp_decel = max(self._accel_joint(decel_user), 1e-6)
        self.demand_q = self.q if self.mode != MODE_CSP else self._interpolated(now)[0]
        self.demand_v = self.dq
        self.last_ramp = {"t0": now, "q0": self.demand_q, "v0": self.demand_v, "decel": self._ramp_decel}

    def _coast(self, now: float, then: State | None = None) -> None:
        self.phase = "coast"
        self._phase_since_s = now
        self._after_stop = then

    def _power_off(self, now: float, brake_now: bool) -> None:
        self.phase = "off"
        if brake_now or not self.brake_applied:
            self.brake_applied = True
            self.brake_position = self.q
        self._phase_since_s = now

    def _run_phase(self, now: float) -> None:
        dt = self.dt_s
        delay = self._params()[3]
        if self.phase == "follow":
            if self._params()[11] == MODE_CSP:
                self.demand_q, self.demand_v = self._interpolated(now)
            self._check_following_error(now)
        elif self.phase == "ramp":
            v = self.demand_v
            dv = self._ramp_decel * dt
            v = 0.0 if abs(v) <= dv else v - math.copysign(dv, v)
            self.demand_v = v
            self.demand_q += v * dt
            if v == 0.0:
                self.last_ramp.update(t1=now, q1=self.demand_q)
                self.phase = "closing" if self._after_stop is not None else "hold"
                self._phase_since_s = now
        elif self.phase == "closing" and now - self._phase_since_s >= delay:
            self.brake_applied, self.brake_position = True, self.q
            self._power_off(now, brake_now=False)
            self._finish_stop(now)
        elif self.phase == "coast" and now - self._phase_since_s >= delay:
            self._power_off(now, brake_now=True)
            self._finish_stop(now)

    def _finish_stop(self, now: float) -> None:
        then, self._after_stop = self._after_stop, None
        if then is not None and then is not self.state:
            self._set_state(then, now)

    # ------------------------------------------------------------------ internals: state machine

    def _apply_rpdo(self, pd: _Pdo, values: tuple[int, ...], now: float) -> None:
        cw = None
        target_pos = None
        for e, v in zip(pd.entries, values, strict=True):
            e.value = v
            key = (e.obj.index, e.obj.sub)
            if key == (0x6040, 0):
                cw = v
            elif key == (0x607A, 0):
                target_pos = v
            elif key == (0x60FF, 0):
                self._new_velocity_target(v)
            else:
                self._cache = None  # another mapped object (e.g. 0x6060): parameters may change
        if cw is not None:
            self._apply_controlword(cw, now)
        if target_pos is not None and self.phase == "follow" and self.mode == MODE_CSP:
            self._new_position_target(target_pos, now)

    def _new_velocity_target(self, user: int) -> None:
        v = user / self._velocity_user_per_joint()
        vmax = self._max_speed_joint()
        self.limit_active = abs(v) > vmax
        self.velocity_target = min(max(v, -vmax), vmax) if self.phase == "follow" else 0.0

    def _homing_edge(self, cw: int, prev: int, now: float) -> None:
        """Homing mode (6): a rising bit 4 while OPERATION ENABLED runs 0x6098. Methods 35 and 37 (CiA 402-2
        6.7.2: homing on the current position): the current position becomes 0x607C, the joint is referenced."""
        if self.mode != MODE_HOMING or self.state is not State.OPERATION_ENABLED:
            return
        if not (cw & cia402.CW_HOMING_START and not prev & cia402.CW_HOMING_START):
            return
        method = self.od.get(0x6098)
        if method not in (35, 37):
            self.events.append((now, f"homing method {method} not supported"))
            self._homing = "error"
            return
        want_inc = self.od.get(0x607C) / self._user_per_increment()
        self.raw_offset = want_inc - self._inc_per_joint() * self.q
        self.referenced = True
        self._homing = "attained"
        self.events.append((now, f"homing attained (method {method})"))

    def _apply_controlword(self, cw: int, now: float) -> None:
        prev, self.prev_controlword = self.prev_controlword, cw
        self._homing_edge(cw, prev, now)
        new, transition = cia402.next_state(self.state, cw, prev, self.od.get(0x605A))
        if self.refuse_enable and self.state is State.SWITCH_ON_DISABLED:
            return  # e.g. the safe torque off input is open
        if new is State.OPERATION_ENABLED and self.state is not State.OPERATION_ENABLED:
            if self.mode not in (MODE_CSP, MODE_CSV, MODE_HOMING):
                self.events.append((now, f"enable refused (mode {self.mode})"))
                return
        if transition is None:
            return
        if transition == 15:
            self.od.set(0x603F, 0, 0)
            self.od.set(0x1001, 0, 0)
            self.following_error = False
            self.outbox.append((p.EMCY + self.node_id, p.emcy_frame(0, 0)))  # error reset
        self._set_state(new, now)
        self._power_for_transition(transition, now)

    def _power_for_transition(self, transition: int, now: float) -> None:
        od = self.od
        if transition in (4, 34, 16):
            self.brake_applied = False
            self.phase = "follow"
            self.demand_q, self.demand_v = self.q, 0.0
            self._interp_from = self._interp_to = self.q
            self._interp_t0 = now
            self.velocity_target = 0.0
            self._fe_since_s = None
            self._sync_intervals.clear()
            return
        if transition == 11:  # quick stop: the state stays QUICK STOP ACTIVE during the ramp
            option = od.get(0x605A)
            then = State.SWITCH_ON_DISABLED if option in (1, 2, 3) else None
            if option == 0:
                self._coast(now, State.SWITCH_ON_DISABLED)
            elif option in (1, 5):
                self._start_ramp(od.get(0x6084), now, then)
            else:
                self._start_ramp(od.get(0x6085), now, then)
            return
        if self.phase not in ("follow", "ramp", "hold"):
            return
        if transition == 8 and od.get(0x605B) == 1 or transition == 5 and od.get(0x605C) == 1:
            self._start_ramp(od.get(0x6084), now, self.state)
        elif transition in (5, 8, 9, 12):
            self._coast(now)

    def _set_state(self, new: State, now: float) -> None:
        if new is self.state:
            return
        self.state = new
        self.events.append((now, f"state {new.value}"))

    def _fault(self, code: int, now: float) -> None:
        self._emcy(code, now)
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return
        was_moving = self.phase in ("follow", "ramp", "hold")
        self._fault_since_s = now
        self._set_state(State.FAULT_REACTION_ACTIVE, now)  # transition 13
        option = self.od.get(0x605E)
        if not was_moving:
            self._power_off(now, brake_now=False)
        elif option == 1:
            self._start_ramp(self.od.get(0x6084), now, State.FAULT)
        elif option == 2:
            self._start_ramp(self.od.get(0x6085), now, State.FAULT)
        else:
            self._coast(now, State.FAULT)

    def _abort_connection(self, now: float, why: str) -> None:
        """CiA 402-2 0x6007 abort connection option code."""
        option = self.od.get(0x6007) if self.od.has(0x6007) else 1
        self.events.append((now, f"abort connection ({why}): option {option}"))
        if option == 1:
            self._fault(EMCY_HEARTBEAT, now)
        elif option in (2, 3):
            cw = 0x0000 if option == 2 else 0x0002
            new, transition = cia402.next_state(self.state, cw, self.prev_controlword, self.od.get(0x605A))
            if transition is not None:
                self._set_state(new, now)
                self._power_for_transition(transition, now)

    def _sample_actuals(self) -> None:
        od = self.od
        sw = cia402.statusword(self.state)
        if self.brake_applied:
            sw |= cia402.SW_BRAKE_APPLIED
        if self.limit_active:
            sw |= cia402.SW_INTERNAL_LIMIT
        if self.following_error:
            sw |= cia402.SW_OP_SPECIFIC_13
        if self.phase == "follow" and self.mode != MODE_HOMING:
            sw |= cia402.SW_OP_SPECIFIC_12
        elif self.mode == MODE_HOMING and self._homing == "attained":
            sw |= cia402.SW_OP_SPECIFIC_12 | cia402.SW_TARGET_REACHED
        elif self.mode == MODE_HOMING and self._homing == "error":
            sw |= cia402.SW_OP_SPECIFIC_13
        if self.phase in ("off", "hold", "follow") and abs(self.dq) < 1e-3:
            sw |= cia402.SW_TARGET_REACHED
        od.set(0x6041, 0, sw)
        od.set(0x6064, 0, _wrap32(round(self.position_user(self.q))))
        od.set(0x606C, 0, _clamp32(round(self.dq * self._velocity_user_per_joint())))
        rated = od.get(0x6076) / 1000.0
        motor_nm = self.tau / (self.hw.gear_ratio * 2.0 * math.pi * self.hw.joint_rev_per_unit)
        if rated:
            od.set(0x6077, 0, max(-32768, min(32767, round(1000.0 * motor_nm / rated))))
        od.set(0x6061, 0, self.mode)
        if od.has(0x2010):
            od.set(0x2010, 0, int(self.referenced))

    def _send_tpdo(self, pd: _Pdo, now: float) -> None:
        data = pd.struct.pack(*(e.value for e in pd.entries))
        pd.last_data, pd.last_sent_s = data, now
        self.outbox.append((pd.cob_id, data))

    def _emcy(self, code: int, now: float, register: int | None = None) -> None:
        reg = p.error_register_for(code) if register is None else register
        self.od.set(0x603F, 0, code)
        self.od.set(0x1001, 0, reg)
        if self.nmt is not p.NmtState.STOPPED:
            self.outbox.append((p.EMCY + self.node_id, p.emcy_frame(code, reg)))
        self.events.append((now, f"emcy 0x{code:04X}"))

    def restart_sync_timing(self) -> None:
        """Forget the SYNC spacing seen so far (the twin's time source changed: lockstep)."""
        self._last_sync_stamp = None
        self._sync_intervals.clear()

    def _boot(self, now: float) -> None:
        if self.od.has(0x2010):
            self.od.set(0x2010, 0, int(self.referenced))
        self.nmt = p.NmtState.PRE_OPERATIONAL
        self._consumers = {}
        self._hb_last_s = now
        self._sdo_session = None
        self.last_sync_s = None
        self._last_sync_stamp = None
        self._sync_intervals.clear()
        self._compile_pdos()
        self.outbox.append((p.HEARTBEAT + self.node_id, bytes([p.NmtState.BOOT_UP])))
        self.events.append((now, "boot-up"))

    def _sdo(self, payload: bytes) -> None:
        self.outbox.append((p.SDO_TX + self.node_id, payload))

    # ------------------------------------------------------------------ internals: SDO write rules

    def _write_hook(self, index: int, sub: int, value: int | bytes) -> int:
        if isinstance(value, bytes):
            return 0
        od = self.od
        if index == 0x6060:
            return 0 if value in (0, MODE_HOMING, MODE_CSP, MODE_CSV) else p.ABORT_VALUE
        if index == 0x6007:
            return 0 if 0 <= value <= 3 else p.ABORT_VALUE
        if index == 0x605A:
            return 0 if value in (0, 1, 2, 3, 5, 6, 7, 8) else p.ABORT_VALUE
        if index in (0x605B, 0x605C):
            return 0 if value in (0, 1) else p.ABORT_VALUE
        if index == 0x605E:
            return 0 if value in (0, 1, 2) else p.ABORT_VALUE
        if index == 0x60A9:
            prefix = struct.unpack("b", bytes([value >> 24]))[0]
            return 0 if value & 0xFFFFFF == RPM_UNIT and -2 <= prefix <= 0 else p.ABORT_VALUE
        if index in (0x6091, 0x6092, 0x608F) and value == 0:
            return p.ABORT_VALUE_LOW
        if index == 0x60C2 and sub == 2 and not -6 <= value <= 0:
            return p.ABORT_VALUE
        if index in (0x6085, 0x6084) and value == 0:
            return p.ABORT_VALUE_LOW
        comm = _pdo_comm(index)
        if comm is not None:
            rpdo, mapping = comm
            if sub == 1:
                current = od.get(index, 1)
                if value & p.COB_EXTENDED or value & 0x1FFF_F800:
                    return p.ABORT_VALUE  # 29-bit identifiers not supported
                if not rpdo and not value & p.COB_NO_RTR:
                    return p.ABORT_VALUE  # this drive does not answer remote frames: bit 30 must stay set
                both_valid = not current & p.COB_INVALID and not value & p.COB_INVALID
                if both_valid and (current & 0x7FF) != (value & 0x7FF):
                    return p.ABORT_VALUE  # the id of a valid PDO changes only while it is invalid
                if not value & p.COB_INVALID:
                    return self._check_mapping(rpdo, mapping, od.get(mapping, 0))
            elif sub == 2 and not (0 <= value <= 240 or value in (254, 255)):
                return p.ABORT_VALUE
            return 0
        m = _pdo_mapping(index)
        if m is not None:
            rpdo, comm_index = m
            if not od.get(comm_index, 1) & p.COB_INVALID:
                return p.ABORT_STATE  # mapping changes only while the PDO is invalid (CiA 301 7.2.2.2)
            if sub == 0:
                return p.ABORT_VALUE if value > 8 else self._check_mapping(rpdo, index, value)
            if od.get(index, 0) != 0:
                return p.ABORT_STATE  # sub-index 0 must be 0 while the entries change
            r = od.mappable(value, rpdo)
            return r if isinstance(r, int) else 0
        e = od.entries.get((index, sub))
        if e is not None and not in_range(e.kind, value):
            return p.ABORT_VALUE
        return 0

    def _check_mapping(self, rpdo: bool, mapping_index: int, count: int) -> int:
        bits = 0
        for s in range(1, count + 1):
            r = self.od.mappable(self.od.get(mapping_index, s), rpdo)
            if isinstance(r, int):
                return r
            bits += self.od.get(mapping_index, s) & 0xFF
        return p.ABORT_PDO_LENGTH if bits > 64 else 0

    def _after_write(self, index: int, sub: int, now: float) -> None:
        self._cache = None
        if (index, sub) in self.quirks:
            self.od.set(index, sub, self.quirks[(index, sub)])
        if index == 0x6040:
            self._apply_controlword(self.od.get(index), now)
        elif index == 0x1017:
            self._hb_last_s = now
        elif index == 0x1016:
            self._consumers.pop(sub, None)
        elif index == 0x6060:
            self.od.set(0x6061, 0, self.od.get(0x6060))
            self._homing = None
            self.demand_q, self.demand_v = self.q, 0.0  # a new mode starts from where the joint is
            self._interp_from = self._interp_to = self.q
            self._interp_t0 = now
        if _pdo_comm(index) is not None or _pdo_mapping(index) is not None:
            self._compile_pdos()

    def _compile_pdos(self) -> None:
        od = self.od
        self.rpdos, self.tpdos = [], []
        for n in range(4):
            for comm, mapping, out, rpdo in (
                (0x1400 + n, 0x1600 + n, self.rpdos, True),
                (0x1800 + n, 0x1A00 + n, self.tpdos, False),
            ):
                if (comm, 1) not in od or od.get(comm, 1) & p.COB_INVALID:
                    continue
                entries = []
                for s in range(1, od.get(mapping, 0) + 1):
                    r = od.mappable(od.get(mapping, s), rpdo)
                    if not isinstance(r, int):
                        entries.append(r)
                if not entries:
                    continue
                inhibit = od.get(comm, 3) if (comm, 3) in od else 0
                timer = od.get(comm, 5) if (comm, 5) in od else 0
                out.append(_Pdo(n + 1, od.get(comm, 1) & 0x7FF, entries, od.get(comm, 2), inhibit, timer))
        self._event_tpdos = [pd for pd in self.tpdos if pd.ttype >= 254]
        self._cache = None
        self.rx_version += 1


def _pdo_comm(index: int) -> tuple[bool, int] | None:
    """(is RPDO, mapping parameter index) for a PDO communication parameter index."""
    if 0x1400 <= index < 0x1404:
        return True, 0x1600 + index - 0x1400
    if 0x1800 <= index < 0x1804:
        return False, 0x1A00 + index - 0x1800
    return None


def _pdo_mapping(index: int) -> tuple[bool, int] | None:
    if 0x1600 <= index < 0x1604:
        return True, 0x1400 + index - 0x1600
    if 0x1A00 <= index < 0x1A04:
        return False, 0x1800 + index - 0x1A00
    return None


def _wrap32(v: int) -> int:
    return (v + 2**31) % 2**32 - 2**31


def _clamp32(v: int) -> int:
    return max(-(2**31), min(2**31 - 1, v))
