"""Expedited SDO transfers (CiA 301 v4.2 section 7.2.4.3.3 download, 7.2.4.3.6 upload, 7.2.4.3.17 abort).

Every object the master configures is at most 4 bytes, so only expedited transfers are needed; the codec is
shared
by the master (client) and the drive emulator (server). Frame layout (8 bytes): command specifier, index
(u16 LE),
sub-index, 4 data bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

_HEAD = struct.Struct("<BHB")

CCS_DOWNLOAD_INITIATE = 1  # client command specifiers (bits 7..5)
CCS_UPLOAD_INITIATE = 2
SCS_UPLOAD_INITIATE = 2  # server command specifiers
SCS_DOWNLOAD_INITIATE = 3
CS_ABORT = 4

# Abort codes (CiA 301 table 22)
ABORT_TIMEOUT = 0x0504_0000
ABORT_COMMAND_UNKNOWN = 0x0504_0001
ABORT_UNSUPPORTED_ACCESS = 0x0601_0000
ABORT_WRITE_ONLY = 0x0601_0001
ABORT_READ_ONLY = 0x0601_0002
ABORT_NO_OBJECT = 0x0602_0000
ABORT_NOT_MAPPABLE = 0x0604_0041
ABORT_PDO_TOO_LONG = 0x0604_0042
ABORT_LENGTH_MISMATCH = 0x0607_0010
ABORT_NO_SUBINDEX = 0x0609_0011
ABORT_INVALID_VALUE = 0x0609_0030
ABORT_DEVICE_STATE = 0x0800_0022

ABORT_TEXT = {
    ABORT_TIMEOUT: "SDO protocol timed out",
    ABORT_COMMAND_UNKNOWN: "client/server command specifier not valid or unknown",
    ABORT_UNSUPPORTED_ACCESS: "unsupported access to an object",
    ABORT_WRITE_ONLY: "attempt to read a write-only object",
    ABORT_READ_ONLY: "attempt to write a read-only object",
    ABORT_NO_OBJECT: "object does not exist in the object dictionary",
    ABORT_NOT_MAPPABLE: "object cannot be mapped to the PDO",
    ABORT_PDO_TOO_LONG: "number and length of the objects to be mapped would exceed the PDO length",
    ABORT_LENGTH_MISMATCH: "data type does not match, length of service parameter does not match",
    ABORT_NO_SUBINDEX: "sub-index does not exist",
    ABORT_INVALID_VALUE: "invalid value for parameter",
    ABORT_DEVICE_STATE: "data cannot be transferred or stored because of the present device state",
}


def abort_text(code: int) -> str:
    return ABORT_TEXT.get(code, "unknown abort code")


def download_request(index: int, subindex: int, data: bytes) -> bytes:
    """Expedited download initiate (write): ccs=1, n = 4 - len, e=1, s=1."""
    n = 4 - len(data)
    if not 0 <= n <= 3:
        raise ValueError(f"expedited SDO carries 1..4 bytes, not {len(data)}")
    return _HEAD.pack((CCS_DOWNLOAD_INITIATE << 5) | (n << 2) | 0x03, index, subindex) + data + bytes(n)


def upload_request(index: int, subindex: int) -> bytes:
    return _HEAD.pack(CCS_UPLOAD_INITIATE << 5, index, subindex) + bytes(4)


def download_response(index: int, subindex: int) -> bytes:
    return _HEAD.pack(SCS_DOWNLOAD_INITIATE << 5, index, subindex) + bytes(4)


def upload_response(index: int, subindex: int, data: bytes) -> bytes:
    n = 4 - len(data)
    return _HEAD.pack((SCS_UPLOAD_INITIATE << 5) | (n << 2) | 0x03, index, subindex) + data + bytes(n)


def abort(index: int, subindex: int, code: int) -> bytes:
    return _HEAD.pack(CS_ABORT << 5, index, subindex) + struct.pack("<I", code)


@dataclass(frozen=True)
class SdoFrame:
    """A decoded SDO frame: command specifier, object address, and (expedited) payload or abort code."""

    command: int
    index: int
    subindex: int
    data: bytes  # expedited payload with the unused bytes removed (empty if the size is not indicated)
    expedited: bool
    abort_code: int = 0


def decode(payload: bytes | bytearray) -> SdoFrame | None:
    """Decode an 8-byte SDO frame; None if it is not 8 bytes long (malformed)."""
    if len(payload) != 8:
        return None
    head, index, sub = _HEAD.unpack_from(payload)
    cs = head >> 5
    if cs == CS_ABORT:
        return SdoFrame(cs, index, sub, b"", False, struct.unpack_from("<I", payload, 4)[0])
    expedited = bool(head & 0x02)
    size_indicated = bool(head & 0x01)
    n = (head >> 2) & 0x03 if size_indicated else 0
    data = bytes(payload[4 : 8 - n]) if expedited else b""
    return SdoFrame(cs, index, sub, data, expedited)
