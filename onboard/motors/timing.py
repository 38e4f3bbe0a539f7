"""Cycle timing on the wire: who produces SYNC, and whether one cycle's burst fits the interface's TX queue.

SYNC (CiA 301 7.2.5): on SocketCAN the kernel's broadcast manager sends it (python-can ``send_periodic``), so
its period does not depend on the Python loop; the RPDOs the loop sends in between take effect at the next
SYNC. Elsewhere (python-can ``virtual``, ``udp_multicast``) the loop sends it after the RPDOs.

Each cycle the master queues one RPDO per drive, SYNC and, every ``master_heartbeat_s``, the heartbeat, all
with ``send(timeout=0)``. Linux CAN interfaces default to ``txqueuelen`` 10, so on a bus with more drives the
last frames of the burst (SYNC, heartbeat) would be dropped: :func:`check_txqueuelen` refuses that.
"""

from __future__ import annotations

from pathlib import Path

import can

from onboard.motors.errors import TxQueueTooShort

SYSFS_NET = Path("/sys/class/net")


def burst_frames(drives_on_bus: int) -> int:
    """Frames queued back to back in one cycle: RPDOs, SYNC, master heartbeat."""
    return drives_on_bus + 2


def txqueuelen(channel: str, sysfs: Path = SYSFS_NET) -> int | None:
    try:
        return int((sysfs / channel / "tx_queue_len").read_text().strip())
    except (OSError, ValueError):
        return None


def check_txqueuelen(bus: str, channel: str, drives_on_bus: int, sysfs: Path = SYSFS_NET) -> int | None:
    """Raise :class:`TxQueueTooShort` when the interface's queue cannot hold the burst (x2 for a late cycle)."""
    qlen = txqueuelen(channel, sysfs)
    need = 2 * burst_frames(drives_on_bus)
    if qlen is not None and qlen < need:
        raise TxQueueTooShort(
            f"bus {bus}: {channel} has txqueuelen {qlen}, one cycle queues {burst_frames(drives_on_bus)} frames "
            f"(need {need} for a late cycle); run: sudo ip link set {channel} txqueuelen 1000"
        )
    return qlen


def resolve_sync_source(setting: str, interface: str) -> str:
    """"kernel" or "loop" for a bus (``motors.sync_source`` = auto/kernel/loop)."""
    if setting == "auto":
        return "kernel" if interface == "socketcan" else "loop"
    return setting


class PeriodicSync:
    """SYNC from python-can's ``send_periodic`` (the SocketCAN broadcast manager; a thread elsewhere)."""

    def __init__(self, bus: can.BusABC, period_s: float, cob_id: int = 0x080) -> None:
        msg = can.Message(arbitration_id=cob_id, is_extended_id=False, data=b"")
        self.task = bus.send_periodic(msg, period_s, store_task=False)

    def stop(self) -> None:
        try:
            self.task.stop()
        except can.CanError:
            pass
