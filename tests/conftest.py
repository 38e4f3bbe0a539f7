"""Shared fixtures: one RobotModel per test process (loading costs ~50 ms)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pytest  # noqa: E402

from tests.robots import ROBOTS  # noqa: E402


@pytest.fixture(scope="session")
def model():
    from onboard.model import RobotModel

    return RobotModel()


@pytest.fixture(scope="session")
def presets(model):
    from onboard.model import Presets

    return Presets(model)


# the link's tests: an endpoint on a free loopback port and a raw pymavlink ground station that has sent a
# heartbeat (test files that need another kind define their own)
@pytest.fixture
def ep(tmp_path):
    from test_link_util import make_endpoint

    e = make_endpoint(tmp_path)
    e.start()
    yield e
    e.stop()


@pytest.fixture
def gcs(ep):
    from test_link_util import RawGcs

    g = RawGcs(ep.local_address[1])
    g.heartbeat()
    yield g
    g.close()


@pytest.fixture(scope="session", params=ROBOTS)
def robot(request):
    """(model, presets) of each robot the suite runs on (``tests/robots.py``): ours, Baxter as published and the
    four-arm test robot."""
    from tests.robots import load_robot

    return load_robot(request.param)
