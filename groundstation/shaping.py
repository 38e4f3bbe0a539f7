"""Stick shaping as QGroundControl does it (src/Joystick/Joystick.cc, ``_adjustRange`` and the exponential
curve in ``_handleAxis``).

Deadband: inside ``|v| <= deadband`` the axis reads 0; outside, the remaining travel is rescaled so the output
still reaches +-1 at full deflection: ``sign(v) * (|v| - deadband) / (1 - deadband)``.

Expo: QGC applies ``v' = -e * v**3 + (1 + e) * v`` with ``e`` in [-1, 0] (its "exponential" slider, 0 to
100 %);
here ``expo`` in [0, 1] is that percentage as a fraction: ``v' = expo * v**3 + (1 - expo) * v``. It keeps
0 -> 0 and +-1 -> +-1 and is monotonic, softening the centre for fine moves.
"""

from __future__ import annotations


def deadband(value: float, band: float) -> float:
    if not 0.0 <= band < 1.0:
        raise ValueError(f"deadband {band} must be in [0, 1)")
    v = max(-1.0, min(1.0, value))
    if abs(v) <= band:
        return 0.0
    return (abs(v) - band) / (1.0 - band) * (1.0 if v > 0 else -1.0)


def expo(value: float, amount: float) -> float:
    if not 0.0 <= amount <= 1.0:
        raise ValueError(f"expo {amount} must be in [0, 1]")
    v = max(-1.0, min(1.0, value))
    return amount * v**3 + (1.0 - amount) * v


def shape(value: float, band: float, amount: float) -> float:
    """Deadband first, then expo (QGC's order)."""
    return expo(deadband(value, band), amount)
