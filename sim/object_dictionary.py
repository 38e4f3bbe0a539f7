"""The twin's object dictionary (CiA 301 7.4), filled from the drive's EDS with its vendor defaults.

Values are Python ints (bytes for strings). SDO access goes through :meth:`ObjectDictionary.read` and
:meth:`ObjectDictionary.write`, which return CiA 301 abort codes instead of raising, so that nothing a
master sends can crash the twin. Encoding is little-endian two's complement (CiA 301 7.1.4).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sim import protocol as p
from sim.eds import EdsObject, read_eds

FORMATS = {"bool": "<?", "i8": "<b", "u8": "<B", "i16": "<h", "u16": "<H", "i32": "<i", "u32": "<I"}
BITS = {"bool": 8, "i8": 8, "u8": 8, "i16": 16, "u16": 16, "i32": 32, "u32": 32}
_RANGE = {
    "bool": (0, 1),
    "i8": (-(2**7), 2**7 - 1),
    "u8": (0, 2**8 - 1),
    "i16": (-(2**15), 2**15 - 1),
    "u16": (0, 2**16 - 1),
    "i32": (-(2**31), 2**31 - 1),
    "u32": (0, 2**32 - 1),
}


@dataclass
class Entry:
    obj: EdsObject
    value: int | bytes

    @property
    def kind(self) -> str:
        return self.obj.kind

    def encode(self) -> bytes:
        if isinstance(self.value, bytes):
            return self.value
        return struct.pack(FORMATS[self.kind], self.value)


# A write hook may veto a value before it is stored: (index, sub, value) -> abort code, 0 = accept
WriteHook = Callable[[int, int, int | bytes], int]


class ObjectDictionary:
    def __init__(self, eds_path: str | Path, node_id: int) -> None:
        self.eds_path = Path(eds_path)
        self.node_id = node_id
        self.entries: dict[tuple[int, int], Entry] = {}
        self.indices: set[int] = set()
        for o in read_eds(eds_path, node_id):
            self.entries[(o.index, o.sub)] = Entry(o, o.default)
            self.indices.add(o.index)

    def __contains__(self, key: tuple[int, int]) -> bool:
        return key in self.entries

    def has(self, index: int) -> bool:
        return index in self.indices

    def reset_communication(self) -> None:
        """NMT reset communication: 0x1000..0x1FFF back to the EDS defaults."""
        for (index, _), e in self.entries.items():
            if 0x1000 <= index <= 0x1FFF:
                e.value = e.obj.default

    def reset_application(self) -> None:
        """NMT reset node / power cycle: every object back to the EDS defaults (nothing stored)."""
        for e in self.entries.values():
            e.value = e.obj.default

    def get(self, index: int, sub: int = 0) -> int:
        v = self.entries[(index, sub)].value
        assert isinstance(v, int)
        return v

    def set(self, index: int, sub: int, value: int) -> None:
        """Device-side update (actual values, statusword); no access check."""
        self.entries[(index, sub)].value = value

    def _missing(self, index: int) -> int:
        return p.ABORT_NO_SUBINDEX if index in self.indices else p.ABORT_NO_OBJECT

    def read(self, index: int, sub: int) -> bytes | int:
        """SDO upload: the encoded value, or an abort code."""
        e = self.entries.get((index, sub))
        if e is None:
            return self._missing(index)
        if e.obj.access == "wo":
            return p.ABORT_WRITE_ONLY
        return e.encode()

    def write(self, index: int, sub: int, data: bytes, hook: WriteHook | None = None) -> int:
        """SDO download: 0 on success or an abort code. Checks access, length, the EDS limits, then ``hook``."""
        e = self.entries.get((index, sub))
        if e is None:
            return self._missing(index)
        if e.obj.access in ("ro", "const"):
            return p.ABORT_READ_ONLY
        value: int | bytes
        if e.kind == "str":
            value = bytes(data)
        else:
            size = BITS[e.kind] // 8
            if len(data) != size:
                return p.ABORT_LENGTH_HIGH if len(data) > size else p.ABORT_LENGTH_LOW
            (value,) = struct.unpack(FORMATS[e.kind], data)
            value = int(value)
            if e.obj.low is not None and value < e.obj.low:
                return p.ABORT_VALUE_LOW
            if e.obj.high is not None and value > e.obj.high:
                return p.ABORT_VALUE_HIGH
        if hook is not None:
            code = hook(index, sub, value)
            if code:
                return code
        e.value = value
        return 0

    def mappable(self, mapping: int, rpdo: bool) -> Entry | int:
        """Resolve a PDO mapping value (index << 16 | sub << 8 | bits) to its entry, or an abort code."""
        index, sub, bits = mapping >> 16, (mapping >> 8) & 0xFF, mapping & 0xFF
        e = self.entries.get((index, sub))
        if e is None:
            return p.ABORT_NO_OBJECT
        if not e.obj.pdo or e.kind == "str" or BITS[e.kind] != bits:
            return p.ABORT_NOT_MAPPABLE
        writable = e.obj.access in ("rw", "wo", "rww")
        readable = e.obj.access in ("rw", "ro", "rwr", "const")
        if (rpdo and not writable) or (not rpdo and not readable):
            return p.ABORT_NOT_MAPPABLE
        return e


def pack_format(kinds: list[str]) -> struct.Struct:
    return struct.Struct("<" + "".join(FORMATS[k][1] for k in kinds))


def in_range(kind: str, value: int) -> bool:
    lo, hi = _RANGE[kind]
    return lo <= value <= hi
