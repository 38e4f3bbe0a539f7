"""Stick shaping: deadband with rescaling, so the output is continuous at the deadband edge.

    s(a) = sign(a) * (|a| - db) / (1 - db)   for |a| > db, else 0,   a clipped to [-1, 1]

Non-finite axes become 0 (the link already maps invalid axes to 0; this is the second line of defence).
"""

from __future__ import annotations

import math


def shape_axis(a: float, deadband: float) -> float:
    if not math.isfinite(a):
        return 0.0
    a = max(-1.0, min(1.0, a))
    m = abs(a)
    if m <= deadband:
        return 0.0
    return math.copysign((m - deadband) / (1.0 - deadband), a)
