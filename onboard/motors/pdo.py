"""The PDO layout the master configures on every drive (CiA 301 section 7.4.2 mapping, CiA 402-2 objects).

One receive PDO (master -> drive) and one transmit PDO (drive -> master) per node, both synchronous
(transmission type 1: RPDO data takes effect at the next SYNC, TPDO sampled and sent on every SYNC):

RPDO1, 6 bytes: controlword 0x6040 u16, then target position 0x607A i32 (csp) or target velocity
0x60FF i32 (csv). TPDO1, 8 bytes: statusword 0x6041 u16, position actual 0x6064 i32 (csp) or velocity
actual 0x606C i32 (csv), torque actual 0x6077 i16.

Positions are in encoder counts, velocities in counts/s, torque in per mille of rated torque. One TPDO per
node per cycle keeps the default 18-node configuration under the 70 % bus-load budget (``bus_load.py``); the
master derives CSP velocities from successive positions and integrates CSV velocities into a track position.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

# Object indices (CiA 402-2 section 6, CiA 301 7.5)
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_MODES_OF_OPERATION = 0x6060
OD_MODES_OF_OPERATION_DISPLAY = 0x6061
OD_POSITION_ACTUAL = 0x6064
OD_VELOCITY_ACTUAL = 0x606C
OD_TORQUE_ACTUAL = 0x6077
OD_TARGET_POSITION = 0x607A
OD_TARGET_VELOCITY = 0x60FF
OD_ABORT_CONNECTION_OPTION = 0x6007
OD_ERROR_CODE = 0x603F
OD_QUICK_STOP_OPTION = 0x605A
OD_SUPPORTED_DRIVE_MODES = 0x6502
OD_DEVICE_TYPE = 0x1000
OD_ERROR_REGISTER = 0x1001
OD_CONSUMER_HEARTBEAT = 0x1016
OD_PRODUCER_HEARTBEAT = 0x1017
OD_IDENTITY = 0x1018
OD_RPDO_COMM = 0x1400  # + n, n = 0..3
OD_RPDO_MAPPING = 0x1600
OD_TPDO_COMM = 0x1800
OD_TPDO_MAPPING = 0x1A00

MODE_CSP = 8  # 0x6060 values, CiA 402-2 table 47
MODE_CSV = 9
MODE_CODES = {"csp": MODE_CSP, "csv": MODE_CSV}

ABORT_OPTION_QUICK_STOP = 3  # 0x6007 value 3: "quick stop command" on a communication (heartbeat) loss

TRANSMISSION_SYNC_EVERY = 1  # 0x14xx/0x18xx sub-index 2: synchronous, every SYNC


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """PDO mapping parameter value (CiA 301 figure 73): index << 16 | sub-index << 8 | length in bits."""
    return (index << 16) | (subindex << 8) | bits


@dataclass(frozen=True)
class PdoLayout:
    rpdo: tuple[int, ...]  # mapping entries
    tpdo: tuple[int, ...]
    rpdo_struct: struct.Struct
    tpdo_struct: struct.Struct


CSP_LAYOUT = PdoLayout(
    rpdo=(mapping_entry(OD_CONTROLWORD, 0, 16), mapping_entry(OD_TARGET_POSITION, 0, 32)),
    tpdo=(
        mapping_entry(OD_STATUSWORD, 0, 16),
        mapping_entry(OD_POSITION_ACTUAL, 0, 32),
        mapping_entry(OD_TORQUE_ACTUAL, 0, 16),
    ),
    rpdo_struct=struct.Struct("<Hi"),
    tpdo_struct=struct.Struct("<Hih"),
)
CSV_LAYOUT = PdoLayout(
    rpdo=(mapping_entry(OD_CONTROLWORD, 0, 16), mapping_entry(OD_TARGET_VELOCITY, 0, 32)),
    tpdo=(
        mapping_entry(OD_STATUSWORD, 0, 16),
        mapping_entry(OD_VELOCITY_ACTUAL, 0, 32),
        mapping_entry(OD_TORQUE_ACTUAL, 0, 16),
    ),
    rpdo_struct=struct.Struct("<Hi"),
    tpdo_struct=struct.Struct("<Hih"),
)
LAYOUTS = {"csp": CSP_LAYOUT, "csv": CSV_LAYOUT}

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
