"""The ground station's headless --script mode against the real onboard endpoint, over UDP loopback, on each
robot the suite runs on (``robot``): the vehicle names itself in DUALARM_ROBOT_INFO (its arms, joints and
presets, as the service reports them: ``onboard.service.reporter.robot_info``), the script names the robot's
last arm and that arm's second preset (the model's names; the presets' numbers are their order in the robot's
files), the vehicle touches walls with its last arm, and the HUD is rendered from the recording with the
vehicle's arm count."""

import copy
import json
import math
import os
import stat
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from test_link_util import make_endpoint  # noqa: E402

from groundstation.app import AppOptions, run  # noqa: E402
from groundstation.cli import main as gs_main  # noqa: E402
from groundstation.gcs_link import replay_record  # noqa: E402
from groundstation.hud import AMBER, RED, render_png  # noqa: E402
from onboard.link import endpoint as ep_mod  # noqa: E402
from onboard.link.telemetry import ArmTelemetry, RobotInfo, TelemetrySnapshot  # noqa: E402
from onboard.service.reporter import robot_info  # noqa: E402
from tests.robots import ROBOTS, load_robot  # noqa: E402

TELEMETRY_HZ = 50.0      # the vehicle's stream: one DUALARM_ROBOT_INFO item per period
TOUCHED = frozenset({"x_max", "z_min"})

SCRIPT = """
duration_s = {duration}
[[step]]
at_s = 0.0
sticks = {{ x = 0.4, y = -0.2 }}
hold = ["LB"]
[[step]]
at_s = 0.2
command = "arm"
[[step]]
at_s = 0.6
press = ["A"]
[[step]]
at_s = {named_at}
command = {{ name = "preset", arm = "{arm}", preset = "{preset}" }}
"""


def _per_arm(n: int, k: int, armed: bool) -> dict:
    """TelemetrySnapshot fields for ``n`` arms with arm ``k`` touching :data:`TOUCHED` (when armed) and limited by
    a collision (4 cm), the others free (12 cm): the first two arms in the messages' original fields, a third and
    fourth in ``more_arms`` (the MAVLink 2 extensions)."""
    walls = [TOUCHED if i == k and armed else frozenset() for i in range(n)] + [frozenset()]
    state = [int(i == k) for i in range(n)] + [0]
    dist = [0.04 if i == k else 0.12 for i in range(n)] + [math.nan]
    return {"long_walls": walls[0], "short_walls": walls[1], "collision_state": (state[0], state[1]),
            "min_distance_m": (dist[0], dist[1]),
            "more_arms": tuple(ArmTelemetry(walls=walls[i], collision_state=state[i], min_distance_m=dist[i])
                               for i in range(2, n))}


class RobotSide:
    """Just enough of the onboard service to answer: names itself, arms, runs a 'preset switch' with progress
    (its text names the preset the vehicle's numbers select), reports."""

    def __init__(self, ep, info: RobotInfo, pair: str):
        self.ep, self.info, self.pair = ep, info, pair
        self.inputs = []
        self.presets = []          # (arm, preset) numbers of the preset switches received
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.loop, daemon=True)

    def loop(self):
        preset, progress = None, 0.0
        n, k = len(self.info.arms), len(self.info.arms) - 1
        while not self.stop.is_set():
            inp = self.ep.take_input()
            if inp is not None:
                self.inputs.append(inp)
            for c in self.ep.take_commands():
                if c.kind == "arm":
                    self.ep.set_armed(True, c.source_sysid)
                    self.ep.ack(c, ep_mod.ACCEPTED)
                elif c.kind == "preset":
                    preset, progress = c, 0.0
                    self.presets.append((c.arm, c.preset))
            if preset is not None:
                progress += 0.1
                if progress < 1.0:
                    self.ep.ack(preset, ep_mod.IN_PROGRESS, progress=progress)
                else:
                    name = self.info.presets[preset.arm][preset.preset]
                    self.ep.ack(preset, ep_mod.ACCEPTED, text=f"preset {name} reached")
                    preset = None
            armed = self.ep.armed
            self.ep.send_telemetry(TelemetrySnapshot(
                joint_names=self.info.joints, active_codes=("WALL_CONTACT",) if armed else ("DISARMED",),
                **_per_arm(n, k, armed), threshold_m=0.05, min_pair=self.pair, watchdog_ok=True, deadman=True,
                planner_state="moving" if preset else "idle",
                planner_progress=progress if preset else 0.0, can_state="ok", can_bus_load=0.35,
                can_nodes_ok_mask=(1 << len(self.info.joints)) - 1, can_nodes_expected=len(self.info.joints),
                selected_arm=k))
            time.sleep(0.05)


