"""Safety supervisor settings (section ``[safety]``), validated at load.

Walls (paper 4.2, eq. 2-4) are boxes ``lower <= p - p0 <= upper`` in each arm's base frame (``<arm>_base``).
The long-arm box is the paper's 2.4 m x 1.3 m x 1.0 m experiment box, placed around the turret so that the
``folded`` and ``extended`` presets are inside (x from 0.9 m behind to 1.5 m ahead, y +-0.65 m, z from 0.35 m
below the turret base, i.e. below the ground, to 0.65 m above). Self-collision (paper 4.3): threshold 0.05 m,
``d0`` slightly below it; the ground has its own smaller pair because picking objects off the ground
brings the gripper close to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from onboard.config import ConfigError, rng

Vec3 = tuple[float, float, float]
_FLAT_LOWER, _FLAT_UPPER = "_wall_lower_m", "_wall_upper_m"


@dataclass(frozen=True)
class WallBox:
    """The wall box of an arm other than our robot's two (``[safety.arm_walls.<arm>]``), in the arm's base frame
    (its SRDF chain's base link). Also MAVLink parameters: ``WALL_<n>_XMIN`` ... ``WALL_<n>_ZMAX``, ``n`` the arm's
    index in ``[robot].arms`` (``onboard/service/service_params.py``; ours are ``WALL_L_*`` and ``WALL_S_*``)."""

    lower_m: Vec3 = field(default=(-0.5, -0.5, -0.5), metadata=rng(-10.0, 10.0))
    upper_m: Vec3 = field(default=(0.5, 0.5, 0.5), metadata=rng(-10.0, 10.0))


@dataclass(frozen=True)
class SafetyConfig:
    # 1. watchdog and authority
    stale_input_s: float = field(default=0.3, metadata=rng(0.01, 10.0))
    link_lost_s: float = field(default=3.0, metadata=rng(0.1, 60.0))
    neutral_tolerance: float = field(default=0.05, metadata=rng(0.0, 0.5))
    # 4. workspace walls, per arm, in the arm base frame (m)
    long_arm_wall_lower_m: Vec3 = field(default=(-0.9, -0.65, -0.35), metadata=rng(-10.0, 10.0))
    long_arm_wall_upper_m: Vec3 = field(default=(1.5, 0.65, 0.65), metadata=rng(-10.0, 10.0))
    short_arm_wall_lower_m: Vec3 = field(default=(-0.2, -0.5, -0.35), metadata=rng(-10.0, 10.0))
    short_arm_wall_upper_m: Vec3 = field(default=(0.9, 0.5, 0.6), metadata=rng(-10.0, 10.0))
    arm_walls: dict[str, WallBox] = field(default_factory=dict)   # another robot's arms (issue 15)
    wall_extra_frames: tuple[str, ...] = ()  # frames walled besides the tools (e.g. an arm's wrist)
    wall_brake_accel_m_s2: float = field(default=1.5, metadata=rng(0.01, 100.0))
    wall_tolerance_m: float = field(default=0.0005, metadata=rng(0.0, 0.01))
    # 5. self-collision (paper 4.3) and ground
    threshold_m: float = field(default=0.05, metadata=rng(0.001, 0.5))
    d0_m: float = field(default=0.04, metadata=rng(0.0, 0.5))
    ground_threshold_m: float = field(default=0.03, metadata=rng(0.001, 0.5))
    ground_d0_m: float = field(default=0.02, metadata=rng(0.0, 0.5))
    collision_watch_m: float = field(default=0.1, metadata=rng(0.001, 1.0))
    collision_brake_accel_m_s2: float = field(default=1.5, metadata=rng(0.01, 100.0))
    # measured-state protection (onboard/safety/measured.py): how far the drives' measured configuration may
    # be below d0 / outside a wall before a protective stop; the following-error bounds derive from the first
    measured_distance_tolerance_m: float = field(default=0.005, metadata=rng(0.0005, 0.05))
    measured_wall_tolerance_m: float = field(default=0.005, metadata=rng(0.0005, 0.05))
    # 6. joint gate
    joint_margin_rad: float = field(default=0.02, metadata=rng(0.0, 0.5))
    velocity_scale: float = field(default=1.0, metadata=rng(0.01, 1.0))
    arm_accel_limit_rad_s2: float = field(default=8.0, metadata=rng(0.01, 1000.0))
    # emergency brake of the final check, as a multiple of the acceleration limits (quick-stop deceleration)
    quick_stop_accel_scale: float = field(default=6.0, metadata=rng(1.0, 50.0))
    flipper_accel_limit_rad_s2: float = field(default=4.0, metadata=rng(0.01, 1000.0))
    gripper_accel_limit_m_s2: float = field(default=1.0, metadata=rng(0.001, 100.0))
    track_velocity_limit_rad_s: float = field(default=12.0, metadata=rng(0.0, 200.0))
    track_accel_limit_rad_s2: float = field(default=12.0, metadata=rng(0.01, 1000.0))
    track_quick_stop_rad_s2: float = field(default=30.0, metadata=rng(0.01, 1000.0))

    def wall_box(self, arm: str) -> tuple[Vec3, Vec3]:
        """``arm``'s box (lower, upper): our arms' keys, or ``[safety.arm_walls.<arm>]``; a ConfigError naming
        the key to give when the arm has neither."""
        if arm in OWN_ARMS:
            return getattr(self, arm + _FLAT_LOWER), getattr(self, arm + _FLAT_UPPER)
        box = self.arm_walls.get(arm)
        if box is None:
            raise ConfigError(f"safety: no wall box for arm {arm!r}: give [safety.arm_walls.{arm}] lower_m and "
                              "upper_m (in the arm's base frame)")
        return box.lower_m, box.upper_m

    def wall_keys(self, arm: str) -> tuple[str, str]:
        """The configuration keys of ``arm``'s box (lower, upper), as :meth:`wall_box` reads them: what an operator
        sets to move that arm's walls."""
        if arm in OWN_ARMS:
            return f"safety.{arm}_wall_lower_m", f"safety.{arm}_wall_upper_m"
        return f"safety.arm_walls.{arm}.lower_m", f"safety.arm_walls.{arm}.upper_m"

    def validate(self) -> None:
        for arm in self.arm_walls:
            if arm in OWN_ARMS:
                raise ConfigError(f"safety.arm_walls.{arm}: this arm's walls are safety.{arm}_wall_lower_m and "
                                  f"safety.{arm}_wall_upper_m (also MAVLink parameters)")
            lo, hi = self.wall_box(arm)
            for i, axis in enumerate("xyz"):
                if lo[i] >= hi[i]:
                    raise ConfigError(f"safety.arm_walls.{arm}.lower_m[{i}] = {lo[i]} ({axis}) must be below "
                                      f"safety.arm_walls.{arm}.upper_m[{i}] = {hi[i]}")
        for arm in OWN_ARMS:
            lo, hi = self.wall_box(arm)
            for i, axis in enumerate("xyz"):
                if lo[i] >= hi[i]:
                    raise ConfigError(f"safety.{arm}_wall_lower_m[{i}] = {lo[i]} ({axis}) must be below "
                                      f"safety.{arm}_wall_upper_m[{i}] = {hi[i]}")
        if self.d0_m >= self.threshold_m:
            raise ConfigError(f"safety.d0_m = {self.d0_m}: must be below "
                              f"safety.threshold_m = {self.threshold_m}")
        if self.ground_d0_m >= self.ground_threshold_m:
            raise ConfigError(f"safety.ground_d0_m = {self.ground_d0_m}: must be below "
                              f"safety.ground_threshold_m = {self.ground_threshold_m}")
        if self.collision_watch_m < max(self.threshold_m, self.ground_threshold_m):
            raise ConfigError(f"safety.collision_watch_m = {self.collision_watch_m}: "
                              "must be >= the thresholds")
        for fr in self.wall_extra_frames if not self.arm_walls else ():   # another robot: Walls asks its model
            if not any(fr.startswith(arm + "_") for arm in OWN_ARMS):
                raise ConfigError(f"safety.wall_extra_frames: {fr!r} is not a frame of {' or '.join(OWN_ARMS)}")


# the project robot's arms, whose walls are the flat keys <arm>_wall_lower_m / <arm>_wall_upper_m above (also
# MAVLink parameters WALL_L_* / WALL_S_*); every other arm's are [safety.arm_walls.<arm>]
OWN_ARMS: tuple[str, ...] = tuple(f.name[: -len(_FLAT_LOWER)] for f in fields(SafetyConfig)
                                  if f.name.endswith(_FLAT_LOWER))
