"""The HUD window (pygame): everything the operator needs to see, drawn from a :class:`HudState`.

Panels: status bar (armed, mode, selected arm, deadman, e-stop, watchdog, link loss and RTT), the sticks and
buttons being sent, every active safety code, the six walls of each arm (lit when touched), min distance of
each
arm against the threshold as a bar, collision state, planner progress, CAN health (with the joints that have no
position reference), the last STATUSTEXT lines.
:func:`render_png` draws one frame off-screen (``SDL_VIDEODRIVER=dummy`` works) for tests and docs.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from groundstation.hud_state import SAFETY_CODE_BITS, HudState
from onboard.link.button_map import BUTTON_NAMES
from onboard.link.telemetry import WALL_NAMES

SIZE = (1100, 720)
BG, FG, DIM = (18, 20, 26), (230, 230, 230), (110, 115, 125)
GREEN, RED, AMBER, BLUE = (60, 200, 90), (230, 60, 60), (240, 180, 40), (70, 140, 240)
COLLISION_NAMES = ("normal", "limited", "input while limited")
HOME_KEY = "F10"   # groundstation/app.py FUNCTION_KEYS: "home"


class Hud:
    def __init__(self, surface: object | None = None) -> None:
        import pygame

        pygame.font.init()
        self.pg = pygame
        self.surface = surface if surface is not None else pygame.Surface(SIZE)
        self.font = pygame.font.Font(None, 22)
        self.small = pygame.font.Font(None, 18)
        self.big = pygame.font.Font(None, 34)

    def text(self, s: str, pos: tuple[int, int], color=FG, font=None) -> int:
        img = (font or self.font).render(s, True, color)
        self.surface.blit(img, pos)
        return img.get_width()

    def box(self, rect: tuple[int, int, int, int], color, width: int = 0) -> None:
        self.pg.draw.rect(self.surface, color, rect, width, border_radius=4)

    def bar(self, x: int, y: int, w: int, h: int, frac: float, color, mark: float | None = None) -> None:
        self.box((x, y, w, h), (45, 48, 58))
        if math.isfinite(frac):
            self.box((x, y, int(w * min(max(frac, 0.0), 1.0)), h), color)
        if mark is not None and math.isfinite(mark):
            mx = x + int(w * min(max(mark, 0.0), 1.0))
            self.pg.draw.line(self.surface, FG, (mx, y - 3), (mx, y + h + 3), 2)

    def draw(self, s: HudState, now_s: float | None = None) -> object:
        now = time.monotonic() if now_s is None else now_s
        self.surface.fill(BG)
        self._status_bar(s, now)
        self._sticks(s, 20, 80)
        self._safety(s, 380, 80)
        self._walls_and_distance(s, 740, 80)
        self._planner_can(s, 20, 430)
        self._statustext(s, 380, 500)
        return self.surface

    def _status_bar(self, s: HudState, now: float) -> None:
        self.box((10, 10, SIZE[0] - 20, 56), (32, 35, 44))
        x = 22
        x += self.text("ARMED" if s.armed else "DISARMED", (x, 22), RED if s.armed else GREEN, self.big) + 24
        x += self.text(f"mode: {s.mode_name}", (x, 28)) + 20
        arms = s.arm_names
        x += self.text(f"arm: {arms[s.selected_arm] if s.selected_arm < len(arms) else s.selected_arm}",
                       (x, 28)) + 20
        x += self.text(f"deadman: {'held' if s.deadman else 'released'}", (x, 28),
                       GREEN if s.deadman else AMBER) + 20
        x += self.text("E-STOP" if s.estop else "e-stop off", (x, 28), RED if s.estop else DIM) + 20
        x += self.text(f"watchdog: {'ok' if s.watchdog_ok else 'TIMEOUT'}", (x, 28),
                       GREEN if s.watchdog_ok else RED) + 20
        hb_age = now - s.heartbeat_s
        link_ok = hb_age < 2.0
        rtt = f"{s.rtt_ms:.1f} ms" if math.isfinite(s.rtt_ms) else "- ms"
        worst = max(s.loss, s.robot_rx_loss)
        self.text(f"link: {'up' if link_ok else 'LOST'}  loss down {100 * s.loss:.1f}% "
                  f"up {100 * s.robot_rx_loss:.1f}%  rtt {rtt}", (x, 28),
                  GREEN if link_ok and worst < 0.05 else RED)

    def _sticks(self, s: HudState, x0: int, y0: int) -> None:
        self.text("sticks and buttons (sent)", (x0, y0), DIM)
        x, y, z, r = s.sticks
        for i, (label, hx, vy) in enumerate((("left: y / x", y, x), ("right: r / z", r, z))):
            cx, cy = x0 + 75 + i * 170, y0 + 100
            self.pg.draw.circle(self.surface, (45, 48, 58), (cx, cy), 65)
            self.pg.draw.circle(self.surface, DIM, (cx, cy), 65, 1)
            self.pg.draw.circle(self.surface, BLUE, (cx + int(60 * hx), cy - int(60 * vy)), 10)
            self.text(label, (cx - 40, cy + 72), DIM, self.small)
        self.text(f"x {x:+.2f}  y {y:+.2f}  z {z:+.2f}  r {r:+.2f}   ({s.input_source})", (x0, y0 + 195))
        for i, name in enumerate(BUTTON_NAMES):
            bx, by = x0 + (i % 6) * 56, y0 + 225 + (i // 6) * 30
            on = bool(s.buttons >> i & 1)
            self.box((bx, by, 52, 24), BLUE if on else (45, 48, 58))
            label = name.replace("DPAD_", "D-").replace("STICK", "S")
            self.text(label, (bx + 4, by + 5), FG if on else DIM, self.small)
        if s.last_command:
            self.text(f"last command: {s.last_command}", (x0, y0 + 320), DIM)

    def _safety(self, s: HudState, x0: int, y0: int) -> None:
        self.text("safety codes", (x0, y0), DIM)
        active = s.codes()
        # two columns, so every code of the dialect fits above the messages panel
        half = (len(SAFETY_CODE_BITS) + 1) // 2
        for k, (_, name) in enumerate(SAFETY_CODE_BITS):
            x, y = x0 + (k // half) * 168, y0 + 24 + (k % half) * 21
            on = name in active
            self.box((x, y, 164, 19), (90, 30, 30) if on else (32, 35, 44))
            self.text(name.replace("DECELERATE_FOR", "DECEL").replace("_", " ").lower(), (x + 4, y + 3),
                      FG if on else DIM, self.small)

    def _walls_and_distance(self, s: HudState, x0: int, y0: int) -> None:
        if len(s.arm_names) > 2:
            self._walls_and_distance_compact(s, x0, y0)
            return
        self.text("virtual walls (lit = touching)", (x0, y0), DIM)
        for arm, arm_name in enumerate(s.arm_names[:2]):
            y = y0 + 24 + arm * 70
            self.text(arm_name.replace("_", " "), (x0, y + 4))
            touched = s.wall_names(arm)
            for j, w in enumerate(WALL_NAMES):
                wx, wy = x0 + 90 + (j % 3) * 82, y + (j // 3) * 28
                on = w in touched
                self.box((wx, wy, 78, 24), AMBER if on else (45, 48, 58))
                self.text(w, (wx + 14, wy + 5), BG if on else DIM, self.small)
        y = y0 + 180
        self.text("min distance vs threshold", (x0, y), DIM)
        scale = self._distance_scale(s)
        for arm, arm_name in enumerate(s.arm_names[:2]):
            d = s.min_distance_m[arm]
            yy = y + 26 + arm * 52
            state = s.collision_state[arm]
            self.text(f"{arm_name.replace('_', ' ')}: {self._distance_text(d, state)}", (x0, yy))
            self._distance_bar(s, x0, yy + 20, 330, d, state, scale)
        thr = f"{100 * s.threshold_m:.1f} cm" if math.isfinite(s.threshold_m) else "-"
        self.text(f"threshold {thr}   closest: {s.min_pair or '-'}", (x0, y + 132), DIM, self.small)

    def _walls_and_distance_compact(self, s: HudState, x0: int, y0: int) -> None:
        """Three or four arms (the third and fourth from the status messages' extension fields): per arm its
        name and distance, a row of its six walls, its distance bar; above the messages panel."""
        self.text("walls (lit = touching), min distance", (x0, y0), DIM)
        scale = self._distance_scale(s)
        for arm, arm_name in enumerate(s.arm_names[:4]):
            y = y0 + 24 + arm * 66
            d = s.min_distance_all_m[arm] if arm < len(s.min_distance_all_m) else math.nan
            state = s.collision_state_all[arm] if arm < len(s.collision_state_all) else 0
            self.text(f"{arm_name.replace('_', ' ')}: {self._distance_text(d, state)}", (x0, y), FG, self.small)
            touched = s.wall_names(arm)
            for j, w in enumerate(WALL_NAMES):
                wx = x0 + j * 56
                on = w in touched
                self.box((wx, y + 18, 52, 20), AMBER if on else (45, 48, 58))
                self.text(w, (wx + 4, y + 21), BG if on else DIM, self.small)
            self._distance_bar(s, x0, y + 44, 330, d, state, scale)
        thr = f"{100 * s.threshold_m:.1f} cm" if math.isfinite(s.threshold_m) else "-"
        self.text(f"threshold {thr}   closest: {s.min_pair or '-'}", (x0, y0 + 24 + 4 * 66), DIM, self.small)

    @staticmethod
    def _distance_scale(s: HudState) -> float:
        return max(0.2, 3 * s.threshold_m) if math.isfinite(s.threshold_m) else 0.2

    @staticmethod
    def _distance_text(d: float, state: int) -> str:
        dtxt = f"{100 * d:.1f} cm" if math.isfinite(d) else "-"
        return f"{dtxt}  ({COLLISION_NAMES[state] if state < 3 else state})"

    def _distance_bar(self, s: HudState, x: int, y: int, w: int, d: float, state: int, scale: float) -> None:
        color = GREEN if state == 0 else (AMBER if state == 1 else RED)
        self.bar(x, y, w, 14, d / scale if math.isfinite(d) else math.nan, color,
                 s.threshold_m / scale if math.isfinite(s.threshold_m) else None)

    def _planner_can(self, s: HudState, x0: int, y0: int) -> None:
        y = y0 + 10
        self.text(f"planner: {s.planner_name}  preset {s.planner_preset}", (x0, y))
        self.bar(x0, y + 22, 290, 14, s.planner_progress, BLUE)
        self.text(f"{100 * s.planner_progress:.0f}%", (x0 + 298, y + 20), DIM, self.small)
        y += 60
        color = GREEN if s.can_name == "ok" else (AMBER if s.can_name == "degraded" else RED)
        self.text(f"CAN: {s.can_name}  nodes {s.can_nodes_ok}/{s.can_nodes_expected}  "
                  f"errors {s.can_error_frames}", (x0, y), color)
        self.bar(x0, y + 22, 290, 14, s.can_bus_load, color)
        self.text(f"load {100 * s.can_bus_load:.0f}%", (x0 + 298, y + 20), DIM, self.small)
        if s.unreferenced:   # the drives stay disabled until every joint has a position reference
            names = ", ".join(s.unreferenced)
            self.text(f"NOT REFERENCED: {names}  (home: {HOME_KEY})", (x0, y + 40), RED, self.small)
        y += 60
        tools = s.tools_m if len(s.tools_m) > 2 else (s.long_tool_m, s.short_tool_m)
        for k, (arm_name, tool) in enumerate(zip(s.arm_names[:4], tools, strict=False)):
            if all(math.isfinite(v) for v in tool):
                self.text(f"{arm_name.replace('_', ' ')} tool ({tool[0]:+.2f}, {tool[1]:+.2f}, {tool[2]:+.2f}) m",
                          (x0, y + 18 * k), DIM, self.small)

    def _statustext(self, s: HudState, x0: int, y0: int) -> None:
        self.text("messages", (x0, y0), DIM)
        for i, line in enumerate(list(s.statustext)[-8:]):
            color = RED if line.startswith(("EMERG", "ALERT", "CRIT", "ERROR")) else (
                AMBER if line.startswith("WARN") else FG)
            self.text(line[:95], (x0, y0 + 22 + i * 22), color)


def render_png(state: HudState, path: str | Path, now_s: float | None = None) -> Path:
    """Draw one HUD frame off-screen and save it as PNG."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    hud = Hud()
    surface = hud.draw(state, now_s)
    pygame.image.save(surface, str(path))
    return Path(path)