@pytest.fixture(scope="module")
def session(robot, tmp_path_factory):
    """One scripted session per robot (both tests below read it): the preset step is due once the vehicle has
    had time to stream every DUALARM_ROBOT_INFO item (twice their count at the stream's rate, + 0.4 s)."""
    model, presets = robot
    info = robot_info(model, presets)
    k = len(info.arms) - 1
    named_at = round(2.0 * len(info.items()) / TELEMETRY_HZ + 0.4, 2)
    tmp = tmp_path_factory.mktemp("session")
    ep = make_endpoint(tmp, telemetry_rate_hz=TELEMETRY_HZ)
    ep.set_robot_info(info)
    ep.start()
    pair = model.min_distance(presets.full_configuration({a: presets.start(a) for a in model.arms}), model.arms[k])
    side = RobotSide(ep, info, f"{pair.body_arm}|{pair.body_other}"[:40])
    side.thread.start()
    script = tmp / "session.toml"
    # the names from the model (its arms, the arm's presets in the files' order: the dialect's numbers)
    arm, preset = model.arms[k], presets.in_order(model.arms[k])[1]
    script.write_text(SCRIPT.format(duration=named_at + 1.4, named_at=named_at, arm=arm, preset=preset))
    record, png = tmp / "record.json", tmp / "hud_live.png"
    try:
        result = run(AppOptions(url=f"udpout:127.0.0.1:{ep.local_address[1]}", script=str(script),
                                record=str(record), hud_png=str(png), settle_s=3.0))
    finally:
        side.stop.set()
        side.thread.join()
        ep.stop()
    return {"model": model, "presets": presets, "info": info, "k": k, "arm": arm, "preset": preset, "result": result,
            "record": record, "png": png, "side": side}


def test_scripted_session_arms_drives_switches_preset_and_records_what_came_back(session):
    result, k, side = session["result"], session["k"], session["side"]
    by_name = {c["name"]: c for c in result["commands"]}
    assert by_name["arm"]["result"] == "ACCEPTED"
    # the vehicle's last arm and its second preset, by their names: sent as the vehicle's numbers
    preset = by_name[f"preset {session['arm']} 1"]
    assert preset["result"] == "ACCEPTED" and 5 in [a[1] for a in preset["acks"]]   # IN_PROGRESS seen
    assert side.presets and set(side.presets) == {(k, 1)}
    assert any(f"preset {session['preset']} reached" in t for t in result["statustext"])
    assert result["armed_seen"] == [False, True] or result["armed_seen"] == [True]
    assert "WALL_CONTACT" in result["safety_codes_seen"]
    assert any(abs(i.x - 0.4) < 1e-9 and abs(i.y + 0.2) < 1e-9 and "deadman" in i.held for i in side.inputs)
    assert any("mode_cartesian" in i.pressed for i in side.inputs)
    recorded = json.loads(session["record"].read_text())["messages"]
    assert any(m["type"] == "GCS_SENT_INPUT" and m["fields"]["x"] == 0.4 for m in recorded)
    assert session["png"].exists()
    assert result["link"]["lost"] == 0


def _amber(img) -> np.ndarray:
    """(x, y) of every amber pixel of the walls and distance panel (a touched wall cell, a limited arm's
    distance bar; right of the safety codes, above the messages)."""
    import pygame

    a = pygame.surfarray.array3d(img)[740:, :500]
    return np.argwhere(np.all(a == np.array(AMBER), axis=2)) + np.array([740, 0])


def test_hud_renders_headless_from_a_recorded_telemetry_stream(session, tmp_path):
    """The replayed state has the vehicle's arms, joints and presets, the walls and collision state on its last
    arm only; the frame (the compact layout for more than two arms) lights two wall cells in that arm's row:
    below where the same cells are lit for its first arm."""
    import pygame

    model, presets, k, n = session["model"], session["presets"], session["k"], len(session["model"].arms)
    state, last = replay_record(session["record"])
    assert state.sticks == (0.0, 0.0, 0.0, 0.0)              # the script ends with neutral sticks
    assert state.arm_names == model.arms and state.joint_names == session["info"].joints
    assert all(state.preset_names(i) == tuple(presets.in_order(a)) for i, a in enumerate(model.arms))
    assert state.armed and "WALL_CONTACT" in state.codes()
    assert [state.wall_names(i) for i in range(n)] == [sorted(TOUCHED) if i == k else [] for i in range(n)]
    assert state.collision_state_all == tuple(int(i == k) for i in range(n)) and state.selected_arm == k
    assert abs(state.threshold_m - 0.05) < 1e-6
    img = pygame.image.load(str(render_png(state, tmp_path / "hud.png", now_s=last)))
    assert img.get_size() == (1100, 720)
    # the status bar's ARMED text is red
    reds = sum(1 for x in range(20, 160) for y in range(18, 50) if img.get_at((x, y))[:3] == RED)
    assert reds > 50
    # the same frame with the walls on the first arm instead: as many amber pixels, higher up
    first = copy.deepcopy(state)
    first.walls_all = tuple(state.walls_all[k] if i == 0 else 0 for i in range(n))
    first.walls = (first.walls_all + (0,))[:2]
    assert first.wall_names(0) == sorted(TOUCHED) and first.wall_names(k) == []
    other = pygame.image.load(str(render_png(first, tmp_path / "hud_first.png", now_s=last)))
    lit, lit_first = _amber(img), _amber(other)
    assert len(lit) > 1000 and len(lit) == len(lit_first)
    assert lit[:, 1].mean() > lit_first[:, 1].mean() + 20


