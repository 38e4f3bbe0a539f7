"""A small reader of CiA 306 Electronic Data Sheets (INI format) for the twin's object dictionary.

Reads the object sections ``[XXXX]`` (VAR, ObjectType 0x7) and ``[XXXXsubN]`` (sub-indices of ARRAY 0x8 and
RECORD 0x9), with DataType, AccessType, DefaultValue (``$NODEID+...`` resolved), PDOMapping, LowLimit,
HighLimit. Written for the twin on purpose (the master uses the ``canopen`` package's importer), so the two
sides read the same file through different code.
"""

from __future__ import annotations

import configparser
import re
from dataclasses import dataclass
from pathlib import Path

# CiA 301 table 44 data types used by drives
KINDS = {0x1: "bool", 0x2: "i8", 0x3: "i16", 0x4: "i32", 0x5: "u8", 0x6: "u16", 0x7: "u32", 0x9: "str"}


@dataclass(frozen=True)
class EdsObject:
    index: int
    sub: int
    name: str
    kind: str
    access: str  # ro, wo, rw, rwr, rww, const
    default: int | bytes
    pdo: bool
    low: int | None
    high: int | None


def _int(text: str, node_id: int) -> int:
    t = text.strip().replace(" ", "")
    if "$NODEID" in t.upper():
        t = re.sub(r"\$NODEID", str(node_id), t, flags=re.IGNORECASE)
        return sum(int(p, 0) for p in t.split("+"))
    return int(t, 0)


def read_eds(path: str | Path, node_id: int) -> list[EdsObject]:
    cp = configparser.ConfigParser(interpolation=None, strict=False)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    with open(path, encoding="utf-8") as f:
        cp.read_file(f)
    out: list[EdsObject] = []
    for section in cp.sections():
        m = re.fullmatch(r"([0-9A-Fa-f]{4})(?:sub([0-9A-Fa-f]+))?", section)
        if not m:
            continue
        sec = cp[section]
        index = int(m.group(1), 16)
        if m.group(2) is None and int(sec.get("ObjectType", "0x7"), 0) != 0x7:
            continue  # the ARRAY / RECORD header; its sub-indices follow
        sub = int(m.group(2), 16) if m.group(2) else 0
        kind = KINDS[int(sec["DataType"], 0)]
        raw = sec.get("DefaultValue", "0")
        default: int | bytes = raw.encode("ascii") if kind == "str" else _int(raw or "0", node_id)
        lo, hi = sec.get("LowLimit"), sec.get("HighLimit")
        out.append(
            EdsObject(
                index,
                sub,
                sec.get("ParameterName", ""),
                kind,
                sec.get("AccessType", "rw").lower(),
                default,
                sec.get("PDOMapping", "0").strip() == "1",
                _int(lo, node_id) if lo else None,
                _int(hi, node_id) if hi else None,
            )
        )
    return out
