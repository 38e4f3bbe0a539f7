"""Shared fixtures: one RobotModel per test process (loading costs ~50 ms)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def model():
    from onboard.model import RobotModel

    return RobotModel()


@pytest.fixture(scope="session")
def presets(model):
    from onboard.model import Presets

    return Presets(model)
