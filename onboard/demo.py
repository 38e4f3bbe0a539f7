"""``./run demo``: the whole system, simulated, replaying the paper's experiments.

Starts ``onboard run --sim`` (emulated CiA 402 drives on pybullet, python-can virtual bus, MCAP log) and the
ground station in headless ``--script`` mode (MAVLink over UDP loopback), with a scripted session:

1. arm; drive the base (tracks forward, then a turn);
2. Cartesian motion of the long arm up into its virtual wall: it stops at the wall (paper 5.1), then backs off;
3. the long arm is folded again by a planned switch (button X), then pushed forward toward the short arm: it
   stops at the self-collision threshold, then backs away (paper 5.2);
4. the short arm (button RB) pushed down toward the front flipper: it stops at the threshold, then backs away;
5. configuration switches through the planner: both arms to folded, then folded -> random safe configuration
   -> extended -> folded (paper 5.3), with the deadman released for a moment during the last one (the switch
   pauses, then resumes);
6. an e-stop (GUIDE) latches; a reset (BACK) with the sticks neutral clears it; disarm.

Then it prints a table (each step: expected and observed statuses, minimum distance reached, wall error,
planning time), writes the MCAP log, the ``onboard log plot`` PNG and the HUD's last frame, and runs
``onboard log check`` on the log. Exit code 0 only if every step behaved as expected and the check passed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.script import Step as ScriptStep
from onboard.config import REPO_ROOT

RANDOM_SEED = 0  # seed of the random safe configuration (any seed works if the planner finds a path in 2 s)
PACE_MARGIN = 1.3    # the script's slow-down over the measured one: the loop works harder in motion than idle
PACE_MAX = 6.0
_OVERRUN_LINE = re.compile(r"control loop: (\d+) overruns in (\d+) ticks")


@dataclass
class Step:
    name: str
    at_s: float
    until_s: float
    expect: tuple[str, ...]          # codes that must be seen in the window (any one of a "|" group)
    script: list[dict] = field(default_factory=list)
    check: str = ""                  # extra check: "tracks", "wall", "collision", "switch", "pause"
    params: dict[str, float] = field(default_factory=dict)   # parameters in force in the step (set by its script)


def scenario() -> list[Step]:
    lb = ["LB"]
    s: list[Step] = []
    s.append(Step("arm", 0.5, 2.0, (), [{"at_s": 0.5, "command": "arm"}], check="armed"))
    s.append(Step("drive the base (tracks)", 2.0, 5.0, (), [
        {"at_s": 2.0, "hold": lb + ["DPAD_UP"]},
        {"at_s": 3.5, "hold": lb + ["DPAD_LEFT"]},
        {"at_s": 4.3, "hold": lb}], check="tracks"))
    s.append(Step("long arm up into the wall (5.1)", 5.0, 9.5, ("WALL_CONTACT",), [
        {"at_s": 5.0, "sticks": {"z": 1.0}}], check="wall"))
    s.append(Step("back off the wall", 9.5, 10.5, (), [
        {"at_s": 9.5, "sticks": {"z": -1.0}},
        {"at_s": 10.3, "sticks": {"z": 0.0}}], check="away_wall"))
    s.append(Step("fold the long arm (X, planned)", 10.5, 19.0, ("PLANNED_MOTION",), [
        {"at_s": 10.7, "press": ["X"]}], check="switch"))
    s.append(Step("long arm toward the short arm (5.2)", 19.0, 23.5,
                  ("DECELERATE_FOR_COLLISION|HALT_FOR_COLLISION",), [
                      {"at_s": 19.0, "sticks": {"x": 1.0}}], check="collision"))
    s.append(Step("back away from the short arm", 23.5, 24.5, (), [
        {"at_s": 23.5, "sticks": {"x": -1.0}},
        {"at_s": 24.3, "sticks": {"x": 0.0}}], check="away"))
    s.append(Step("short arm down toward the flipper (5.2)", 24.5, 29.5,
                  ("DECELERATE_FOR_COLLISION|HALT_FOR_COLLISION",), [
                      {"at_s": 24.6, "press": ["RB"]},
                      {"at_s": 25.2, "sticks": {"z": -1.0}}], check="collision"))
    s.append(Step("back away from the flipper", 29.5, 30.5, (), [
        {"at_s": 29.5, "sticks": {"z": 1.0}},
        {"at_s": 30.3, "sticks": {"z": 0.0}}], check="away"))
    # switches get generous windows: planning may take a retry (2 x 2 s) and the trajectory slows down whenever
    # the supervisor or a late tick holds it back
    s.append(Step("switch both arms to folded (5.3)", 30.5, 46.0, ("PLANNED_MOTION",), [
        {"at_s": 30.6, "command": {"name": "preset", "arm": "both", "preset": "folded"}}], check="switch"))
    s.append(Step("folded -> random safe configuration (5.3)", 46.0, 68.0, ("PLANNED_MOTION",), [
        {"at_s": 46.1, "command": {"name": "preset", "arm": "both", "preset": "random",
                                   "seed": RANDOM_SEED}}], check="switch"))
    s.append(Step("random -> extended (5.3)", 68.0, 90.0, ("PLANNED_MOTION",), [
        {"at_s": 68.1, "command": {"name": "preset", "arm": "both", "preset": "extended"}}], check="switch"))
    s.append(Step("extended -> folded, deadman released mid-way", 90.0, 114.0,
                  ("PLANNED_MOTION", "DEADMAN_RELEASED"), [
                      {"at_s": 90.1, "command": {"name": "preset", "arm": "both", "preset": "folded"}},
                      # released while the arms move: the roadmap answers in 0.1-0.3 s, the motion takes ~6.5 s of
                      # the robot's time; 2.4 s after the request stays inside the motion when the script is paced
                      # 1.3x slower than the loop measured (at 4.6 s a paced run found the switch already done)
                      {"at_s": 92.5, "hold": []},
                      {"at_s": 94.0, "hold": lb}], check="switch_pause"))
    s.append(Step("e-stop latches", 114.0, 116.0, ("ESTOP_LATCHED",), [
        {"at_s": 114.2, "press": ["GUIDE"]}], check="estop"))
    s.append(Step("e-stop reset with sticks neutral", 116.0, 118.0, (), [
        {"at_s": 116.2, "press": ["BACK"]}], check="estop_reset"))
    s.append(Step("disarm", 118.0, 119.5, ("DISARMED",), [{"at_s": 118.2, "command": "disarm"}]))
    return s


def generic_scenario(cfg) -> list[Step]:   # noqa: ANN001 - a ServiceConfig
    """The demo's steps for any description (``--config``): arm; the first arm's front wall moved in over
    MAVLink (``WALL_0_XMAX``, 10 cm ahead of its tool) and the Cartesian stick into it; the first arm's tool
    driven toward the second arm's (the stick along the line between them, in the arm's base frame); planned
    switches of every arm to its second preset, a random safe configuration, its first preset and its second
    again with the deadman released mid-way; e-stop, reset, disarm. Positions from the model at each arm's
    start preset (where the service starts)."""
    import numpy as np

    from onboard.model.presets import Presets
    from onboard.model.robot_model import RobotModel

    model = RobotModel.from_config(cfg)
    presets = Presets(model, cfg.model.path(cfg.model.presets))
    model.forward(presets.full_configuration({a: presets.start(a) for a in model.arms}))
    arms = [model.description.arm(a) for a in model.arms]

    def in_base(arm, frame: str) -> np.ndarray:
        base = model.data.oMf[model.frame_ids[arm.base_frame]]
        return base.inverse().act(model.data.oMf[model.frame_ids[frame]].translation)

    first = arms[0]
    tool_x = float(in_base(first, first.tool_frame)[0])
    wall_x = round(tool_x + 0.10, 3)
    x_max = float(cfg.safety.wall_box(first.name)[1][0])
    lb = ["LB"]
    s: list[Step] = [Step("arm", 0.5, 2.0, (), [{"at_s": 0.5, "command": "arm"}], check="armed")]
    s.append(Step(f"{first.name}: front wall moved to {wall_x:.2f} m, stick into it", 2.0, 8.0, ("WALL_CONTACT",), [
        {"at_s": 2.0, "command": f"param WALL_0_XMAX {wall_x}"},
        {"at_s": 2.5, "hold": lb, "sticks": {"x": 1.0}}], check="wall", params={"WALL_0_XMAX": wall_x}))
    s.append(Step("back off the wall", 8.0, 9.5, (), [
        {"at_s": 8.0, "sticks": {"x": -1.0}},
        {"at_s": 9.0, "sticks": {"x": 0.0}},
        {"at_s": 9.2, "command": f"param WALL_0_XMAX {x_max}"}], params={"WALL_0_XMAX": wall_x}))
    t = 9.5
    if len(arms) > 1:
        d = in_base(first, arms[1].tool_frame) - in_base(first, first.tool_frame)
        d = d / max(float(np.abs(d).max()), 1e-9)   # the largest component at full stick
        stick = {"x": round(float(d[0]), 3), "y": round(float(-d[1]), 3), "z": round(float(d[2]), 3)}
        back = {k: -v for k, v in stick.items()}
        s.append(Step(f"{first.name} toward {arms[1].name} (5.2)", t, t + 7.0,
                      ("DECELERATE_FOR_COLLISION|HALT_FOR_COLLISION",), [{"at_s": t, "sticks": stick}],
                      check="collision"))
        s.append(Step(f"back away from {arms[1].name}", t + 7.0, t + 8.5, (), [
            {"at_s": t + 7.0, "sticks": back},
            {"at_s": t + 8.0, "sticks": {"x": 0.0, "y": 0.0, "z": 0.0}}], check="away"))
        t += 8.5
    names = presets.in_order(model.arms[0])
    second = 1 if len(names) > 1 else 0
    for name, command in ((f"every arm to {names[second]} (5.3)", {"preset": second}),
                          (f"{names[second]} -> random safe configuration (5.3)",
                           {"preset": "random", "seed": RANDOM_SEED}),
                          (f"random -> {names[0]} (5.3)", {"preset": 0})):
        s.append(Step(name, t, t + 20.0, ("PLANNED_MOTION",), [
            {"at_s": t + 0.1, "command": {"name": "preset", "arm": "all", **command}}], check="switch"))
        t += 20.0
    s.append(Step(f"{names[0]} -> {names[second]}, deadman released mid-way", t, t + 22.0,
                  ("PLANNED_MOTION", "DEADMAN_RELEASED"), [
                      {"at_s": t + 0.1, "command": {"name": "preset", "arm": "all", "preset": second}},
                      {"at_s": t + 1.2, "hold": []},
                      {"at_s": t + 2.7, "hold": lb}], check="switch_pause"))
    t += 22.0
    s.append(Step("e-stop latches", t, t + 2.0, ("ESTOP_LATCHED",), [{"at_s": t + 0.2, "press": ["GUIDE"]}],
                  check="estop"))
    s.append(Step("e-stop reset with sticks neutral", t + 2.0, t + 4.0, (),
                  [{"at_s": t + 2.2, "press": ["BACK"]}], check="estop_reset"))
    s.append(Step("disarm", t + 4.0, t + 5.5, ("DISARMED",), [{"at_s": t + 4.2, "command": "disarm"}]))
    return s


def scaled(steps: list[Step], k: float) -> list[Step]:
    """The scenario with every time (step windows, script entries, button presses) multiplied by ``k``."""
    if k == 1.0:
        return steps
    out = []
    for st in steps:
        script = []
        for e in st.script:
            e = dict(e, at_s=round(e["at_s"] * k, 3))
            if "press" in e:
                e["press_s"] = round(e.get("press_s", ScriptStep.press_s) * k, 3)
            script.append(e)
        out.append(Step(st.name, round(st.at_s * k, 3), round(st.until_s * k, 3), st.expect, script, st.check,
                        st.params))
    return out


def loop_pace(lines: list[tuple[float, str]], rate_hz: float) -> float | None:
    """How many times slower than real time the service's loop ran, from its overrun reports (``control loop:
    N overruns in M ticks``, each stamped with when it was read): nominal ticks / ticks run between the first
    and the last report. None with fewer than two reports (a loop that keeps its rate reports none)."""
    reports = [(t, int(m.group(2))) for t, line in lines if (m := _OVERRUN_LINE.search(line))]
    if len(reports) < 2 or reports[-1][0] - reports[0][0] <= 0 or reports[-1][1] <= reports[0][1]:
        return None
    (t_a, n_a), (t_b, n_b) = reports[0], reports[-1]
    return max(1.0, rate_hz * (t_b - t_a) / (n_b - n_a))


def script_toml(steps: list[Step]) -> str:
    lines = [f"duration_s = {steps[-1].until_s + 0.5}", ""]
    entries = sorted((e for st in steps for e in st.script), key=lambda e: e["at_s"])
    for e in entries:
        lines.append("[[step]]")
        for k, v in e.items():
            lines.append(f"{k} = {_toml(v)}")
        lines.append("")
    return "\n".join(lines)


def _toml(v: object) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------------------------------- analysis
@dataclass
class StepResult:
    step: Step
    codes: set[str]
    ok: bool
    observed: str
    min_distance_m: float
    wall_error_mm: float
    planning_s: float
    notes: str = ""
    measured_min_m: float = float("nan")    # the drives' measured configuration, by the independent oracle


def analyse(steps: list[Step], log_path: Path, gs_record: dict, cfg=None) -> list[StepResult]:  # noqa: ANN001
    """``cfg``: the service's configuration (default: ours); a step's ``params`` are applied to its walls."""
    from onboard.model import RobotModel
    from onboard.record.oracle import project_arms, srdf_arms
    from onboard.record.reader import read_log
    from onboard.safety.walls import Walls
    from onboard.service.config import load_config
    from onboard.service.service_params import apply_changes

    log = read_log(log_path)
    status = log.topic("/supervisor/status")
    setpoints = log.topic("/setpoints")
    planner = log.topic("/planner")
    inputs = log.topic("/operator/input")
    sent = [m for m in gs_record.get("messages", []) if m.get("type") == "SENT_INPUT"]
    # script time 0 = the first MANUAL_CONTROL the ground station sent; the log stamps its arrival
    t_first_sent = sent[0]["t_s"] if sent else 0.0
    t0_ns = (inputs[0][0] if inputs else status[0][0]) - int(t_first_sent * 1e9)
    cfg = cfg or load_config()
    model = RobotModel.from_config(cfg)
    from onboard.record.oracle import GeometryOracle

    # exhaustive distances on the URDF's own geometry (not the supervisor's query); another robot's arms and its
    # makers' touch-by-design pairs from its SRDF, as `onboard log check` takes them
    if set(model.arms) == set(project_arms()[0]):
        oracle = GeometryOracle()
    else:
        bases, tools, given = srdf_arms(cfg.model.path(cfg.model.srdf).read_text(), model.arms)
        oracle = GeometryOracle(urdf_path=model.urdf_path, arm_base_links=bases, tool_frames=tools,
                                excluded_link_pairs=given)
    joint_states = log.topic("/joint_states")

    def window(rows, st):
        a, b = t0_ns + int(st.at_s * 1e9), t0_ns + int(st.until_s * 1e9)
        return [m for t, m in rows if a <= t < b]

    out = []
    for st in steps:
        # the supervisor's own wall geometry, with the walls the step's parameters put in force
        walls = Walls(model, apply_changes(cfg, st.params).safety if st.params else cfg.safety, 1.0 / cfg.loop.rate_hz)
        ws = window(status, st)
        codes = {c for m in ws for c in m.get("active_codes", [])}
        dmin = min((m["min_distance_m"] for m in ws if m.get("min_distance_m") is not None), default=math.nan)
        wall_err = -math.inf
        track_max = 0.0
        sps = window(setpoints, st)
        for m in sps[:: max(1, len(sps) // 200)]:
            q = model.q_from_dict(dict(zip(m["joint_names"], m["positions"], strict=True)))
            model.forward(q)
            wall_err = max(wall_err, float(walls.excess(walls.positions()).max()))
            track_max = max(track_max, max((abs(v) for v in m.get("track_velocities", [])), default=0.0))
        plans = [m for m in window(planner, st) if m.get("kind") == "result" and m.get("state") == "executing"
                 and m.get("elapsed_s") is not None]
        planning_s = min((p.get("elapsed_s", math.nan) for p in plans), default=math.nan)
        ok = all(any(alt in codes for alt in group.split("|")) for group in st.expect)
        notes = ""
        if st.check == "tracks":
            ok = ok and track_max > 0.5
            notes = f"track speed up to {track_max:.1f} rad/s"
        elif st.check in ("switch", "switch_pause"):
            # the switch this step asked for (its request id) must have finished inside the step
            reqs = [m["request_id"] for m in window(planner, st) if m.get("kind") == "request"]
            mine = [m for m in window(planner, st) if reqs and m.get("request_id") == reqs[0]]
            done = [m for m in mine if m.get("kind") == "result" and m.get("state") == "done"]
            ok = ok and bool(done)
            notes = ("switch done" if done else "switch did not finish" if reqs else "no switch was started")
            if st.check == "switch_pause":
                paused = [m for m in mine if m.get("state") == "paused"]
                ok = ok and bool(paused)
                notes += ", paused on deadman release" if paused else ", never paused"
        elif st.check == "wall":
            ok = ok and wall_err <= 1e-3
        elif st.check == "armed":
            ok = any(m.get("armed") for m in ws)
        elif st.check == "estop_reset":
            last = ws[-1]["active_codes"] if ws else []
            ok = "ESTOP_LATCHED" not in last
            notes = "cleared" if ok else "still latched"
        measured = math.nan
        if st.check == "collision":   # how close the drives (not the setpoints) came, every sample of the step
            for m in window(joint_states, st):
                joints = m.get("joints") or []
                d, _ = oracle.closest_pair(oracle.q(names=[j["name"] for j in joints],
                                                    positions=[j.get("position") for j in joints]))
                measured = d if math.isnan(measured) else min(measured, d)
        shown = sorted(c for c in codes if c not in ("NO_WARNING",))
        out.append(StepResult(st, codes, ok, ", ".join(shown) or "NO_WARNING", dmin, wall_err * 1e3, planning_s,
                              notes, measured))
    return out


def format_table(results: list[StepResult]) -> str:
    hdr = (f"{'step':<46s} {'result':<6s} {'min dist':>8s} {'measured':>8s} {'wall err':>9s} {'plan':>7s}  "
           "expected / observed")
    lines = [hdr, "-" * len(hdr)]
    for r in results:
        exp = " & ".join(r.step.expect) or "-"
        d = "" if math.isnan(r.min_distance_m) else f"{r.min_distance_m * 1e3:6.1f}mm"
        dm = "" if math.isnan(r.measured_min_m) else f"{r.measured_min_m * 1e3:6.1f}mm"
        w = "" if math.isinf(r.wall_error_mm) else f"{r.wall_error_mm:+7.1f}mm"
        p = "" if math.isnan(r.planning_s) else f"{r.planning_s:5.2f}s"
        lines.append(f"{r.step.name:<46s} {'PASS' if r.ok else 'FAIL':<6s} {d:>8s} {dm:>8s} {w:>9s} {p:>7s}  "
                     f"expected {exp}; observed {r.observed}" + (f" ({r.notes})" if r.notes else ""))
    lines.append("min dist: smallest self-collision distance of either arm in the step (threshold 50 mm, d0 40 mm); "
                 "measured: the same for the drives' measured joints, by the independent oracle (5.2 steps); "
                 "wall err: largest distance of a walled frame (tools, wrists) beyond its wall (negative: inside); "
                 "plan: planning time")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- the run
def run_demo(out_dir: Path, gui: bool = False, quiet: bool = False, config: Path | None = None) -> int:
    """``config``: another robot's configuration file (its generic steps, :func:`generic_scenario`); default
    ours (the paper's experiments, :func:`scenario`)."""
    from onboard.model.robot_model import ARMS
    from onboard.service.config import load_config

    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = load_config(config)
    ours = config is None or set(cfg.robot.arms) == set(ARMS)   # our robot: the paper's experiments
    steps = scenario() if ours else generic_scenario(cfg)
    script_path = out_dir / "demo_script.toml"
    log_path, gs_json, plot_png, hud_png = (out_dir / "demo.mcap", out_dir / "groundstation.json",
                                            out_dir / "demo_plot.png", out_dir / "demo_hud.png")
    for p in (log_path, gs_json, plot_png, hud_png):
        p.unlink(missing_ok=True)
    port = _free_port()
    env = dict(os.environ, MAVLINK20="1", SDL_VIDEODRIVER=os.environ.get("SDL_VIDEODRIVER", "dummy"),
               PYTHONPATH=str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    py = sys.executable
    # the simulated robot on a shared machine: tolerant CAN timeouts (LoopConfig.sim_tolerant_timeouts)
    overrides = out_dir / "demo_overrides.toml"
    # and an overrun report each second: the demo paces its script by the loop's measured rate
    # and its twin runs in lockstep with the loop ([loop] sim_lockstep: one period of physics and drive time per
    # tick), as the service's tests do: the demo judges behaviour, not this host's real-time performance (that is
    # `./run bench service`). Another robot's loop may run several times slower than real time here (Baxter:
    # 4-5x, issue 14), and on a loaded host ours too: with a real-time twin a CI run once starved the twin's
    # thread for 155 ms (its physics lost the time: a following error stopped the arm mid-switch), and a 0.6 s
    # stall of the whole loop expired every drive's heartbeat consumer (a drive fault for the rest of the run)
    overrides.write_text("[loop]\nsim_tolerant_timeouts = true\noverrun_report_s = 1.0\nsim_lockstep = true\n")
    # the steps are computed from the configuration: a parameter file an earlier demo left (its walls moved
    # over MAVLink, another --config's boxes) would override it, so each demo starts without one
    (out_dir / "params.json").unlink(missing_ok=True)
    robot_cfg = [] if config is None else ["--config", str(config)]
    onboard_cmd = [py, "-m", "onboard.cli", "run", "--sim", *robot_cfg, "--config", str(overrides),
                   "--mavlink", f"udpin:127.0.0.1:{port}",
                   "--log", str(log_path), "--params", str(out_dir / "params.json"),
                   "--duration", str(steps[-1].until_s * PACE_MAX + 60)]
    if gui:
        onboard_cmd.append("--gui")
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    say(f"[demo] starting: {' '.join(onboard_cmd[2:])}")
    onboard = subprocess.Popen(onboard_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                               cwd=REPO_ROOT)
    rate_hz = cfg.loop.rate_hz
    lines: list[tuple[float, str]] = []   # every line of the service, stamped when read (a thread reads them)
    reader = threading.Thread(target=_read_lines, args=(onboard.stdout, lines), daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and onboard.poll() is None:
            if any("ready in" in line for _, line in lines):
                break
            time.sleep(0.05)
        else:
            if onboard.poll() is not None:
                reader.join(5)
                raise RuntimeError("onboard exited during start-up:\n" + "".join(x for _, x in lines))
            raise RuntimeError("onboard did not report ready within 30 s")
        say(f"[demo] {next(x for _, x in lines if 'ready in' in x).strip()}")
        # the robot's pace: a host that runs the 200 Hz loop k times slower gets the script k times slower (the
        # supervisor and teleop step by the nominal period each tick: the arms move k times slower, the same way)
        n0 = len(lines)
        time.sleep(4.5)
        pace = loop_pace(lines[n0:], rate_hz)
        k = 1.0 if pace is None else min(PACE_MAX, round(pace * PACE_MARGIN, 2))
        steps = scaled(steps, k)
        script_path.write_text(script_toml(steps))
        say(f"[demo] the service's loop runs {'at its rate' if pace is None else f'{pace:.2f}x slower than real time'}"
            f": script paced {k:g}x ({steps[-1].until_s:.0f} s)")
        gs_cmd = [py, "-m", "groundstation.cli", "--url", f"udpout:127.0.0.1:{port}", "--script", str(script_path),
                  "--record", str(gs_json), "--hud-png", str(hud_png)]
        if not gui:
            gs_cmd.append("--no-hud")
        say(f"[demo] ground station: {' '.join(gs_cmd[2:])}  ({steps[-1].until_s:.0f} s scripted session)")
        gs = subprocess.run(gs_cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT,
                            timeout=steps[-1].until_s + 120)
        if gs.returncode != 0:
            raise RuntimeError(f"ground station failed ({gs.returncode}):\n{gs.stdout}\n{gs.stderr}")
    finally:
        if onboard.poll() is None:
            onboard.send_signal(signal.SIGINT)
        try:
            onboard.wait(timeout=30)
        except subprocess.TimeoutExpired:
            onboard.kill()
            onboard.wait(timeout=10)
            lines.append((time.monotonic(), "[demo] onboard did not stop within 30 s: killed\n"))
        reader.join(10)
    onboard_out = [x for _, x in lines]
    (out_dir / "onboard.log").write_text("".join(onboard_out))
    for line in "".join(onboard_out).splitlines():
        if re.search(r"stopped after|ERROR|FATAL", line):
            say(f"[onboard] {line}")
    record = json.loads(gs_json.read_text())
    results = analyse(steps, log_path, record, cfg)
    table = format_table(results)
    say("\n" + table + "\n")
    (out_dir / "summary.txt").write_text(table + "\n")
    from onboard.record.tools import main as log_main

    log_main(["plot", str(log_path), "-o", str(plot_png)])
    from groundstation.cli import main as gs_main

    wall = next(st for st in steps if st.check == "wall")  # the HUD as the operator saw the wall contact
    gs_main(["hud-png", str(gs_json), str(out_dir / "demo_hud_wall.png"), "--at", str(wall.until_s - 0.5)])
    say(f"[demo] wrote {log_path}, {plot_png}, {hud_png}, {gs_json}")
    say("[demo] onboard log check:")
    check = log_main(["check", str(log_path)])
    ok = all(r.ok for r in results) and check == 0 and onboard.returncode == 0
    say(f"[demo] {'all steps as expected' if ok else 'SOME STEPS FAILED'}; log check "
        f"{'passed' if check == 0 else 'FOUND VIOLATIONS'}; onboard exit code {onboard.returncode}")
    return 0 if ok else 1


def _read_lines(stream, out: list[tuple[float, str]]) -> None:  # noqa: ANN001
    for line in iter(stream.readline, ""):
        out.append((time.monotonic(), line))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="./run demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="logs/demo", help="output folder (MCAP, PNGs, summary)")
    ap.add_argument("--gui", action="store_true", help="open the pybullet view and the HUD (needs a display)")
    ap.add_argument("--config", help="another robot's configuration file (e.g. models/baxter/robot.toml): its "
                                     "generic steps instead of the paper's experiments on ours")
    args = ap.parse_args(argv)
    if args.gui and not os.environ.get("DISPLAY"):
        print("[demo] --gui needs a display (DISPLAY is not set); running headless", file=sys.stderr)
        args.gui = False
    config = None if args.config is None else Path(args.config).resolve()
    return run_demo(REPO_ROOT / args.out if not os.path.isabs(args.out) else Path(args.out), gui=args.gui,
                    config=config)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
