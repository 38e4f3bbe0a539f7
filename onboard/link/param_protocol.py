"""Parameter protocol glue (https://mavlink.io/en/services/parameter.html): PARAM_VALUE encoding.

Values travel as float with C-cast encoding (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST): an INT32
parameter's value is ``float(int_value)``. ``param_id`` is char[16], NUL-padded only when shorter than 16.
"""

from __future__ import annotations

from onboard.link.params import ParamStore

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


def param_type_of(store: ParamStore, name: str) -> int:
    return MAV_PARAM_TYPE_INT32 if store.spec(name).ptype is int else MAV_PARAM_TYPE_REAL32


def decode_param_id(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def param_value_message(dialect: object, store: ParamStore, name: str) -> object:
    return dialect.MAVLink_param_value_message(name.encode("ascii"), float(store.get(name)),
                                               param_type_of(store, name), len(store), store.index(name))


def type_acceptable(store: ParamStore, name: str, wire_type: int) -> bool:
    """A PARAM_SET may name the parameter's own type, or REAL32 (what most simple clients send)."""
    return wire_type in (param_type_of(store, name), MAV_PARAM_TYPE_REAL32)
