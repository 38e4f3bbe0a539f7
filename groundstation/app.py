"""The ground-station loop: read the operator (gamepad, keyboard or script), send MANUAL_CONTROL at
``rate_hz`` and HEARTBEAT at 1 Hz, run command retries, fold telemetry into the HUD and draw it.

Gamepad buttons travel as MANUAL_CONTROL bits (the robot maps them with BTNn_FN). Discrete actions from the
keyboard go as COMMAND_LONG with retries: F1 arm, F2 disarm, F5/F6/F7 cartesian/joint/base mode, F9 the selected
arm's first preset (ours: folded), F10 home, F11 fault reset, F12 or PAUSE e-stop, F4 e-stop reset.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from groundstation.actions import UnknownActionError
from groundstation.gamepad import GamepadInput, InputFrame, KeyboardInput, StickShaping
from groundstation.gcs_link import GcsLink
from groundstation.script import load_script


@dataclass(frozen=True)
class AppOptions:
    url: str = "udpout:127.0.0.1:14550"
    sysid: int = 255
    rate_hz: float = 50.0
    signing_key: bytes | None = None
    link_id: int | None = None              # signing link id; None: random per instance
    script: str | None = None
    record: str | None = None
    hud: bool = True
    hud_png: str | None = None
    mapping: str | None = None
    shaping: StickShaping = StickShaping()
    duration_s: float | None = None
    settle_s: float = 10.0          # after a script: wait this long at most for pending commands


FUNCTION_KEYS = {"f1": "arm", "f2": "disarm", "f5": "mode cartesian", "f6": "mode joint", "f7": "mode base",
                 "f10": "home", "f11": "fault_reset", "f12": "estop", "pause": "estop", "f4": "estop_reset"}


def run(opts: AppOptions) -> dict:
    """Run until the window closes, the script ends (then pending commands settle) or ``duration_s``."""
    if opts.script or not opts.hud:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    link = GcsLink(opts.url, sysid=opts.sysid, signing_key=opts.signing_key, record=bool(opts.record),
                   link_id=opts.link_id)
    script = load_script(opts.script) if opts.script else None
    screen = hud = source = None
    pg = None
    if script is None or opts.hud_png or (opts.hud and script is None):
        import pygame

        pg = pygame
        pygame.display.init()
        pygame.font.init()
        from groundstation.hud import SIZE, Hud

        if opts.hud and script is None:
            screen = pygame.display.set_mode(SIZE)
            pygame.display.set_caption("dualarm ground station")
        hud = Hud(screen)
        if script is None:
            source = GamepadInput.open(opts.shaping, opts.mapping) or KeyboardInput()
            link.state.input_source = source.name
    if script is not None:
        link.state.input_source = f"script {Path(opts.script).name}"
    period = 1.0 / opts.rate_hz
    t0 = time.monotonic()
    next_send = t0
    next_draw = t0
    settle_until = None
    running = True
    try:
        while running:
            now = time.monotonic()
            t = now - t0
            if opts.duration_s is not None and t >= opts.duration_s:
                break
            if script is not None:
                frame, actions = script.advance(t)
                for a in actions:
                    try:
                        link.command(a)
                    except UnknownActionError as e:   # a name the vehicle does not have: reported, not fatal
                        link.command_errors.append(f"{a}: not sent: {e}")
                        print(f"groundstation: {a}: not sent: {e}", file=sys.stderr)
                if script.finished(t):
                    frame = InputFrame()
                    settle_until = settle_until or now + opts.settle_s
                    if (link.commands.idle() and not link.deferred) or now >= settle_until:
                        running = False
            else:
                frame = source.read()
            if pg is not None:
                for ev in pg.event.get():
                    if ev.type == pg.QUIT:
                        running = False
                    elif ev.type == pg.KEYDOWN:
                        try:
                            _function_key(link, pg.key.name(ev.key))
                        except UnknownActionError as e:
                            link.command_errors.append(f"{pg.key.name(ev.key)}: not sent: {e}")
            if now >= next_send:
                next_send += period
                if next_send < now:
                    next_send = now + period
                link.send_manual(frame.x, frame.y, frame.z, frame.r, frame.buttons)
            link.tick(now)
            link.poll()
            if screen is not None and now >= next_draw:
                next_draw = now + 1 / 30
                hud.draw(link.state, now)
                pg.display.flip()
            time.sleep(max(0.0, min(next_send, next_draw if screen else next_send) - time.monotonic()))
    finally:
        if hud is not None and opts.hud_png:
            hud.draw(link.state, time.monotonic())
            pg.image.save(hud.surface, opts.hud_png)
        if opts.record:
            link.write_record(opts.record)
        result = link.record_dict()
        link.close()
        if pg is not None:
            pg.quit()
    result.pop("messages", None)
    return result


def _function_key(link: GcsLink, key: str) -> None:
    if key in FUNCTION_KEYS:
        link.command(FUNCTION_KEYS[key])
    elif key == "f9":   # the selected arm's first preset (ours: folded), by number: any vehicle's
        link.command({"name": "preset", "arm": int(link.state.selected_arm), "preset": 0})
