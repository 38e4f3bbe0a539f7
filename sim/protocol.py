"""CANopen protocol constants and frame codecs of the twin (CiA 301 v4.2), written for the device side.

The twin deliberately shares no code with the master in ``onboard/motors``: a scaling, byte-order or protocol
bug on one side cannot cancel out against the same bug on the other.
"""

from __future__ import annotations

import struct
from enum import IntEnum

# Predefined connection set (CiA 301 7.3.5, table 72): function code + node id
NMT = 0x000
SYNC = 0x080
EMCY = 0x080
TPDO = (0x180, 0x280, 0x380, 0x480)
RPDO = (0x200, 0x300, 0x400, 0x500)
SDO_TX = 0x580  # server -> client
SDO_RX = 0x600  # client -> server
HEARTBEAT = 0x700

COB_INVALID = 1 << 31  # PDO COB-ID bit 31: PDO does not exist / is not valid
COB_NO_RTR = 1 << 30  # PDO COB-ID bit 30: no RTR allowed on this PDO
COB_EXTENDED = 1 << 29


class NmtCommand(IntEnum):
    START = 0x01
    STOP = 0x02
    PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """Heartbeat state byte (CiA 301 7.2.8.3.2.2)."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


# SDO command specifiers (CiA 301 7.2.4.3): client (ccs) and server (scs), bits 7..5 of byte 0
CCS_DOWNLOAD_SEGMENT = 0
CCS_DOWNLOAD_INITIATE = 1
CCS_UPLOAD_INITIATE = 2
CCS_UPLOAD_SEGMENT = 3
CS_ABORT = 4
SCS_UPLOAD_SEGMENT = 0
SCS_DOWNLOAD_SEGMENT = 1
SCS_UPLOAD_INITIATE = 2
SCS_DOWNLOAD_INITIATE = 3

# SDO abort codes (CiA 301 table 22)
ABORT_TOGGLE = 0x0503_0000
ABORT_TIMEOUT = 0x0504_0000
ABORT_COMMAND = 0x0504_0001
ABORT_UNSUPPORTED = 0x0601_0000
ABORT_WRITE_ONLY = 0x0601_0001
ABORT_READ_ONLY = 0x0601_0002
ABORT_NO_OBJECT = 0x0602_0000
ABORT_NOT_MAPPABLE = 0x0604_0041
ABORT_PDO_LENGTH = 0x0604_0042
ABORT_LENGTH = 0x0607_0010
ABORT_LENGTH_HIGH = 0x0607_0012
ABORT_LENGTH_LOW = 0x0607_0013
ABORT_NO_SUBINDEX = 0x0609_0011
ABORT_VALUE = 0x0609_0030
ABORT_VALUE_HIGH = 0x0609_0031
ABORT_VALUE_LOW = 0x0609_0032
ABORT_GENERAL = 0x0800_0000
ABORT_STATE = 0x0800_0022

_SDO_HEAD = struct.Struct("<BHB")


def sdo_abort(index: int, sub: int, code: int) -> bytes:
    return _SDO_HEAD.pack(CS_ABORT << 5, index, sub) + struct.pack("<I", code)


def emcy_frame(code: int, error_register: int, vendor: bytes = b"") -> bytes:
    """EMCY (CiA 301 7.2.7.3.1): error code u16, error register u8, 5 manufacturer-specific bytes."""
    return struct.pack("<HB", code, error_register) + vendor[:5].ljust(5, b"\0")


def error_register_for(code: int) -> int:
    """0x1001 bits (CiA 301 7.5.2.2): 0 generic, 1 current, 2 voltage, 3 temperature, 4 communication,
    7 manufacturer-specific."""
    if code == 0:
        return 0
    extra = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10, 0xF: 0x80}.get(code >> 12, 0)
    return 0x01 | extra
