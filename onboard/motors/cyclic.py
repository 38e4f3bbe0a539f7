"""The cyclic exchange: targets in SI -> RPDOs in drive units (controlword + target), SYNC, the master heartbeat.

Per drive and cycle: while anything is latched, the quick-stop controlword; a pending fault-reset edge; else the
next controlword toward OPERATION ENABLED (or shutdown when disabled). Targets reach only drives that are
OPERATION ENABLED with nothing latched and not homing; any other drive gets its own actual position (CSP) or
zero velocity (CSV). The per-cycle path is ``struct`` on precompiled layouts (``pdo.py``): ~5 us for 18 drives,
against ~220 us through canopen's PdoMap (``bench/bench_can.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from onboard.motors import pdo
from onboard.motors.cia402 import (
    CMD_DISABLE_VOLTAGE,
    CMD_FAULT_RESET,
    CMD_QUICK_STOP,
    CMD_SHUTDOWN,
    Cia402State,
    controlword_toward_enabled,
)
from onboard.motors.errors import UnknownJoint

if TYPE_CHECKING:
    from onboard.motors.master import DriveMaster

Targets = Mapping[str, float] | Sequence[float] | np.ndarray | None
CW_HOMING_START = 0x0010  # controlword bit 4 in homing mode
_S = Cia402State


def take_targets(m: DriveMaster, dest: np.ndarray, targets: Targets, csv: bool) -> None:
    if targets is None:
        return
    if isinstance(targets, Mapping):
        for joint, value in targets.items():
            node = m._by_joint.get(joint)
            if node is None:
                raise UnknownJoint(
                    f"no drive configured for joint {joint!r}; configured: {', '.join(m.joint_names)}"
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
                m._buses[node.bus].counters.rejected_targets += 1
        return
    arr = np.asarray(targets, dtype=float)
    if arr.shape != dest.shape:
        raise ValueError(
            f"targets must have shape {dest.shape} (one per joint in joint_names), got {arr.shape}"
        )
    mask = m._csv_mask if csv else ~m._csv_mask
    ok = mask & np.isfinite(arr)
    bad = mask & ~np.isfinite(arr)
    if bad.any():
        for i in np.flatnonzero(bad):
            m._buses[m._nodes[i].bus].counters.rejected_targets += 1
    dest[ok] = arr[ok]

def send_cycle(m: DriveMaster, now: float) -> None:
    latched = bool(m._faults)
    for b in m._buses.values():
        b.tx_failed_now = False
        for node in b.nodes:
            if node.units is None or node.needs_start:
                continue  # not configured (yet): nothing to say in drive units
            if latched:
                cw = CMD_QUICK_STOP
            elif node.reset_edge:
                cw = CMD_FAULT_RESET
                node.reset_edge = False
            elif m._want_enabled:
                cw = controlword_toward_enabled(node.state)
            else:
                cw = CMD_SHUTDOWN if node.state is not _S.UNKNOWN else CMD_DISABLE_VOLTAGE
            if node.homing == "start" and node.state is _S.OPERATION_ENABLED and not latched:
                cw |= CW_HOMING_START  # mode 6: the rising edge of bit 4 starts the homing method
                node.homing = "running"
                node.homing_cycle = m._cycle
            elif node.homing == "running" and not latched:
                cw |= CW_HOMING_START
            commanded = (
                not latched
                and m._want_enabled
                and node.state is _S.OPERATION_ENABLED
                and node.recovering_since_s is None
                and node.homing is None
            )
            u = node.units
            if node.csp:
                if not commanded:
                    node.hold_raw = node.value_raw
                cmd = m._cmd_pos[node.index]
                convert = u.position_user
            else:
                node.hold_raw = 0
                cmd = m._cmd_vel[node.index]
                convert = u.velocity_user
            if commanded and not math.isnan(cmd):
                target = convert(cmd)
                if not pdo.INT32_MIN <= target <= pdo.INT32_MAX:
                    b.counters.rejected_targets += 1
                    target = min(max(target, pdo.INT32_MIN), pdo.INT32_MAX)
            else:
                target = node.hold_raw
            node.target_raw = target
            node.layout.rpdo_struct.pack_into(node.rpdo.data, 0, cw, target)
            m._send(b, node.rpdo)
        if b.nodes and m._armed and b.sync_source == "loop":
            m._send(b, b.sync)
            b.last_sync_s = now
        elif b.periodic is not None:
            b.last_sync_s = now
        b.tx_failed_cycles = b.tx_failed_cycles + 1 if b.tx_failed_now else 0

def heartbeat(m: DriveMaster, now: float) -> None:
    if (
        m._last_hb_sent_s is None
        or now - m._last_hb_sent_s >= m.config.master_heartbeat_s - 1e-4
    ):
        m._last_hb_sent_s = now
        for b in m._buses.values():
            m._send(b, m._hb_msg)
