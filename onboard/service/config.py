"""The service's whole configuration: every layer's section, loaded from ``models/default.toml`` and an optional
user file whose keys override the defaults (``onboard run --config FILE``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from onboard.config import (
    DEFAULT_CONFIG_PATH,
    ConfigError,
    LoopConfig,
    ModelConfig,
    RobotConfig,
    load_section,
    read_toml,
    to_dict,
)
from onboard.link.config import LinkConfig
from onboard.motors.config import MotorsConfig
from onboard.planning.config import PlannerConfig
from onboard.record.config import RecordConfig
from onboard.safety.config import SafetyConfig
from onboard.teleop.config import TeleopConfig

SECTIONS: dict[str, type] = {
    "loop": LoopConfig,
    "model": ModelConfig,
    "robot": RobotConfig,
    "teleop": TeleopConfig,
    "safety": SafetyConfig,
    "planning": PlannerConfig,
    "motors": MotorsConfig,
    "link": LinkConfig,
    "record": RecordConfig,
}


@dataclasses.dataclass(frozen=True)
class ServiceConfig:
    loop: LoopConfig
    model: ModelConfig
    robot: RobotConfig
    teleop: TeleopConfig
    safety: SafetyConfig
    planning: PlannerConfig
    motors: MotorsConfig
    link: LinkConfig
    record: RecordConfig

    def to_log_dict(self) -> dict[str, Any]:
        """The effective configuration for ``/config``; walls also in the shape ``onboard log check`` reads
        (``safety.walls.<arm>.min_m / max_m``)."""
        d = to_dict(self)
        d["safety"]["walls"] = {
            arm: {"min_m": list(self.safety.wall_box(arm)[0]), "max_m": list(self.safety.wall_box(arm)[1])}
            for arm in self.robot.arms
        }
        s = self.safety
        accel = {}
        for j, n in self.motors.nodes.items():   # a prismatic joint is a gripper's (m/s^2); tracks: velocity only
            if j in self.robot.tracks:
                continue
            accel[j] = (s.gripper_accel_limit_m_s2 if n.lead_m > 0 else
                        s.flipper_accel_limit_rad_s2 if j in self.robot.flippers else s.arm_accel_limit_rad_s2)
        d["safety"]["max_joint_accel_rad_s2"] = accel
        return d


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: str | Path | Sequence[str | Path] | None = None,
                overrides: dict[str, Any] | None = None) -> ServiceConfig:
    """Defaults from ``models/default.toml``, then ``path``'s keys (several files: each overrides the ones before,
    e.g. a robot's file and a run's settings), then ``overrides`` (a nested dict)."""
    data = read_toml(DEFAULT_CONFIG_PATH)
    paths = [] if path is None else [path] if isinstance(path, (str, Path)) else list(path)
    for p in paths:
        own = read_toml(p)
        data = _merge(data, own)
        # a file that describes its own robot ([robot]) gives its own drives: its [motors.nodes] and
        # [motors.buses] replace ours instead of adding to them
        if "robot" in own:
            for key in ("nodes", "buses"):
                if key in own.get("motors", {}):
                    data["motors"][key] = own["motors"][key]
    if overrides:
        data = _merge(data, overrides)
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown configuration section(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    cfg = ServiceConfig(**{name: load_section(cls, data.get(name), name) for name, cls in SECTIONS.items()})
    _check_drive_joints(cfg)
    if cfg.robot.arms and cfg.teleop.initial_arm not in cfg.robot.arms:
        raise ConfigError(f"teleop.initial_arm = {cfg.teleop.initial_arm!r} is not one of [robot].arms "
                          f"({', '.join(cfg.robot.arms)})")
    return cfg


def _check_drive_joints(cfg: ServiceConfig) -> None:
    """Every ``[motors.nodes]`` entry names a moving joint of the configured URDF when any does (read as XML; a
    URDF that cannot be found or read is left to the model's loading, which names it)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(cfg.model.path(cfg.model.urdf)).getroot()
    except (ConfigError, OSError, ET.ParseError):
        return
    joints = [j.get("name") for j in root.findall("joint") if j.get("type") in ("revolute", "continuous",
                                                                                  "prismatic")]
    unknown = [j for j in cfg.motors.nodes if j not in joints]
    # none of them a joint of this URDF: the drive table is another robot's (e.g. ours while a command such as
    # `robot srdf` reads a URDF alone); `robot check` and the CAN master's bring-up name that
    if unknown and len(unknown) < len(cfg.motors.nodes):
        raise ConfigError(f"motors.nodes: unknown joint(s) {', '.join(unknown)}; known: {', '.join(joints)}")
