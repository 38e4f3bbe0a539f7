"""The twin in its own process: ``python -m sim --can udp_multicast:239.74.163.2@43113,239.74.163.3@43114``.

Runs the emulated drives (from their EDS vendor defaults) and the pybullet physics on cross-process buses, one
channel per configured bus, until interrupted; then ``onboard run --can <the same spec>`` drives it as it would
drive the robot. Prints one status line per ``--status-s`` seconds (drive states, physics steps, overruns).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from onboard.model.presets import Presets, UnknownPresetError
from onboard.model.robot_model import RobotModel
from onboard.motors.buses import CanSpecError, open_buses


def _initial(args: argparse.Namespace, model: RobotModel, presets: Presets, joints: tuple[str, ...]
             ) -> dict[str, float]:
    """The driven joints' start: every arm in ``--preset`` (default: where the service starts each arm, ''
    = the model's zeros), grippers open, then ``--initial``'s values."""
    if args.preset == "":
        q = model.neutral()
    else:
        try:
            q = presets.full_configuration({a: presets.start(a) if args.preset is None else args.preset
                                            for a in model.arms})
        except UnknownPresetError as e:
            raise SystemExit(f"sim: {e.args[0]}") from None
    out = {j: float(q[model.q_index(j)]) for j in model.joint_names}
    for item in filter(None, (args.initial or "").split(",")):
        name, _, value = item.partition("=")
        out[name.strip()] = float(value)
    return {j: v for j, v in out.items() if j in joints}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim", description=__doc__.splitlines()[0])
    ap.add_argument("--can", required=True, help="INTERFACE:CH1,CH2 (udp_multicast:GROUP[@PORT],...)")
    ap.add_argument("--config", help="TOML file whose keys override models/default.toml")
    ap.add_argument("--physics-hz", type=float, default=None, help="default: loop.sim_physics_hz, as --sim")
    ap.add_argument("--preset", default=None, help="every arm's initial preset (default: where the service starts "
                                                  "each arm; '' = zeros)")
    ap.add_argument("--initial", help="initial joint values, e.g. long_arm_shoulder=0.5,front_flipper=0.2")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    ap.add_argument("--status-s", type=float, default=5.0)
    args = ap.parse_args(argv)

    from onboard.service.config import load_config
    from sim.robot import SimulatedRobot

    full = load_config(args.config)
    model = RobotModel.from_config(full)
    presets = Presets(model, full.model.path(full.model.presets))
    cfg = full.motors
    initial = _initial(args, model, presets, cfg.joint_names)
    physics_hz = args.physics_hz or full.loop.sim_physics_hz
    try:
        buses = open_buses(args.can, cfg.buses)
    except (CanSpecError, OSError, ValueError) as e:
        print(f"sim: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    robot = SimulatedRobot(cfg, buses=buses, realtime=True, physics_hz=physics_hz,
                           initial_positions=initial,
                           urdf_path=str(full.model.path(full.model.urdf)),
                           gravity_compensated=model.description.gravity_compensated)
    robot.start()
    print(f"sim: {len(robot.drives)} drives on {args.can} at {physics_hz:g} Hz physics", flush=True)
    t0 = time.monotonic()
    try:
        while not stop.wait(args.status_s if args.duration is None else min(args.status_s, args.duration)):
            states = {}
            for d in robot.drives.values():
                states[d.state.value] = states.get(d.state.value, 0) + 1
            print(f"sim: t={time.monotonic() - t0:.0f} s steps={robot.steps} overruns={robot.overruns} "
                  f"rx={robot.rx_frames} tx={robot.tx_frames} states={states}", flush=True)
            if robot.error is not None or (args.duration is not None and time.monotonic() - t0 >= args.duration):
                break
    finally:
        robot.stop()
        for b in buses.values():
            b.shutdown()
    if robot.error is not None:
        print(f"sim: the twin's loop failed: {robot.error!r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