@pytest.mark.parametrize("name", ROBOTS)
def test_a_step_naming_the_vehicles_arm_before_it_has_named_itself_is_sent_once_it_has(name, tmp_path):
    """A script whose preset step (the vehicle's last arm, its second preset, by name) is due at 0.3 s, before the
    vehicle's DUALARM_ROBOT_INFO has been streamed: the step is sent with the vehicle's numbers once the names are
    known (it was looked up in the project robot's names at once: UnknownActionError ended the session on every
    other robot)."""
    model, presets = load_robot(name)
    info = robot_info(model, presets)
    k = len(info.arms) - 1
    ep = make_endpoint(tmp_path, telemetry_rate_hz=TELEMETRY_HZ)
    ep.set_robot_info(info)
    ep.start()
    side = RobotSide(ep, info, "")
    side.thread.start()
    script = tmp_path / "early.toml"
    arm = model.arms[k]
    script.write_text(SCRIPT.format(duration=1.2, named_at=0.3, arm=arm, preset=presets.in_order(arm)[1]))
    try:
        result = run(AppOptions(url=f"udpout:127.0.0.1:{ep.local_address[1]}", script=str(script), hud=False,
                                settle_s=3.0))
    finally:
        side.stop.set()
        side.thread.join()
        ep.stop()
    by_name = {c["name"]: c for c in result["commands"]}
    assert by_name[f"preset {arm} 1"]["result"] == "ACCEPTED" and set(side.presets) == {(k, 1)}


def test_keygen_command_writes_a_0600_key(tmp_path):
    path = tmp_path / "gcs.key"
    assert gs_main(["keygen", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(path.read_bytes()) == 32
    assert gs_main(["keygen", str(path)]) == 1                      # refuses to overwrite


def _session(tmp_path, info: RobotInfo | None, side_info: RobotInfo, steps: str, duration: float = 1.5,
             settle_s: float = 3.0) -> tuple:
    """A scripted session against an endpoint that names itself with ``info`` (None: a vehicle without
    DUALARM_ROBOT_INFO) and answers like ``RobotSide``; (the run's result, the side)."""
    ep = make_endpoint(tmp_path, telemetry_rate_hz=TELEMETRY_HZ)
    if info is not None:
        ep.set_robot_info(info)
    ep.start()
    side = RobotSide(ep, side_info, "")
    side.thread.start()
    script = tmp_path / "steps.toml"
    script.write_text(f"duration_s = {duration}\n" + steps)
    try:
        result = run(AppOptions(url=f"udpout:127.0.0.1:{ep.local_address[1]}", script=str(script), hud=False,
                                settle_s=settle_s))
    finally:
        side.stop.set()
        side.thread.join()
        ep.stop()
    return result, side


def test_a_vehicle_without_robot_info_gets_the_step_at_once_with_the_project_robots_names(tmp_path):
    """Our names for a vehicle that says it has no DUALARM_ROBOT_INFO (MAV_CMD_REQUEST_MESSAGE: UNSUPPORTED):
    the held step is sent as soon as it says so, with our robot's numbers: the session ends 1 s after its last
    step, before the 3 s wait (``NAMES_WAIT_S``) would have run out."""
    model, presets = load_robot("dualarm")
    steps = ('[[step]]\nat_s = 0.1\ncommand = "arm"\n'
             '[[step]]\nat_s = 0.3\ncommand = { name = "preset", arm = "short", preset = "extended" }\n')
    result, side = _session(tmp_path, None, robot_info(model, presets), steps, duration=1.0, settle_s=1.0)
    by_name = {c["name"]: c for c in result["commands"]}
    assert by_name["preset short_arm 1"]["result"] == "ACCEPTED" and side.presets == [(1, 1)]
    assert result["command_errors"] == []


def test_a_name_the_vehicle_does_not_have_is_reported_and_the_session_goes_on(tmp_path):
    """A step naming a preset Baxter does not have is not sent and is named in the record (it used to raise out
    of the session); the next step, naming one it has, is sent."""
    model, presets = load_robot("baxter")
    info = robot_info(model, presets)
    arm = model.arms[1]
    steps = ('[[step]]\nat_s = 0.1\ncommand = "arm"\n'
             f'[[step]]\nat_s = 0.3\ncommand = {{ name = "preset", arm = "{arm}", preset = "folded" }}\n'
             f'[[step]]\nat_s = 0.5\ncommand = {{ name = "preset", arm = "{arm}", preset = '
             f'"{presets.in_order(arm)[1]}" }}\n')
    result, side = _session(tmp_path, info, info, steps, duration=1.5)
    assert len(result["command_errors"]) == 1 and "'folded'" in result["command_errors"][0], result["command_errors"]
    assert side.presets == [(1, 1)]
