"""Parameter protocol glue (https://mavlink.io/en/services/parameter.html): PARAM_VALUE / PARAM_SET encoding.

On the wire every parameter is MAV_PARAM_TYPE_REAL32 holding its value. Why: an integer parameter as INT32
is encoded differently by different stock clients. MAVProxy and QGroundControl with our capability flag
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST) send and read ``float(int_value)``; MAVSDK ignores the flag
for a non-ArduPilot autopilot and sends and reads the int's bytes reinterpreted as a float (BYTEWISE),
so it read BTN12_FN = 3 as 1077936128 and its ``set_param_int(..., 3)`` arrived as 4.2e-45. A REAL32 is the
same in both encodings, and integer parameters here are small (exact in a float below 2**24).

PARAM_SET is accepted as REAL32, and for an integer parameter also as any integer type: C-cast when the
value is integral, BYTEWISE otherwise (a small int's bytes read as a float are a denormal, never an
integer), so what either kind of client sends is understood. ``param_id`` is char[16], NUL-padded only when
shorter than 16.
"""

from __future__ import annotations

import math
import struct

from onboard.link.params import ParamStore

MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_UINT16 = 3
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_UINT32 = 5
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INT_TYPES = {MAV_PARAM_TYPE_UINT8: ("<B", 1), MAV_PARAM_TYPE_INT8: ("<b", 1), MAV_PARAM_TYPE_UINT16: ("<H", 2),
              MAV_PARAM_TYPE_INT16: ("<h", 2), MAV_PARAM_TYPE_UINT32: ("<I", 4), MAV_PARAM_TYPE_INT32: ("<i", 4)}


def param_type_of(store: ParamStore, name: str) -> int:
    """The wire type (always REAL32, see the module docstring)."""
    store.spec(name)
    return MAV_PARAM_TYPE_REAL32


def decode_param_id(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def param_value_message(dialect: object, store: ParamStore, name: str) -> object:
    return dialect.MAVLink_param_value_message(name.encode("ascii"), float(store.get(name)),
                                               param_type_of(store, name), len(store), store.index(name))


def type_acceptable(store: ParamStore, name: str, wire_type: int) -> bool:
    """REAL32 for any parameter; an integer parameter also takes the integer types."""
    return wire_type == MAV_PARAM_TYPE_REAL32 or (store.spec(name).ptype is int and wire_type in _INT_TYPES)


def decode_set_value(store: ParamStore, name: str, wire_type: int, value: float) -> float:
    """The value a PARAM_SET means: REAL32 as is; an integer type C-cast if integral, else BYTEWISE."""
    if wire_type == MAV_PARAM_TYPE_REAL32 or wire_type not in _INT_TYPES or store.spec(name).ptype is not int:
        return float(value)
    if math.isfinite(value) and value == math.floor(value):
        return float(value)                                   # C-cast
    fmt, size = _INT_TYPES[wire_type]
    raw = struct.pack("<f", value)[:size]                     # BYTEWISE: the int's own bytes, little-endian
    return float(struct.unpack(fmt, raw)[0])
