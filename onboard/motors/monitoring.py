"""Receive and monitoring of the master: drain the buses, decode, and latch or report what is wrong.

Receive is a non-blocking drain, ``bus.recv(timeout=0)`` until empty, in the caller's thread, rather than a
``can.Notifier``: the loop is the only reader and writer of drive state, so there are no locks, no per-frame
thread hand-off and the work per cycle is bounded by the frames that actually arrived. SDO answers go to the
drive's SDO client (whose transfer blocks in a worker thread during bring-up or reconfiguration).

Classification (CiA 301 7.2.7, 7.5.2.2): an EMCY whose error register has bit 0 (generic error) set is an
error: latched for that drive (FOLLOWING_ERROR for 0x8611, EMCY otherwise), and the master quick-stops all
drives; an EMCY without it (and the statusword warning bit 7) is a warning: reported, nothing stops. Error
frames: bus-off latches BUS_OFF and the bus is re-opened (when this master opened it); error-passive is a
warning. A boot-up while running is DRIVE_REBOOTED: the drive is reconfigured in the background and
re-enabled only on an explicit fault reset.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import can
from canopen.emcy import EMCY_STRUCT, EmcyError

from onboard.motors import cia301
from onboard.motors import emcy as emcy_text
from onboard.motors.cia301 import NmtState
from onboard.motors.cia402 import SW_FOLLOWING_ERROR, SW_WARNING, Cia402State, state_from_statusword
from onboard.motors.faults import FaultReason
from onboard.motors.virtual_bus import open_bus

if TYPE_CHECKING:
    from onboard.motors.master import BusImage, DriveImage, DriveMaster

_TPDO, _HEARTBEAT, _EMCY, _SDO = range(4)
_MAX_DRAIN_FRAMES = 4096  # per bus and cycle: a flooding bus cannot keep the loop in the drain
_TX_FAIL_CYCLES = 3  # consecutive cycles with failed sends before BUS_TX_FAILED
# SocketCAN error frame classes (linux/can/error.h), in the arbitration id of an error frame
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10  # data[1]
CAN_ERR_CRTL_TX_PASSIVE = 0x20
EMCY_FOLLOWING_ERROR = 0x8611
_S = Cia402State


class Emcy:
    """A decoded EMCY (``canopen.emcy.EmcyError``) with its classification."""

    def __init__(self, e: EmcyError) -> None:
        self.code, self.register, self.data = e.code, e.register, e.data

    @property
    def is_error(self) -> bool:
        return bool(self.register & 0x01)

    @property
    def description(self) -> str:
        return (
            f"EMCY 0x{self.code:04X} ({emcy_text.describe_code(self.code)}), error register 0x{self.register:02X}"
        )


def decode_emcy(data: bytes | bytearray, timestamp: float) -> Emcy | None:
    if len(data) != EMCY_STRUCT.size:
        return None
    code, register, vendor = EMCY_STRUCT.unpack(bytes(data))
    return Emcy(EmcyError(code, register, vendor, timestamp))


class Monitor:
    def __init__(self, master: DriveMaster) -> None:
        self.m = master
        for b in master._buses.values():
            for node in b.nodes:
                nid = node.node_id
                b.dispatch[cia301.TPDO_BASE[0] + nid] = (_TPDO, node)
                b.dispatch[cia301.HEARTBEAT_BASE + nid] = (_HEARTBEAT, node)
                b.dispatch[cia301.EMCY_BASE + nid] = (_EMCY, node)
                b.dispatch[cia301.SDO_TX_BASE + nid] = (_SDO, node)

    # ------------------------------------------------------------------ receive

    def drain(self, b: BusImage, now: float) -> None:
        m, c = self.m, b.counters
        reopen = False
        for _ in range(_MAX_DRAIN_FRAMES):
            try:
                msg = b.bus.recv(timeout=0.0)
            except can.CanError:
                c.error_frames += 1
                break
            if msg is None:
                break
            c.rx_frames += 1
            c.rx_bytes += len(msg.data)
            if m._hook is not None:
                m._call_hook(b.name, "rx", msg)
            if msg.is_error_frame:
                c.error_frames += 1
                reopen |= self._error_frame(b, msg, now)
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
                node.statusword, node.value_raw, node.torque_permille = sw, value, torque
            elif kind == _HEARTBEAT:
                if len(data) != 1 or (data[0] & 0x7F) not in cia301.HEARTBEAT_STATES:
                    c.malformed += 1
                    continue
                state = NmtState(data[0] & 0x7F)
                if state is NmtState.BOOT_UP:
                    if m._armed and node.booted:
                        m._latch(
                            FaultReason.DRIVE_REBOOTED,
                            node,
                            "the drive rebooted (boot-up while running): it is being reconfigured and is "
                            "re-enabled on a fault reset; check its supply",
                            now,
                        )
                        # a TPDO read earlier in this drain was sent before the reboot: its statusword
                        # (OPERATION ENABLED) must not become the rebooted drive's state in check()
                        node.tpdo_count = 0
                        node.state = _S.UNKNOWN
                        m.reconfigure_in_background(node)
                    node.booted = True
                node.nmt = state
                node.last_heartbeat_s = now
            elif kind == _EMCY:
                e = decode_emcy(data, now)
                if e is None:
                    c.malformed += 1
                    continue
                node.last_emcy = e
                if not m._armed or e.code == 0:
                    continue
                if e.is_error:
                    reason = FaultReason.FOLLOWING_ERROR if e.code == EMCY_FOLLOWING_ERROR else FaultReason.EMCY
                    m._latch(reason, node, e.description, now)
                else:
                    m._warn(node, e.description, now)
            else:  # SDO server -> client
                if len(data) != 8:
                    c.malformed += 1
                    continue
                assert node.sdo is not None
                if not node.sdo.on_frame(data, now):
                    c.out_of_order += 1   # an SDO answer nobody asked for: dropped
        if reopen:
            self._reopen(b)

    def _error_frame(self, b: BusImage, msg: can.Message, now: float) -> bool:
        m, c = self.m, b.counters
        cls = msg.arbitration_id
        if cls & CAN_ERR_BUSOFF:
            c.bus_off += 1
            m._latch(
                FaultReason.BUS_OFF,
                None,
                f"{b.channel} went bus-off (error frame 0x{cls:03X}); the bus is re-opened; check wiring, "
                "termination and bitrate, and set 'ip link set <if> type can restart-ms 100'",
                now,
                bus=b.name,
            )
            return True
        passive = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
        if cls & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & passive:
            c.error_passive += 1
            m._warn(None, f"{b.channel} is error-passive (controller flags 0x{msg.data[1]:02X})", now, bus=b.name)
        return False

    def _reopen(self, b: BusImage) -> None:
        if not b.owned:
            return
        try:
            b.bus.shutdown()
            b.bus = open_bus(b.interface, b.channel, b.bitrate)
            b.counters.reopened += 1
        except (can.CanError, OSError) as e:
            self.m._warn(None, f"re-opening {b.channel} failed: {e}", self.m._clock(), bus=b.name)

    # ------------------------------------------------------------------ monitoring

    def check(self, now: float) -> None:
        m = self.m
        period = m.config.cycle_period_s
        for b in m._buses.values():
            if b.tx_failed_cycles >= _TX_FAIL_CYCLES:
                m._latch(
                    FaultReason.BUS_TX_FAILED,
                    None,
                    f"frames could not be sent for {b.tx_failed_cycles} "
                    "cycles; check the CAN cable, termination and that the bus is not bus-off",
                    now,
                    bus=b.name,
                )
            for node in b.nodes:
                self._check_node(b, node, now, period)

    def _check_node(self, b: BusImage, node: DriveImage, now: float, period: float) -> None:
        m = self.m
        i, cfg = node.index, node.cfg
        if node.tpdo_count and node.units is not None:
            node.missed_cycles = 0
            m._fresh[i] = True
            was_warning = bool(m._sw[i] & SW_WARNING)
            m._sw[i] = node.statusword
            node.state = state_from_statusword(node.statusword)
            m._brakes[i] = bool(node.statusword & node.brake_mask) if node.brake_mask else node.state not in (
                _S.OPERATION_ENABLED,
                _S.QUICK_STOP_ACTIVE,
            )
            m._eff[i] = node.torque_permille / 1000.0
            sync_s = b.last_sync_s if b.last_sync_s is not None else now
            u = node.units
            if node.csp:
                pos = u.position_si(node.value_raw)
                if node.sample_sync_s is not None and sync_s > node.sample_sync_s:
                    m._vel[i] = (pos - m._pos[i]) / (sync_s - node.sample_sync_s)
                m._pos[i] = pos
            else:
                vel = u.velocity_si(node.value_raw)
                dt = sync_s - node.sample_sync_s if node.sample_sync_s is not None else 0.0
                m._pos[i] += vel * min(max(dt, 0.0), 10 * period)
                m._vel[i] = vel
            node.sample_sync_s = sync_s
            if node.statusword & SW_WARNING and not was_warning:
                m._warn(node, f"statusword 0x{node.statusword:04X} has the warning bit set", now)
            # bit 12 in mode 6: homing attained (a few cycles after the start: older TPDOs were sampled in CSP)
            if node.homing == "running" and m._cycle - node.homing_cycle >= 3:
                if node.statusword & 0x2000:     # bit 13 in mode 6: homing error (the method failed or is unknown)
                    node.homing = "error"
                elif node.statusword & 0x1000:
                    node.homing = "attained"
            if (
                node.csp
                and node.homing is None
                and node.statusword & SW_FOLLOWING_ERROR
                and node.state is not _S.SWITCH_ON_DISABLED
            ):
                window = m._fe_window.get(node.joint, cfg.following_error_window)
                unit = "m" if cfg.prismatic else "rad"
                m._latch(
                    FaultReason.FOLLOWING_ERROR,
                    node,
                    f"the drive reports a following error (statusword bit 13; window {window:g} {unit} for "
                    f"{1000 * cfg.following_error_time_s:.0f} ms); check for an obstruction or a jammed joint",
                    now,
                )
        elif not node.needs_start:
            m._fresh[i] = False
            node.missed_cycles += 1
            b.counters.missed_tpdo += 1
            if node.missed_cycles >= m.config.pdo_timeout_cycles:
                m._latch(
                    FaultReason.PDO_TIMEOUT,
                    node,
                    f"no TPDO for {node.missed_cycles} cycles "
                    f"({node.missed_cycles * period * 1000:.0f} ms); check the node's NMT state "
                    "and PDO configuration",
                    now,
                )
        node.tpdo_count = 0
        # a rebooted drive being configured again has its vendor heartbeat producer (often off) until the
        # worker writes 0x1017: its consumer time counts again once it is configured (start_if_reconfigured)
        reconfiguring = node.needs_start and node.reconfig is not None and node.reconfig.is_alive()
        if node.last_heartbeat_s is not None and not reconfiguring \
                and now - node.last_heartbeat_s > cfg.heartbeat_timeout_s:
            m._latch(
                FaultReason.HEARTBEAT_LOST,
                node,
                f"no heartbeat for {1000 * (now - node.last_heartbeat_s):.0f} ms (consumer time "
                f"{1000 * cfg.heartbeat_timeout_s:.0f} ms); check power and wiring",
                now,
            )
        if node.needs_start:
            m.start_if_reconfigured(node, now)
            return
        if node.recovering_since_s is None and node.nmt not in (NmtState.OPERATIONAL, NmtState.UNKNOWN):
            m._latch(FaultReason.NMT_STATE, node, f"heartbeat reports {node.nmt.name}, not OPERATIONAL", now)
        if node.state in (_S.FAULT, _S.FAULT_REACTION_ACTIVE) and not node.reset_edge:
            if node.recovering_since_s is None:
                emcy = f" after {node.last_emcy.description}" if node.last_emcy else ""
                m._latch(
                    FaultReason.DRIVE_FAULT,
                    node,
                    f"statusword 0x{node.statusword:04X} reports {node.state.value}{emcy}",
                    now,
                )
        if node.recovering_since_s is not None:
            if node.state is _S.OPERATION_ENABLED:
                node.recovering_since_s = None
                node.hold_raw = node.value_raw if node.csp else 0
                node.target_raw = node.hold_raw
            elif m._want_enabled and not node.start_when_configured and now - node.recovering_since_s > (
                    m._enable_timeout_s if m._enable_timeout_s is not None else m.config.bring_up_timeout_s):
                m._latch(
                    FaultReason.ENABLE_TIMEOUT,
                    node,
                    f"still {node.state.value} {now - node.recovering_since_s:.2f} s after the enable command",
                    now,
                )
                node.recovering_since_s = None
        elif (
            m._want_enabled
            and not m._faults
            and node.state is not _S.OPERATION_ENABLED
            and node.state is not _S.UNKNOWN
        ):
            m._latch(
                FaultReason.DRIVE_LEFT_ENABLED,
                node,
                f"left OPERATION ENABLED on its own, now {node.state.value} (statusword 0x{node.statusword:04X})",
                now,
            )
