"""The robot a benchmark runs on (issue 15 item 5: the benchmarks for any valid description): ours by default,
another robot from its configuration file (``./run bench --config models/baxter/robot.toml model tick planner``,
figures in ``bench/results-<robot>.json``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig


@dataclass
class BenchRobot:
    name: str                 # "ours", or the configuration file's folder name ("baxter")
    model: RobotModel
    presets: Presets
    safety: SafetyConfig      # ours: the defaults; another robot: its file's (its wall boxes)
    start: np.ndarray         # every arm in the preset the service starts it in
    config: object | None     # the ServiceConfig of another robot (None: ours)

    @property
    def ours(self) -> bool:
        return self.config is None

    def preset_combinations(self) -> list[dict[str, str]]:
        """Every combination of the arms' presets (arm -> name; the first arm varies slowest, each arm's
        presets in ``Presets.names`` order: ours gives (long, short) in the order the benchmarks always used)."""
        combos: list[dict[str, str]] = [{}]
        for a in self.model.arms:
            combos = [{**c, a: n} for c in combos for n in self.presets.names(a)]
        return combos


def load(config: str | Path | None = None) -> BenchRobot:
    if config is None:
        m = RobotModel()
        p = Presets(m)
        cfg, safety, name = None, SafetyConfig(), "ours"
    else:
        from onboard.service.config import load_config

        cfg = load_config(config)
        m = RobotModel.from_config(cfg)
        p = Presets(m, cfg.model.path(cfg.model.presets))
        safety, name = cfg.safety, Path(config).resolve().parent.name
    start = p.full_configuration({a: p.start(a) for a in m.arms})
    return BenchRobot(name, m, p, safety, start, cfg)
