"""Mode and arm selection as explicit state transitions.

States: ``mode`` in {cartesian, joint, base} x ``arm`` in the robot's arms (``arms``, in the description's order;
the default robot's two when not given). A request to change either is
stored as *pending*; it takes effect only when the arms are at rest (the controller stops commanding motion
while a switch is pending), so a switch never happens mid-motion (``MODE_SWITCH_PENDING`` meanwhile).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from onboard.config import default_value

MODES = ("cartesian", "joint", "base")


class UnknownModeError(ValueError):
    """A mode or arm name that is not one of MODES / the robot's arms."""


@dataclass
class ModeState:
    mode: str = "cartesian"
    arm: str | None = None          # None: the first of ``arms``
    pending_mode: str | None = None
    pending_arm: str | None = None
    arms: tuple[str, ...] = field(default_factory=lambda: default_value("robot", "arms"))

    def __post_init__(self) -> None:
        if self.arm is None and self.arms:
            self.arm = self.arms[0]
        if self.arm not in self.arms:
            raise UnknownModeError(f"arm {self.arm!r} is not one of {', '.join(self.arms)}")
        if self.mode not in MODES:
            raise UnknownModeError(f"mode {self.mode!r} is not one of {', '.join(MODES)}")

    def request(self, mode: str | None = None, arm: str | None = None) -> None:
        if mode is not None:
            if mode not in MODES:
                raise UnknownModeError(f"mode {mode!r} is not one of {', '.join(MODES)}")
            self.pending_mode = None if mode == self.mode else mode
        if arm is not None:
            if arm not in self.arms:
                raise UnknownModeError(f"arm {arm!r} is not one of {', '.join(self.arms)}")
            self.pending_arm = None if arm == self.arm else arm

    @property
    def pending(self) -> bool:
        return self.pending_mode is not None or self.pending_arm is not None

    def update(self, at_rest: bool) -> bool:
        """Apply the pending switch if the arms are at rest; True if the state changed."""
        if not self.pending or not at_rest:
            return False
        if self.pending_mode is not None:
            self.mode, self.pending_mode = self.pending_mode, None
        if self.pending_arm is not None:
            self.arm, self.pending_arm = self.pending_arm, None
        return True

    def other_arm(self) -> str:
        """The next arm in order (cyclic); a robot with one arm keeps it."""
        arms = self.arms
        return arms[(arms.index(self.pending_arm or self.arm) + 1) % len(arms)]
