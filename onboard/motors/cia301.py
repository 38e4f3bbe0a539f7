"""CANopen application layer constants (CiA 301 v4.2): COB-IDs of the predefined connection set, NMT.

Predefined connection set (CiA 301 section 7.3.5, table 72): COB-ID = function code + node id.
"""

from __future__ import annotations

from enum import IntEnum

NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080  # 0x081..0x0FF
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)  # TPDO1..4, seen from the drive (drive -> master)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)  # RPDO1..4 (master -> drive)
SDO_TX_BASE = 0x580  # server (drive) -> client (master)
SDO_RX_BASE = 0x600  # client (master) -> server (drive)
HEARTBEAT_BASE = 0x700  # NMT error control, CiA 301 section 7.2.8.3.2.2

PDO_COB_ID_INVALID = 0x8000_0000  # bit 31 of a PDO communication parameter sub-index 1: PDO does not exist


class NmtCommand(IntEnum):
    """NMT node control command specifiers (CiA 301 section 7.2.8.3.1)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """NMT states as carried in the heartbeat byte (CiA 301 section 7.2.8.3.2.2, table 54); UNKNOWN = not
    heard."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F
    UNKNOWN = 0xFF


HEARTBEAT_STATES = frozenset(int(s) for s in NmtState if s is not NmtState.UNKNOWN)
