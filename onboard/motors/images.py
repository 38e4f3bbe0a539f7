"""The master's image of each drive and each bus: what it last heard and what it is doing with them."""

from __future__ import annotations

import threading
from typing import Any

import can
import canopen

from onboard.motors import cia301, pdo
from onboard.motors.bringup import DriveReport
from onboard.motors.cia301 import NmtState
from onboard.motors.cia402 import Cia402State
from onboard.motors.config import NodeConfig
from onboard.motors.feedback import FrameCounters
from onboard.motors.sdo_client import DriveSdo
from onboard.motors.timing import PeriodicSync
from onboard.motors.units import DriveUnits

_S = Cia402State


class DriveImage:
    """Master-side image of one drive."""

    def __init__(self, joint: str, index: int, cfg: NodeConfig, od: canopen.ObjectDictionary, brake_bit: int):
        self.joint, self.index, self.bus, self.cfg, self.od = joint, index, cfg.bus, cfg, od
        self.node_id = cfg.node_id
        self.layout = pdo.LAYOUTS[cfg.mode]
        self.csp = cfg.mode == "csp"
        self.brake_mask = (1 << brake_bit) if brake_bit >= 0 else 0
        self.units: DriveUnits | None = None
        self.report: DriveReport | None = None
        self.sdo: DriveSdo | None = None
        self.rpdo = can.Message(
            arbitration_id=cia301.RPDO_BASE[0] + cfg.node_id,
            is_extended_id=False,
            data=bytearray(self.layout.rpdo_struct.size),
        )
        self.state = _S.UNKNOWN
        self.statusword = 0
        self.nmt = NmtState.UNKNOWN
        self.last_heartbeat_s: float | None = None
        self.tpdo_count = 0
        self.missed_cycles = 0
        self.value_raw = 0  # position (csp) or velocity (csv) actual, drive units
        self.torque_permille = 0
        self.sample_sync_s: float | None = None
        self.hold_raw = 0
        self.target_raw = 0
        self.reset_edge = False
        self.recovering_since_s: float | None = None
        self.last_emcy: Any = None
        self.booted = False
        # recovery of a rebooted drive: reconfigured in a worker thread, started on fault_reset()
        self.reconfig: threading.Thread | None = None
        self.reconfig_error: BaseException | None = None
        self.needs_start = False
        self.start_when_configured = False  # fault_reset() came while the reconfiguration still ran
        # homing on request: None, "mode" (0x6060 = 6 being set), "start" (send bit 4 once enabled),
        # "running", "attained" or "error", "done" (the worker has ended: ``homing_outcome`` is why it failed,
        # empty on success), then back to None once the cycle has applied the outcome (homing.finish_homing)
        self.homing: str | None = None
        self.homing_outcome = ""
        self.homing_thread: threading.Thread | None = None
        self.homing_cycle = 0

    @property
    def referenced(self) -> bool:
        return self.cfg.referencing == "none" or self.report is None or self.report.referenced is not False

    @property
    def name(self) -> str:
        return f"CAN node {self.node_id} ({self.joint}) on bus {self.bus}"


class BusImage:
    def __init__(self, name: str, bus: can.BusABC, owned: bool, interface: str, channel: str, bitrate: int):
        self.name, self.bus, self.owned = name, bus, owned
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.nodes: list[DriveImage] = []
        self.dispatch: dict[int, tuple[int, DriveImage]] = {}
        self.sync = can.Message(arbitration_id=cia301.SYNC_COB_ID, is_extended_id=False, data=b"")
        self.counters = FrameCounters()
        self.last_sync_s: float | None = None
        self.tx_failed_cycles = 0
        self.tx_failed_now = False
        self.sync_source = "loop"
        self.periodic: PeriodicSync | None = None
        self.send_lock = threading.Lock()
