"""A start that fails (here: the drives' configuration cannot finish in its time) releases what it had started:
the twin's thread, the MAVLink link, the buses and the log. Before, the shutdown that followed tried to hold a
setpoint that did not exist yet (IndexError) and skipped the rest, so every failed start left a twin stepping
its physics in the process, and the next tests of the run starved behind them."""

from __future__ import annotations

import os
import threading

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402

from onboard.service.app import OnboardService, StartupError  # noqa: E402
from onboard.service.config import load_config  # noqa: E402
from tests.service_harness import free_udp_port  # noqa: E402

pytestmark = pytest.mark.serial


def test_a_failed_start_leaves_no_thread_running(tmp_path):
    before = {t.ident for t in threading.enumerate()}
    # too short for 18 drives; the configured time itself (the twin's tolerant times would raise it to 20 s)
    cfg = load_config(overrides={"motors": {"bring_up_timeout_s": 0.05}, "loop": {"sim_tolerant_timeouts": False}})
    svc = OnboardService(cfg, sim=True, mavlink_url=f"udpin:127.0.0.1:{free_udp_port()}",
                         log_path=tmp_path / "run.mcap", param_file=tmp_path / "params.json")
    with pytest.raises(StartupError, match="bring-up"):
        svc.start()
    assert svc.sim_robot is not None and svc.link is not None   # they had been started
    svc.shutdown()
    left = [t for t in threading.enumerate() if t.ident not in before and t.is_alive()]
    for t in left:
        t.join(2.0)
    left = [t.name for t in left if t.is_alive()]
    assert left == [], f"threads left running after a failed start: {left}"
    assert (tmp_path / "run.mcap").stat().st_size > 0
