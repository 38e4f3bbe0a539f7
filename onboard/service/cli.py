"""``onboard run``: start the service (``--sim`` adds the pybullet drive emulators on a virtual CAN bus)."""

from __future__ import annotations

import argparse
import signal
import sys

from onboard.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="onboard run", description="safety-supervised teleoperation service")
    ap.add_argument("--config", action="append", help="TOML file whose keys override models/default.toml; "
                                                      "given again, each file overrides the ones before")
    ap.add_argument("--sim", action="store_true", help="emulated drives + pybullet physics on a virtual CAN bus")
    ap.add_argument("--gui", action="store_true", help="with --sim: a pybullet view (not available yet: says so)")
    ap.add_argument("--mavlink", default=None, help="MAVLink URL (default udpin:0.0.0.0:14550)")
    ap.add_argument("--can", default=None,
                    help="buses, one channel per configured bus: socketcan:can0,can1 on the robot, "
                         "udp_multicast:GROUP1@PORT1,GROUP2@PORT2 (a port each) for the twin in its own process "
                         "(python -m sim)")
    ap.add_argument("--log", default=None, help="MCAP file (default logs/<UTC>.mcap)")
    ap.add_argument("--signing-key", default=None,
                    help="MAVLink 2 signing: a 32-byte key file, or a keyring file (one 'SYSID KEY' a line, KEY 64 "
                         "hex digits or passphrase:TEXT); must not be readable by group or others")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    ap.add_argument("--params", default=None, help="file where accepted parameter changes persist")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from onboard.link.signing import read_keys
    from onboard.service.app import OnboardService, StartupError
    from onboard.service.config import load_config

    try:
        cfg = load_config(args.config)
        key = read_keys(args.signing_key) if args.signing_key else None
    except (ConfigError, OSError, ValueError) as e:
        print(f"onboard: configuration error: {e}", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print("onboard: --duration must be > 0", file=sys.stderr)
        return 2
    if args.gui:
        print("onboard: --gui: a pybullet window of the twin is not available in this build; the operator's view "
              "is the ground station's HUD (groundstation without --no-hud)", file=sys.stderr)
    svc = OnboardService(cfg, sim=args.sim, mavlink_url=args.mavlink, can_spec=args.can, log_path=args.log,
                         signing_key=key, duration_s=args.duration, param_file=args.params)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: svc.request_stop())
    try:
        startup = svc.start()
    except StartupError as e:
        print(f"onboard: start-up failed: {e}", file=sys.stderr)
        try:
            svc.shutdown()
        except Exception as e2:  # noqa: BLE001 - the start-up error is the one to report; this one is named
            print(f"onboard: releasing after the failed start: {type(e2).__name__}: {e2}", file=sys.stderr)
        return 1
    print(f"onboard: ready in {startup:.2f} s (MAVLink {svc.mavlink_url}, log {svc.log_path})", flush=True)
    code = svc.run()
    print(f"onboard: stopped after {svc.stats.ticks} ticks ({svc.stats.overruns} overruns), log {svc.log_path}",
          flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
