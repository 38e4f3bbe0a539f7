"""The ground station's headless --script mode against the real onboard endpoint, over UDP loopback."""

import json
import os
import stat
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from test_link_util import make_endpoint  # noqa: E402

from groundstation.app import AppOptions, run  # noqa: E402
from groundstation.cli import main as gs_main  # noqa: E402
from groundstation.gcs_link import replay_record  # noqa: E402
from groundstation.hud import render_png  # noqa: E402
from onboard.link import endpoint as ep_mod  # noqa: E402
from onboard.link.telemetry import TelemetrySnapshot  # noqa: E402

SCRIPT = """
duration_s = 2.2
[[step]]
at_s = 0.0
sticks = { x = 0.4, y = -0.2 }
hold = ["LB"]
[[step]]
at_s = 0.2
command = "arm"
[[step]]
at_s = 0.6
press = ["A"]
[[step]]
at_s = 0.8
command = { name = "preset", arm = "long", preset = "extended" }
"""


class RobotSide:
    """Just enough of the onboard service to answer: arms, runs a 'preset switch' with progress, reports."""

    def __init__(self, ep):
        self.ep = ep
        self.inputs = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.loop, daemon=True)

    def loop(self):
        preset, progress = None, 0.0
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
            if preset is not None:
                progress += 0.1
                if progress < 1.0:
                    self.ep.ack(preset, ep_mod.IN_PROGRESS, progress=progress)
                else:
                    self.ep.ack(preset, ep_mod.ACCEPTED, text="preset extended reached")
                    preset = None
            codes = ("WALL_CONTACT",) if self.ep.armed else ("DISARMED",)
            self.ep.send_telemetry(TelemetrySnapshot(
                active_codes=codes,
                long_walls=frozenset({"x_max", "z_min"}) if self.ep.armed else frozenset(),
                min_distance_m=(0.12, 0.04), threshold_m=0.05, collision_state=(0, 1),
                min_pair="short_arm_l5|base", watchdog_ok=True, deadman=True,
                planner_state="moving" if preset else "idle",
                planner_progress=progress if preset else 0.0, can_state="ok", can_bus_load=0.35,
                can_nodes_ok_mask=0xFFFF, can_nodes_expected=18, selected_arm=0))
            time.sleep(0.05)


def test_scripted_session_arms_drives_switches_preset_and_records_what_came_back(tmp_path):
    ep = make_endpoint(tmp_path)
    ep.start()
    robot = RobotSide(ep)
    robot.thread.start()
    script = tmp_path / "session.toml"
    script.write_text(SCRIPT)
    record = tmp_path / "record.json"
    png = tmp_path / "hud_live.png"
    try:
        result = run(AppOptions(url=f"udpout:127.0.0.1:{ep.local_address[1]}", script=str(script),
                                record=str(record), hud_png=str(png), settle_s=3.0))
    finally:
        robot.stop.set()
        robot.thread.join()
        ep.stop()
    by_name = {c["name"]: c for c in result["commands"]}
    assert by_name["arm"]["result"] == "ACCEPTED"
    preset = by_name["preset long_arm 1"]
    assert preset["result"] == "ACCEPTED" and 5 in [a[1] for a in preset["acks"]]   # IN_PROGRESS seen
    assert result["armed_seen"] == [False, True] or result["armed_seen"] == [True]
    assert "WALL_CONTACT" in result["safety_codes_seen"]
    assert any("preset extended reached" in t for t in result["statustext"])
    assert any(abs(i.x - 0.4) < 1e-9 and abs(i.y + 0.2) < 1e-9 and "deadman" in i.held for i in robot.inputs)
    assert any("mode_cartesian" in i.pressed for i in robot.inputs)
    recorded = json.loads(record.read_text())["messages"]
    assert any(m["type"] == "GCS_SENT_INPUT" and m["fields"]["x"] == 0.4 for m in recorded) and png.exists()
    assert result["link"]["lost"] == 0


def test_hud_renders_headless_from_a_recorded_telemetry_stream(tmp_path):
    ep = make_endpoint(tmp_path)
    ep.start()
    robot = RobotSide(ep)
    robot.thread.start()
    script = tmp_path / "s.toml"
    script.write_text(SCRIPT)
    record = tmp_path / "record.json"
    try:
        run(AppOptions(url=f"udpout:127.0.0.1:{ep.local_address[1]}", script=str(script), record=str(record),
                       settle_s=3.0))
        ep.statustext(4, "wall contact: long arm x_max")
    finally:
        robot.stop.set()
        robot.thread.join()
        ep.stop()
    state, last = replay_record(record)
    assert state.sticks == (0.0, 0.0, 0.0, 0.0)              # the script ends with neutral sticks
    assert state.armed and "WALL_CONTACT" in state.codes() and state.wall_names(0) == ["x_max", "z_min"]
    assert state.collision_state == (0, 1) and abs(state.threshold_m - 0.05) < 1e-6
    out = render_png(state, tmp_path / "hud.png", now_s=last)
    import pygame

    img = pygame.image.load(str(out))
    assert img.get_size() == (1100, 720)
    # the status bar's ARMED text is red, the touched x_max wall cell amber
    reds = sum(1 for x in range(20, 160) for y in range(18, 50) if img.get_at((x, y))[:3] == (230, 60, 60))
    assert reds > 50
    assert img.get_at((740 + 90 + 82 + 5, 80 + 24 + 3))[:3] == (240, 180, 40)


def test_keygen_command_writes_a_0600_key(tmp_path):
    path = tmp_path / "gcs.key"
    assert gs_main(["keygen", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(path.read_bytes()) == 32
    assert gs_main(["keygen", str(path)]) == 1                      # refuses to overwrite
