"""MANUAL_CONTROL (#69) -> axes and button bits (https://mavlink.io/en/messages/common.html#MANUAL_CONTROL).

Axes x, y, z, r are int16 in [-1000, 1000] (z centred at 0 here) scaled to [-1, 1]; INT16_MAX (32767) marks
an axis as invalid: it becomes 0.0 and is listed in ``invalid_axes``. Any other value outside [-1000, 1000]
rejects the whole packet (:class:`ManualControlRejected`). ``buttons`` are bits 0-15, ``buttons2`` bits
16-31. The extension axes ``s``, ``t``, ``aux1..aux6`` count only when their bit in ``enabled_extensions``
is set and are checked by the same rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

INT16_MAX = 32767
AXIS_LIMIT = 1000
EXTENSION_AXES = ("s", "t", "aux1", "aux2", "aux3", "aux4", "aux5", "aux6")


class ManualControlRejected(ValueError):
    """The packet breaks the MANUAL_CONTROL rules; the message says which field."""


@dataclass(frozen=True)
class ManualControlAxes:
    x: float
    y: float
    z: float
    r: float
    bits: int
    invalid_axes: frozenset[str] = frozenset()
    extension: dict[str, float] = field(default_factory=dict)


def _axis(name: str, raw: int, invalid: set[str]) -> float:
    if raw == INT16_MAX:
        invalid.add(name)
        return 0.0
    if not -AXIS_LIMIT <= raw <= AXIS_LIMIT:
        raise ManualControlRejected(f"MANUAL_CONTROL.{name}={raw} outside [-1000, 1000]")
    return raw / AXIS_LIMIT


def decode_manual_control(msg: object) -> ManualControlAxes:
    invalid: set[str] = set()
    x = _axis("x", int(msg.x), invalid)
    y = _axis("y", int(msg.y), invalid)
    z = _axis("z", int(msg.z), invalid)
    r = _axis("r", int(msg.r), invalid)
    bits = int(msg.buttons) & 0xFFFF | (int(getattr(msg, "buttons2", 0) or 0) & 0xFFFF) << 16
    ext: dict[str, float] = {}
    enabled = int(getattr(msg, "enabled_extensions", 0) or 0)
    for i, name in enumerate(EXTENSION_AXES):
        if enabled >> i & 1:
            ext_invalid: set[str] = set()
            value = _axis(name, int(getattr(msg, name, 0) or 0), ext_invalid)
            if not ext_invalid:
                ext[name] = value
    return ManualControlAxes(x, y, z, r, bits, frozenset(invalid), ext)


def encode_axis(value: float) -> int:
    """[-1, 1] -> [-1000, 1000], clipped (the ground-station side of the same rule)."""
    return int(round(max(-1.0, min(1.0, value)) * AXIS_LIMIT))
