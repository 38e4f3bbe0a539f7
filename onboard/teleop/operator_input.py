"""What the operator asks for, in SI-free normalised units, as the link hands it to the control loop.

The link (``onboard/link``) turns a MAVLink ``MANUAL_CONTROL`` packet into an :class:`OperatorInput`: axes
scaled from [-1000, 1000] to [-1, 1] (an invalid axis, INT16_MAX on the wire, becomes 0.0 and is listed in
``invalid_axes``), button bits mapped through the ``BTNn_FN`` parameters to named functions. ``held`` is the
set of functions whose button is down in the latest packet; ``pressed`` the rising edges since the control
loop last took an input (edges are accumulated, never lost between ticks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

# Button functions (values of the BTNn_FN parameters, by name). "held" functions act while down,
# the others act on the rising edge.
HELD_FUNCTIONS = ("deadman", "track_forward", "track_backward", "track_left", "track_right",
                  "flipper_front_up", "flipper_front_down", "flipper_rear_up", "flipper_rear_down",
                  "gripper_open", "gripper_close")
EDGE_FUNCTIONS = ("estop", "estop_reset", "arm_toggle", "mode_cartesian", "mode_joint", "mode_base",
                  "preset_folded", "preset_extended", "select_other_arm", "fault_reset")
BUTTON_FUNCTIONS = ("none",) + HELD_FUNCTIONS + EDGE_FUNCTIONS
# Functions that move something while held (joint mode: holding a preset button moves the selected arm toward
# it, paper eq. 1). None of them may be held when motion is (re)enabled: arming, a reset, leaving
# WAIT_FOR_NEUTRAL (onboard/safety/operator_state.py).
MOTION_FUNCTIONS = frozenset(HELD_FUNCTIONS) - {"deadman"} | {"preset_folded", "preset_extended"}


@dataclass(frozen=True)
class OperatorInput:
    stamp_s: float                      # monotonic receive time of the packet (time.monotonic())
    source_sysid: int = 255             # MAVLink system id of the ground station that sent it
    x: float = 0.0                      # stick: forward (+) / back, in [-1, 1]
    y: float = 0.0                      # stick: right (+) / left
    z: float = 0.0                      # stick: up (+) / down
    r: float = 0.0                      # stick: tool yaw (Cartesian) / turn rate (base), clockwise +
    held: frozenset[str] = field(default_factory=frozenset)
    pressed: frozenset[str] = field(default_factory=frozenset)
    invalid_axes: frozenset[str] = field(default_factory=frozenset)
    seq: int = 0                        # count of valid inputs received from the link so far

    def sticks_neutral(self, tol: float = 0.05) -> bool:
        """Every stick within ``tol`` of centre; a NaN is not neutral (``max()`` would skip it)."""
        return all(abs(v) <= tol for v in (self.x, self.y, self.z, self.r))
