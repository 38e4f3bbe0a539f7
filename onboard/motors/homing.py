"""Referencing by homing on request (CiA 402-2 6.7, homing mode 6): 0x6098 method and 0x607C home offset are
set at bring-up; ``start_homing`` switches the drive to mode 6 over SDO in a worker, the cycle sends the rising
edge of controlword bit 4 once the drive is enabled and watches statusword bit 12 (homing attained) and bit 13
(homing error: the worker stops waiting at once); the worker then restores the mode of operation and checks
0x2010 (referenced), and leaves its outcome on the drive image (``homing = "done"``, ``homing_outcome``): the
cycle, not the worker, latches the fault or marks the joint referenced (``finish_homing``), so a cycle's feedback
never mixes a fault list and an enable state read on either side of a worker's write."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from onboard.motors import pdo
from onboard.motors.errors import UnknownJoint
from onboard.motors.faults import FaultReason
from onboard.motors.sdo_client import SdoFailed

if TYPE_CHECKING:
    from onboard.motors.images import DriveImage
    from onboard.motors.master import DriveMaster


def start_homing(m: DriveMaster, joints: Sequence[str] | None = None, timeout_s: float = 10.0) -> bool:
    """Operator request: run the configured homing method (0x6098, mode 6) on the unreferenced joints with
    ``referencing = "homing"`` (or on the named ones), each at its ``home_position``. Clears their
    NOT_REFERENCED faults and walks every drive back to OPERATION ENABLED, as a fault reset does; the homed
    joint holds where it is once referenced. Non-blocking: the SDO steps run in a worker while the loop keeps
    cycling; a homing that fails latches NOT_REFERENCED again, naming why. Returns False (nothing done)
    while a fault other than NOT_REFERENCED is latched, or when no joint needs homing."""
    if any(f.reason is not FaultReason.NOT_REFERENCED for f in m._faults):
        return False
    names = set(joints) if joints is not None else None
    unknown = sorted((names or set()) - set(m.joint_names))
    if unknown:
        raise UnknownJoint(f"home(): no drive configured for {', '.join(unknown)}")
    todo = [
        n for n in m._nodes
        if n.cfg.referencing == "homing" and n.homing is None
        and ((names is None and not n.referenced) or (names is not None and n.joint in names))
    ]
    if not todo:
        return False
    now = m._clock()
    m._faults = [f for f in m._faults if f.joint not in {n.joint for n in todo}]
    m._fault_keys = {(f.reason, f.joint or f.bus) for f in m._faults}
    if not m._faults:
        m._cmd_pos[:] = np.nan
        m._cmd_vel[:] = np.nan
        m._want_enabled = True
        for n in m._nodes:
            n.recovering_since_s = now
    for n in todo:
        n.homing = "mode"
        n.homing_thread = threading.Thread(
            target=home_one, args=(m, n, timeout_s), name=f"homing-{n.joint}", daemon=True
        )
        n.homing_thread.start()
    return True

def home_one(m: DriveMaster, node: DriveImage, timeout_s: float) -> None:
    assert node.sdo is not None
    why = ""
    try:
        node.sdo.write(0x6060, 0, 6)
        node.homing = "start"
        deadline = time.monotonic() + timeout_s
        while node.homing in ("start", "running") and time.monotonic() < deadline:
            time.sleep(0.005)
        if node.homing == "error":
            why = f"the drive reports a homing error (statusword bit 13) for method {node.cfg.homing_method}"
        elif node.homing != "attained":
            why = f"homing (method {node.cfg.homing_method}) did not complete within {timeout_s:g} s"
        node.sdo.write(0x6060, 0, pdo.MODE_CODES[node.cfg.mode])
        if int(node.sdo.read(0x6061, 0)) != pdo.MODE_CODES[node.cfg.mode]:
            why = why or "the drive did not return to its mode of operation after homing"
        if not why and int(node.sdo.read(0x2010, 0)) != 1:
            why = "the drive reports no reference (0x2010 = 0) after homing"
    except SdoFailed as e:
        why = str(e)
    node.homing_outcome = why
    node.homing = "done"


def finish_homing(m: DriveMaster, now: float) -> None:
    """In the cycle's thread: each finished homing worker's outcome is applied, a failure latches
    NOT_REFERENCED naming why, a success marks the joint referenced; the drive image is then free again."""
    for node in m._nodes:
        if node.homing != "done":
            continue
        if node.homing_outcome:
            m._latch(FaultReason.NOT_REFERENCED, node,
                     f"{node.homing_outcome}; check the homing method and the fixture", now)
        elif node.report is not None:
            node.report.referenced = True
        node.homing_outcome = ""
        node.homing = None
