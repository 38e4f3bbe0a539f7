"""Stock MAVSDK (the ``mavsdk`` wheel, as a new user would use it) against the real onboard service: connect,
read all parameters, set one, arm, manual control, cancel a preset switch, disarm, kill.

MAVSDK sends NaN in every command parameter it does not use, reads integer parameters bytewise for a
generic autopilot, and sends COMMAND_CANCEL to stop a long-running command: all of it must work."""

import json
import threading
import time

import pytest
from service_harness import ServiceRun

mavsdk = pytest.importorskip("mavsdk", reason="mavsdk not installed (pip install -e '.[dev]')")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.manual_control import ManualControl  # noqa: E402
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402

from onboard.link import constants as C  # noqa: E402

MAVSDK_SYSID, MAVSDK_COMPID = 245, 190      # MAVSDK's ground-station identity


def _wait(pred, timeout_s, what):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class MavsdkSession:
    """MAVSDK connected to a running service, holding neutral sticks at 50 Hz like a stock joystick client."""

    def __init__(self, run: ServiceRun) -> None:
        self.run = run
        self.drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.drone.add_any_connection(f"udpout://127.0.0.1:{run.port}")
        self.system = self.drone.first_autopilot(10.0)
        assert self.system is not None and self.system.get_system_id() == 1
        self.stop = threading.Event()
        self.manual = ManualControl(self.system)
        threading.Thread(target=self._sticks, daemon=True).start()

    def _sticks(self) -> None:
        while not self.stop.is_set():
            self.manual.set_manual_control_input(0.0, 0.0, 0.0, 0.0)   # neutral (z is centred at 0 here)
            time.sleep(0.02)

    def arm(self) -> None:
        svc = self.run.svc
        self.run.wait_for(lambda: svc.link.heartbeat_age_s(MAVSDK_SYSID) < 2.0, 5.0, "MAVSDK heartbeats")
        Action(self.system).arm()                                 # NaN in params 2..7
        self.run.wait_for(lambda: svc.armed and svc.link.owner_sysid == MAVSDK_SYSID, 5.0, "armed by MAVSDK")

    def close(self) -> None:
        self.stop.set()
        time.sleep(0.05)
        self.drone.destroy()


@pytest.mark.serial
def test_stock_mavsdk_connects_reads_all_params_sets_one_arms_drives_disarms_and_kills(tmp_path):
    run = ServiceRun(tmp_path)
    svc = run.svc
    s = None
    try:
        inputs0 = svc.link.counters.valid_inputs
        s = MavsdkSession(run)
        params = Param(s.system).get_all_params()                 # the full list, right values
        got = {p.name: p.value for p in params.float_params} | {p.name: p.value for p in params.int_params}
        assert set(got) == set(svc.params.names())
        assert all(abs(got[n] - float(v)) < 1e-6 * max(1.0, abs(float(v))) for n, v in svc.params.values().items())

        Param(s.system).set_param_float("BTN15_FN", 3.0)          # MISC1 -> a function
        run.wait_for(lambda: svc.params.get("BTN15_FN") == 3, 5.0, "BTN15_FN set")
        time.sleep(0.3)
        assert run.thread.is_alive(), f"a PARAM_SET ended the service: {run.error!r}"

        s.arm()
        run.wait_for(lambda: svc.link.counters.valid_inputs > inputs0 + 20, 5.0, "MAVSDK manual control")
        Action(s.system).disarm()
        run.wait_for(lambda: not svc.armed, 5.0, "disarmed")
        Action(s.system).kill()                                   # ARM_DISARM 0 + 21196: an emergency stop
        run.wait_for(lambda: svc.supervisor.operator.estop_latched, 5.0, "E-STOP latched by kill()")
        assert svc.link.counters.handler_errors == 0 and svc.link.alive() and run.thread.is_alive()
    finally:
        if s is not None:
            s.close()
        run.stop()


@pytest.mark.serial
def test_stock_mavsdk_cancels_a_running_preset_switch(tmp_path):
    run = ServiceRun(tmp_path)
    s = None
    try:
        s = MavsdkSession(run)
        s.arm()
        direct = MavlinkDirect(s.system)
        acks: list[dict] = []
        direct.subscribe_message("COMMAND_ACK", lambda msg, *_: acks.append(json.loads(msg.fields_json)))

        def seen(result):
            return any(a["command"] == C.DUALARM_CMD_PRESET_SWITCH and a["result"] == result for a in acks)

        switch = {"target_system": 1, "target_component": 1, "command": C.DUALARM_CMD_PRESET_SWITCH,
                  "confirmation": 0, "param1": 0, "param2": 1, "param3": 0, "param4": 0, "param5": 0,
                  "param6": 0, "param7": 0}
        direct.send_message(MavlinkMessage("COMMAND_LONG", MAVSDK_SYSID, MAVSDK_COMPID, 1, 1, json.dumps(switch)))
        _wait(lambda: seen(C.MAV_RESULT_IN_PROGRESS), 10.0, "the switch IN_PROGRESS")
        cancel = {"target_system": 1, "target_component": 1, "command": C.DUALARM_CMD_PRESET_SWITCH}
        direct.send_message(MavlinkMessage("COMMAND_CANCEL", MAVSDK_SYSID, MAVSDK_COMPID, 1, 1, json.dumps(cancel)))
        _wait(lambda: seen(C.MAV_RESULT_CANCELLED) or seen(C.MAV_RESULT_FAILED) or seen(C.MAV_RESULT_ACCEPTED),
              10.0, "the switch's final answer")
        assert seen(C.MAV_RESULT_CANCELLED), f"the switch ended before it could be cancelled: {acks}"
        assert run.thread.is_alive()
    finally:
        if s is not None:
            s.close()
        run.stop()
