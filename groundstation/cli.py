"""``groundstation`` command line.

    groundstation [--url udpout:HOST:14550] [--signing-key FILE | --passphrase TEXT] [--link-id N]
                  [--rate-hz 50] [--mapping FILE]
                  [--deadband 0.08] [--expo 0.3] [--script FILE --record OUT.json] [--hud-png OUT.png]
                  [--no-hud] [--duration S]
    groundstation keygen FILE [--force]
    groundstation joysticks                    # list pads with their SDL GUID (for mapping files)
    groundstation gamepad-figure OUT.png       # the button layout picture (docs/gamepad.png)
    groundstation hud-png RECORD.json OUT.png [--at S]  # render the HUD from a recorded telemetry stream
"""

from __future__ import annotations

import argparse
import json
import sys

from onboard.link.signing import SigningKeyError, key_from_passphrase, read_key_file


def _run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="groundstation", description="dual-arm robot ground station")
    p.add_argument("--url", default="udpout:127.0.0.1:14550", help="udpout:HOST:PORT or serial:DEV:BAUD")
    p.add_argument("--sysid", type=int, default=255, help="our MAVLink system id")
    p.add_argument("--signing-key", help="key file, mode 0600 (groundstation keygen FILE)")
    p.add_argument("--passphrase", help="signing passphrase: key = SHA-256 of it, as QGroundControl and MAVProxy")
    p.add_argument("--link-id", type=int, default=None, help="signing link id 1..255 (default: random)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="MANUAL_CONTROL rate")
    p.add_argument("--mapping", help="SDL game-controller mapping file")
    p.add_argument("--deadband", type=float, default=0.08)
    p.add_argument("--expo", type=float, default=0.3)
    p.add_argument("--script", help="TOML/JSON timed input script (headless)")
    p.add_argument("--record", help="write what came back to this JSON file")
    p.add_argument("--hud-png", help="save the last HUD frame to this PNG")
    p.add_argument("--no-hud", action="store_true", help="no window")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["keygen"]:
        p = argparse.ArgumentParser(prog="groundstation keygen")
        p.add_argument("file")
        p.add_argument("--force", action="store_true", help="overwrite an existing file")
        a = p.parse_args(argv[1:])
        from groundstation.keygen import keygen

        try:
            print(keygen(a.file, a.force))
        except SigningKeyError as e:
            print(f"groundstation: {e}", file=sys.stderr)
            return 1
        return 0
    if argv[:1] == ["joysticks"]:
        import os

        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        import pygame
        from pygame._sdl2 import controller

        pygame.display.init()
        pygame.font.init()
        controller.init()
        n = pygame.joystick.get_count()
        for i in range(n):
            js = pygame.joystick.Joystick(i)
            kind = "game controller" if controller.is_controller(i) else "joystick (needs a mapping line)"
            print(f"{i}: {js.get_name()}  GUID {js.get_guid()}  {kind}")
        if not n:
            print("no joystick found; the keyboard fallback will be used")
        return 0
    if argv[:1] == ["gamepad-figure"]:
        from groundstation.gamepad_figure import draw_gamepad_figure

        out = argv[1] if len(argv) > 1 else "docs/gamepad.png"
        draw_gamepad_figure(out)
        print(f"wrote {out}")
        return 0
    if argv[:1] == ["hud-png"]:
        p = argparse.ArgumentParser(prog="groundstation hud-png")
        p.add_argument("record")
        p.add_argument("out")
        p.add_argument("--at", type=float, default=None, help="replay only up to this time (s into the record)")
        a = p.parse_args(argv[1:])
        from groundstation.gcs_link import replay_record
        from groundstation.hud import render_png

        state, last = replay_record(a.record, a.at)
        argv = ["hud-png", a.record, a.out]
        render_png(state, argv[2], now_s=last)
        print(f"wrote {argv[2]}")
        return 0
    a = _run_parser().parse_args(argv)
    key = key_from_passphrase(a.passphrase) if a.passphrase else None
    if a.signing_key:
        try:
            key = read_key_file(a.signing_key)
        except SigningKeyError as e:
            print(f"groundstation: {e}", file=sys.stderr)
            return 1
    from groundstation.app import AppOptions, run
    from groundstation.gamepad import StickShaping

    opts = AppOptions(url=a.url, sysid=a.sysid, rate_hz=a.rate_hz, signing_key=key, link_id=a.link_id,
                      script=a.script,
                      record=a.record, hud=not a.no_hud, hud_png=a.hud_png, mapping=a.mapping,
                      shaping=StickShaping(a.deadband, a.expo), duration_s=a.duration)
    result = run(opts)
    if a.script:
        print(json.dumps({k: v for k, v in result.items() if k != "messages"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
