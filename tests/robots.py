"""The robots the suite runs on (issue 15): ours (``models/dualarm/dualarm.urdf``) and Baxter as published in
``example-robot-data`` with its hand-written ``models/baxter/robot.toml``. A test module takes the ``robot``
fixture (``tests/conftest.py``, parametrised over :data:`ROBOTS`) to run on each; the four-arm test robot
(``models/quadarm``) is the third."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from onboard.config import REPO_ROOT
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig

ROBOTS = ("dualarm", "baxter", "quadarm")


_SAFETY: dict[int, SafetyConfig] = {}


@cache
def load_robot(name: str) -> tuple[RobotModel, Presets]:
    """(model, presets) of ``name``, loaded once per test process."""
    if name == "dualarm":
        m = RobotModel()
        _SAFETY[id(m)] = SafetyConfig()
        return m, Presets(m)
    from onboard.service.config import load_config

    cfg = load_config(REPO_ROOT / "models" / name / "robot.toml")
    m = RobotModel.from_config(cfg)
    _SAFETY[id(m)] = cfg.safety
    return m, Presets(m, cfg.model.path(cfg.model.presets))


def robot_safety(model: RobotModel) -> SafetyConfig:
    """The safety configuration of a model :func:`load_robot` gave (ours: the defaults; another robot: its
    file's, with its wall boxes)."""
    return _SAFETY[id(model)]


def start_configuration(p: Presets, m: RobotModel) -> np.ndarray:
    """Each arm in the preset the service starts it in."""
    return p.full_configuration({a: p.start(a) for a in m.arms})


def preset_combinations(m: RobotModel, p: Presets, by_name: bool = False) -> list[np.ndarray]:
    """Every combination of the arms' presets, as full configurations: each arm's in the files' order, or
    sorted by name (``by_name``)."""
    combos: list[dict[str, str]] = [{}]
    for a in m.arms:
        combos = [{**c, a: n} for c in combos for n in (p.names(a) if by_name else p.in_order(a))]
    return [p.full_configuration(c) for c in combos]



def robot_fixtures():
    """(``model``, ``presets``) fixtures of the parametrised robot (``robot``, ``conftest.py``), for a module that
    runs on every robot: ``model, presets = robot_fixtures()`` replaces the session fixtures of ours."""

    @pytest.fixture(scope="module", name="model")
    def _model(robot):
        return robot[0]

    @pytest.fixture(scope="module", name="presets")
    def _presets(robot):
        return robot[1]

    return _model, _presets
