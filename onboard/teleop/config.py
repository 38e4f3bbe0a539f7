"""Teleoperation settings (section ``[teleop]`` of the configuration), validated at load.

Defaults: Cartesian tool speed 0.25 m/s, the reduced-speed TCP limit of industrial robots (ISO 10218-1 5.6);
joint mode gains are the paper's eq. 1 constants (0.1 rad per 50 ms tick, gain 2 inside tanh).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from onboard.config import ConfigError, choice, default_value, rng


@dataclass(frozen=True)
class TeleopConfig:
    # input shaping
    deadband: float = field(default=0.05, metadata=rng(0.0, 0.5))
    # Cartesian mode (paper 4.1, mode 1)
    max_tool_speed_m_s: float = field(default=0.25, metadata=rng(0.0, 2.0))
    max_tool_yaw_rate_rad_s: float = field(default=0.5, metadata=rng(0.0, 3.0))
    tool_accel_m_s2: float = field(default=1.0, metadata=rng(0.01, 20.0))
    orientation_weight_m_rad: float = field(default=0.3, metadata=rng(0.0, 2.0))
    orientation_gain_1_s: float = field(default=2.0, metadata=rng(0.0, 50.0))
    damping_min: float = field(default=0.002, metadata=rng(0.0, 1.0))
    damping_max: float = field(default=0.08, metadata=rng(0.0, 1.0))
    singularity_decelerate_condition: float = field(default=60.0, metadata=rng(1.0, 1e6))
    singularity_halt_condition: float = field(default=200.0, metadata=rng(1.0, 1e6))
    # joint mode (paper 4.1, mode 2, eq. 1)
    joint_step_rad: float = field(default=0.1, metadata=rng(0.0, 1.0))
    joint_gain: float = field(default=2.0, metadata=rng(0.0, 100.0))
    joint_period_s: float = field(default=0.05, metadata=rng(0.001, 1.0))
    joint_tolerance_rad: float = field(default=0.005, metadata=rng(1e-6, 0.5))
    # base mode
    max_base_speed_m_s: float = field(default=0.5, metadata=rng(0.0, 5.0))
    max_turn_rate_rad_s: float = field(default=1.0, metadata=rng(0.0, 5.0))
    base_accel_m_s2: float = field(default=0.5, metadata=rng(0.01, 10.0))
    turn_accel_rad_s2: float = field(default=1.5, metadata=rng(0.01, 20.0))
    track_gauge_m: float = field(default=0.44, metadata=rng(0.05, 5.0))
    sprocket_radius_m: float = field(default=0.09, metadata=rng(0.01, 1.0))
    flipper_speed_rad_s: float = field(default=0.5, metadata=rng(0.0, 3.0))
    gripper_speed_m_s: float = field(default=0.02, metadata=rng(0.0, 0.5))
    # state machine
    rest_speed_rad_s: float = field(default=1e-3, metadata=rng(0.0, 1.0))
    initial_mode: str = field(default="cartesian", metadata=choice("cartesian", "joint", "base"))
    # an arm of the robot's description (checked by the controller; default: the project robot's, default.toml)
    initial_arm: str = field(default_factory=lambda: default_value("teleop", "initial_arm"))

    def validate(self) -> None:
        if self.singularity_halt_condition <= self.singularity_decelerate_condition:
            raise ConfigError(f"teleop.singularity_halt_condition = {self.singularity_halt_condition}: "
                              "must be above teleop.singularity_decelerate_condition = "
                              f"{self.singularity_decelerate_condition}")
        if self.damping_max < self.damping_min:
            raise ConfigError(f"teleop.damping_max = {self.damping_max}: must be >= teleop.damping_min")
