"""Emergency (EMCY) messages, CiA 301 v4.2 section 7.2.7.3.

Frame (8 bytes): emergency error code (u16 LE), error register 0x1001 (u8), 5 bytes manufacturer-specific.
Code 0x0000 is "error reset or no error" (the drive announces it has recovered), every other code is an error.
The error classes below are the generic ones of CiA 301 table 21 plus the CiA 402-2 drive codes a servo
reports.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

_EMCY = struct.Struct("<HB5s")

# Most specific first; matched by prefix on the hex code (CiA 301 table 21, CiA 402-2 annex / 0x603F).
_CLASSES: tuple[tuple[int, int, str], ...] = (
    (0xFFFF, 0x0000, "error reset or no error"),
    (0xFFFF, 0x8110, "CAN overrun (frames lost)"),
    (0xFFFF, 0x8120, "CAN in error passive mode"),
    (0xFFFF, 0x8130, "life guard or heartbeat error"),
    (0xFFFF, 0x8140, "recovered from bus off"),
    (0xFFFF, 0x8210, "PDO not processed due to length error"),
    (0xFFFF, 0x8611, "following error"),
    (0xFFFF, 0x2310, "continuous over-current"),
    (0xFFFF, 0x3210, "DC link over-voltage"),
    (0xFFFF, 0x3220, "DC link under-voltage"),
    (0xFFFF, 0x4310, "drive over-temperature"),
    (0xFFFF, 0x5441, "safe torque off (enable input) active"),
    (0xFFFF, 0x7305, "incremental encoder 1 broken"),
    (0xFF00, 0x1000, "generic error"),
    (0xF000, 0x2000, "current"),
    (0xF000, 0x3000, "voltage"),
    (0xF000, 0x4000, "temperature"),
    (0xF000, 0x5000, "device hardware"),
    (0xF000, 0x6000, "device software"),
    (0xF000, 0x7000, "additional modules"),
    (0xFF00, 0x8100, "communication"),
    (0xFF00, 0x8200, "protocol error"),
    (0xF000, 0x8000, "monitoring"),
    (0xFF00, 0x9000, "external error"),
    (0xFF00, 0xF000, "additional functions"),
    (0xFF00, 0xFF00, "device specific"),
)


def describe_code(code: int) -> str:
    for mask, value, text in _CLASSES:
        if code & mask == value:
            return text
    return "unknown error class"


def error_register_bit_for(code: int) -> int:
    """Error register (0x1001) bits for an error code: bit 0 generic, 1 current, 2 voltage, 3 temperature,
    4 communication, 7 manufacturer specific (CiA 301 7.5.2.2)."""
    if code == 0:
        return 0
    top = code >> 12
    bit = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10, 0xF: 0x80}.get(top, 0)
    return 0x01 | bit


@dataclass(frozen=True)
class Emcy:
    code: int
    error_register: int
    manufacturer: bytes

    @property
    def is_error(self) -> bool:
        return self.code != 0

    @property
    def description(self) -> str:
        return (
            f"EMCY 0x{self.code:04X} ({describe_code(self.code)}), error register 0x{self.error_register:02X}"
        )


def encode(code: int, error_register: int, manufacturer: bytes = b"") -> bytes:
    return _EMCY.pack(code, error_register, manufacturer[:5].ljust(5, b"\0"))


def decode(payload: bytes | bytearray) -> Emcy | None:
    """None unless exactly 8 bytes (CiA 301 fixes the EMCY length)."""
    if len(payload) != 8:
        return None
    code, reg, man = _EMCY.unpack(bytes(payload))
    return Emcy(code, reg, man)
