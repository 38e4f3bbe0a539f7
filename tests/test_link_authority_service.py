"""Authority through the real service: an e-stop from any station (gamepad button or MAVSDK/QGC kill) is
obeyed, and a stranger's forced arm never takes over an armed robot."""

import math
import time

import pytest
from service_harness import Operator, ServiceRun

from onboard.link import constants as C

NAN = math.nan


@pytest.mark.serial
def test_a_strangers_forced_arm_is_refused_and_its_gamepad_estop_is_obeyed(tmp_path):
    run = ServiceRun(tmp_path)
    owner = Operator(run.port).connect()
    stranger = Operator(run.port, sysid=200).connect()
    try:
        assert owner.arm() == 0
        forced = stranger.command(400, 1.0, C.ARM_DISARM_FORCE_MAGIC, NAN, NAN, NAN, NAN, NAN)[-1]
        assert forced.result == C.MAV_RESULT_TEMPORARILY_REJECTED
        assert run.svc.link.owner_sysid == 255 and run.svc.armed
        stranger.hold("GUIDE")                               # the e-stop button of the second station
        run.wait_for(lambda: run.svc.supervisor.operator.estop_latched, 5.0, "E-STOP from the stranger's button")
        assert run.svc.link.counters.estop_from_non_owner >= 1
        assert run.svc.link.owner_sysid == 255               # stopping is not taking over
    finally:
        stranger.close()
        owner.close()
        run.stop()


@pytest.mark.serial
def test_a_strangers_kill_is_an_emergency_stop(tmp_path):
    run = ServiceRun(tmp_path)
    owner = Operator(run.port).connect()
    stranger = Operator(run.port, sysid=200).connect()
    try:
        assert owner.arm() == 0
        acks = stranger.command(400, 0.0, C.ARM_DISARM_FORCE_MAGIC, NAN, NAN, NAN, NAN, NAN)
        assert acks[-1].result == C.MAV_RESULT_ACCEPTED
        run.wait_for(lambda: run.svc.supervisor.operator.estop_latched, 5.0, "E-STOP from the stranger's kill")
        time.sleep(0.2)
        assert any("E-STOP" in t for t in stranger.statustexts() + owner.statustexts())
    finally:
        stranger.close()
        owner.close()
        run.stop()
