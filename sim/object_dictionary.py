"""Object dictionary of an emulated CiA 402 servo drive (CiA 301 section 7.4, CiA 402-2 section 6).

Only the objects the master uses, with their CiA data types, access and PDO mappability. Values are Python
ints; reads and writes go through :meth:`ObjectDictionary.read` / :meth:`write`, which return SDO abort codes
(CiA 301 table 22) instead of raising, so a bad request from the bus can never crash the emulator.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from onboard.motors import cia301, pdo, sdo

_FMT = {"u8": "<B", "i8": "<b", "u16": "<H", "i16": "<h", "u32": "<I", "i32": "<i"}
BITS = {"u8": 8, "i8": 8, "u16": 16, "i16": 16, "u32": 32, "i32": 32}


@dataclass
class Entry:
    kind: str  # u8 i8 u16 i16 u32 i32
    access: str  # "ro" | "rw"
    default: int
    value: int = 0
    mappable: str = ""  # "" | "rpdo" | "tpdo"

    def encode(self) -> bytes:
        return struct.pack(_FMT[self.kind], self.value)


# A write hook may veto a value (returns an abort code, 0 = accept).
WriteHook = Callable[[int, int, int], int]


class ObjectDictionary:
    def __init__(self, node_id: int) -> None:
        self.node_id = node_id
        self.entries: dict[tuple[int, int], Entry] = {}
        add = self._add
        add(pdo.OD_DEVICE_TYPE, 0, "u32", "ro", 0x0002_0192)  # CiA 402 servo drive
        add(pdo.OD_ERROR_REGISTER, 0, "u8", "ro", 0)
        add(pdo.OD_CONSUMER_HEARTBEAT, 0, "u8", "ro", 1)
        add(pdo.OD_CONSUMER_HEARTBEAT, 1, "u32", "rw", 0)
        add(pdo.OD_PRODUCER_HEARTBEAT, 0, "u16", "rw", 0)
        add(pdo.OD_IDENTITY, 0, "u8", "ro", 1)
        add(pdo.OD_IDENTITY, 1, "u32", "ro", 0)  # vendor id: none (emulator)
        # PDO communication and mapping parameters; predefined connection set, PDO1 and PDO2 valid by default
        for n in range(4):
            valid = 0 if n < 2 else cia301.PDO_COB_ID_INVALID
            add(pdo.OD_RPDO_COMM + n, 0, "u8", "ro", 2)
            add(pdo.OD_RPDO_COMM + n, 1, "u32", "rw", valid | (cia301.RPDO_BASE[n] + node_id))
            add(pdo.OD_RPDO_COMM + n, 2, "u8", "rw", pdo.TRANSMISSION_SYNC_EVERY)
            add(pdo.OD_TPDO_COMM + n, 0, "u8", "ro", 2)
            add(pdo.OD_TPDO_COMM + n, 1, "u32", "rw", valid | (cia301.TPDO_BASE[n] + node_id))
            add(pdo.OD_TPDO_COMM + n, 2, "u8", "rw", pdo.TRANSMISSION_SYNC_EVERY)
            for base in (pdo.OD_RPDO_MAPPING, pdo.OD_TPDO_MAPPING):
                add(base + n, 0, "u8", "rw", 0)
                for s in range(1, 9):
                    add(base + n, s, "u32", "rw", 0)
        # Default mappings (as a drive ships): RPDO1 controlword, TPDO1 statusword, TPDO2 velocity actual
        self._set_default(pdo.OD_RPDO_MAPPING, 0, 1)
        self._set_default(pdo.OD_RPDO_MAPPING, 1, pdo.mapping_entry(pdo.OD_CONTROLWORD, 0, 16))
        self._set_default(pdo.OD_TPDO_MAPPING, 0, 1)
        self._set_default(pdo.OD_TPDO_MAPPING, 1, pdo.mapping_entry(pdo.OD_STATUSWORD, 0, 16))
        self._set_default(pdo.OD_TPDO_MAPPING + 1, 0, 1)
        self._set_default(pdo.OD_TPDO_MAPPING + 1, 1, pdo.mapping_entry(pdo.OD_VELOCITY_ACTUAL, 0, 32))
        add(pdo.OD_ABORT_CONNECTION_OPTION, 0, "i16", "rw", 1)  # 1 = fault signal (CiA 402-2 default)
        add(pdo.OD_ERROR_CODE, 0, "u16", "ro", 0)
        add(pdo.OD_CONTROLWORD, 0, "u16", "rw", 0, "rpdo")
        add(pdo.OD_STATUSWORD, 0, "u16", "ro", 0, "tpdo")
        add(pdo.OD_QUICK_STOP_OPTION, 0, "i16", "ro", 6)  # stay in QUICK STOP ACTIVE
        add(pdo.OD_MODES_OF_OPERATION, 0, "i8", "rw", 0, "rpdo")
        add(pdo.OD_MODES_OF_OPERATION_DISPLAY, 0, "i8", "ro", 0, "tpdo")
        add(pdo.OD_POSITION_ACTUAL, 0, "i32", "ro", 0, "tpdo")
        add(pdo.OD_VELOCITY_ACTUAL, 0, "i32", "ro", 0, "tpdo")
        add(pdo.OD_TORQUE_ACTUAL, 0, "i16", "ro", 0, "tpdo")
        add(pdo.OD_TARGET_POSITION, 0, "i32", "rw", 0, "rpdo")
        add(pdo.OD_TARGET_VELOCITY, 0, "i32", "rw", 0, "rpdo")
        add(pdo.OD_SUPPORTED_DRIVE_MODES, 0, "u32", "ro", (1 << 7) | (1 << 8))  # bit 7 CSP, bit 8 CSV

    def _add(self, index: int, sub: int, kind: str, access: str, default: int, mappable: str = "") -> None:
        self.entries[(index, sub)] = Entry(kind, access, default, default, mappable)

    def _set_default(self, index: int, sub: int, value: int) -> None:
        e = self.entries[(index, sub)]
        e.default = e.value = value

    def reset_communication(self) -> None:
        """NMT reset communication: the communication profile area 0x1000..0x1FFF returns to its defaults."""
        for (index, _), e in self.entries.items():
            if 0x1000 <= index <= 0x1FFF:
                e.value = e.default

    def reset_application(self) -> None:
        for e in self.entries.values():
            e.value = e.default

    def get(self, index: int, sub: int = 0) -> int:
        return self.entries[(index, sub)].value

    def set(self, index: int, sub: int, value: int) -> None:
        """Internal (device-side) update, e.g. statusword, actual values; no access check."""
        self.entries[(index, sub)].value = value

    def read(self, index: int, sub: int) -> bytes | int:
        """SDO upload: the encoded value, or an abort code."""
        e = self.entries.get((index, sub))
        if e is None:
            return sdo.ABORT_NO_SUBINDEX if any(i == index for i, _ in self.entries) else sdo.ABORT_NO_OBJECT
        return e.encode()

    def write(self, index: int, sub: int, data: bytes, hook: WriteHook | None = None) -> int:
        """SDO download: 0 on success or an abort code. ``hook`` checks object-specific rules first."""
        e = self.entries.get((index, sub))
        if e is None:
            return sdo.ABORT_NO_SUBINDEX if any(i == index for i, _ in self.entries) else sdo.ABORT_NO_OBJECT
        if e.access == "ro":
            return sdo.ABORT_READ_ONLY
        if len(data) != BITS[e.kind] // 8:
            return sdo.ABORT_LENGTH_MISMATCH
        (value,) = struct.unpack(_FMT[e.kind], data)
        if hook is not None:
            code = hook(index, sub, value)
            if code:
                return code
        e.value = value
        return 0

    def mappable_bits(self, entry_value: int, direction: str) -> tuple[Entry, int] | int:
        """Resolve a mapping entry (index << 16 | sub << 8 | bits) to its object, or an abort code."""
        index, sub, bits = entry_value >> 16, (entry_value >> 8) & 0xFF, entry_value & 0xFF
        e = self.entries.get((index, sub))
        if e is None:
            return sdo.ABORT_NO_OBJECT
        if e.mappable != direction or BITS[e.kind] != bits:
            return sdo.ABORT_NOT_MAPPABLE
        return e, bits


def pack_format(kinds: list[str]) -> struct.Struct:
    return struct.Struct("<" + "".join(_FMT[k][1] for k in kinds))
