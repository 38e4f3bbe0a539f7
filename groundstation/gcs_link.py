"""The ground station's side of the link: MANUAL_CONTROL, HEARTBEAT, commands with retries, TIMESYNC, and a
record of everything the robot sent back (for scripted runs, demos and tests).

Identity: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, default sysid 255 / compid 190 (MAV_COMP_ID_MISSIONPLANNER).
Non-blocking: :meth:`poll` drains the socket and returns at once; the app calls :meth:`tick` every frame.

Signing (https://mavlink.io/en/guide/message_signing.html): each instance signs with its own link id
(random 1..255 unless given), so two stations with the same sysid/compid never share a signing stream; and
its transmit timestamp is kept ahead of every authenticated timestamp it has received, so a robot whose
clock (or restored timestamp) runs ahead of this laptop's does not take our packets for replays.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from groundstation.actions import UnknownActionError, action_command, names_needed, param_action
from groundstation.command_sender import CommandSender, PendingCommand
from groundstation.hud_state import HudState
from onboard.link.dialect_loader import load_dialect
from onboard.link.manual_control import encode_axis
from onboard.link.signing import SignatureVerifier, attach, enable_outgoing, random_link_id
from onboard.link.transport import open_transport

SENT_INPUT = "GCS_SENT_INPUT"      # record entries of what we sent (not a MAVLink message)
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_CMD_REQUEST_MESSAGE = 512
MAV_RESULT_UNSUPPORTED = 3
NAMES_WAIT_S = 3.0   # an action naming the vehicle's arm/preset/joint waits this long for its DUALARM_ROBOT_INFO


def _jsonable(value: object) -> object:
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return None
    if isinstance(value, (bytes, bytearray)):
        return value.decode("ascii", "replace")
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


class GcsLink:
    def __init__(self, url: str = "udpout:127.0.0.1:14550", sysid: int = 255, compid: int = 190,
                 signing_key: bytes | None = None, target_sysid: int = 1, record: bool = False,
                 link_id: int | None = None) -> None:
        self.d = load_dialect()
        self.transport = open_transport(url)
        self.mav = self.d.MAVLink(None, sysid, compid)
        self.rx = self.d.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True
        self.link_id = random_link_id() if link_id is None else link_id
        self.verifier: SignatureVerifier | None = None
        if signing_key is not None:
            enable_outgoing(self.mav, signing_key, self.link_id)
            self.verifier = SignatureVerifier(signing_key, future_s=86400.0)   # a robot clock up to a day ahead
            attach(self.rx, self.verifier)
        self.sysid, self.compid, self.target = sysid, compid, target_sysid
        self.state = HudState(robot_sysid=target_sysid)
        self.commands = CommandSender()
        self.recording = record
        self.t0 = time.monotonic()
        self.messages: list[dict] = []
        self.rejected = 0
        self.sent = 0
        self._next_hb = 0.0
        self._next_timesync = 0.0
        # actions that name the vehicle's arms, presets or joints, held until it has named them (or
        # NAMES_WAIT_S, or it answered that it has no DUALARM_ROBOT_INFO): (action, when submitted)
        self.deferred: list[tuple[object, float]] = []
        self.command_errors: list[str] = []   # actions that could not be sent, with the reason
        self._info_requested = -1e9
        self._no_robot_info = False

    def close(self) -> None:
        self.transport.close()

    # --- sending ---
    def _send(self, msg: object) -> None:
        if self.verifier is not None:       # stay ahead of what we have seen (the robot's clock may run ahead)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, self.verifier.local_timestamp + 1)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.transport.send(bytes(buf))
        self.sent += 1

    def send_manual(self, x: float, y: float, z: float, r: float, buttons: int) -> None:
        """Sticks in [-1, 1] (x forward, y right, z up, r clockwise) and button bits 0..31."""
        self.state.sticks = (x, y, z, r)
        self.state.buttons = buttons
        if self.recording:
            self.messages.append({"t_s": round(time.monotonic() - self.t0, 4), "type": SENT_INPUT,
                                  "src": self.sysid, "fields": {"x": x, "y": y, "z": z, "r": r,
                                                                "buttons": buttons}})
        self._send(self.d.MAVLink_manual_control_message(
            self.target, encode_axis(x), encode_axis(y), encode_axis(z), encode_axis(r),
            buttons & 0xFFFF, buttons >> 16 & 0xFFFF))

    def send_heartbeat(self) -> None:
        self._send(self.d.MAVLink_heartbeat_message(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32) to the robot; its PARAM_VALUE echo (the value it took) is recorded."""
        self.state.last_command = f"param {name} {value:g}"
        self._send(self.d.MAVLink_param_set_message(self.target, 1, name.encode(), float(value), 9))

    def command(self, action: object, now_s: float | None = None) -> PendingCommand | None:
        """Queue an action (see :func:`groundstation.actions.action_command`); sent with retries by tick(). A
        ``param`` action is a PARAM_SET instead (no command: None). An action that names the vehicle's arm,
        preset or joint before the vehicle has named them all (DUALARM_ROBOT_INFO, streamed after connecting)
        is held (None; its names asked for with MAV_CMD_REQUEST_MESSAGE) and sent by :meth:`tick` once they are
        known: the names would otherwise be looked up in the project robot's. A name the vehicle does not have
        raises UnknownActionError (held: recorded in ``command_errors``)."""
        now = time.monotonic() if now_s is None else now_s
        param = param_action(action)   # type: ignore[arg-type]
        if param is not None:
            self.set_param(*param)
            return None
        if names_needed(action) and not self.state.names_known and not self._no_robot_info:   # type: ignore[arg-type]
            self.deferred.append((action, now))
            self.state.last_command = f"{action} (waiting for the vehicle's names)"
            self._request_robot_info(now)
            return None
        return self._submit(action, now)

    def _submit(self, action: object, now: float) -> PendingCommand:
        name, cmd_id, params = action_command(action, self.state)   # the vehicle's names once it gave them
        self.state.last_command = name
        return self.commands.submit(name, cmd_id, params, now)

    def _request_robot_info(self, now: float) -> None:
        if now - self._info_requested >= 1.0:
            self._info_requested = now
            self._send(self.d.MAVLink_command_long_message(self.target, 1, MAV_CMD_REQUEST_MESSAGE, 0,
                                                           float(self.d.MAVLINK_MSG_ID_DUALARM_ROBOT_INFO),
                                                           0, 0, 0, 0, 0, 0))

    def _send_deferred(self, now: float) -> None:
        waiting = []
        for action, t in self.deferred:
            if not (self.state.names_known or self._no_robot_info or now - t >= NAMES_WAIT_S):
                waiting.append((action, t))
                self._request_robot_info(now)
                continue
            try:
                self._submit(action, now)
            except UnknownActionError as e:
                why = f"{action}: not sent: {e}" + ("" if self.state.names_known else
                                                     f" (the vehicle did not name itself within {NAMES_WAIT_S:g} s)")
                self.command_errors.append(why)
                self.state.last_command = why
        self.deferred = waiting

    def tick(self, now_s: float | None = None) -> None:
        now = time.monotonic() if now_s is None else now_s
        if self.deferred:
            self._send_deferred(now)
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self.send_heartbeat()
        if now >= self._next_timesync:
            self._next_timesync = now + 1.0
            self._send(self.d.MAVLink_timesync_message(0, time.monotonic_ns()))
        for cmd, confirmation in self.commands.due(now):
            self._send(self.d.MAVLink_command_long_message(self.target, 1, cmd.command_id, confirmation,
                                                           *cmd.params))

    # --- receiving ---
    def poll(self) -> list[object]:
        out = []
        while True:
            got = self.transport.recv()
            if got is None:
                break
            msgs = self.rx.parse_buffer(got[0]) or []
            self.rx.buf, self.rx.buf_index = bytearray(), 0
            for m in msgs:
                if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN"):
                    self.rejected += 1
                    continue
                out.append(m)
                self._on_message(m)
        return out

    def _on_message(self, m: object) -> None:
        now = time.monotonic()
        t = m.get_type()
        if t == "COMMAND_ACK" and m.target_system in (0, self.sysid):
            if int(m.command) == MAV_CMD_REQUEST_MESSAGE and int(m.result) == MAV_RESULT_UNSUPPORTED:
                self._no_robot_info = True   # a vehicle without DUALARM_ROBOT_INFO: the project robot's names
            self.commands.on_ack(int(m.command), int(m.result), int(m.progress), now)
        elif t == "TIMESYNC" and int(m.tc1) != 0:
            self.state.rtt_ms = (time.monotonic_ns() - int(m.ts1)) / 1e6
        self.state.update(m, now)
        if self.recording:
            fields = {k: _jsonable(getattr(m, k)) for k in m.get_fieldnames()}
            self.messages.append({"t_s": round(now - self.t0, 4), "type": t, "src": m.get_srcSystem(),
                                  "seq": m.get_seq(), "fields": fields})

    # --- record ---
    def record_dict(self) -> dict:
        s = self.state
        return {
            "commands": [c.to_dict() for c in self.commands.history],
            "command_errors": list(self.command_errors),
            "statustext": [m["fields"]["text"] for m in self.messages if m["type"] == "STATUSTEXT"],
            "armed_seen": sorted({bool(m["fields"]["base_mode"] & 128) for m in self.messages
                                  if m["type"] == "HEARTBEAT" and m["src"] == self.target}),
            "safety_codes_seen": sorted({c for m in self.messages if m["type"] == "DUALARM_SAFETY_STATUS"
                                         for c in _codes(m["fields"]["active_codes"])}),
            "link": {"received": s.received, "lost": s.lost, "loss": s.loss, "rtt_ms": _jsonable(s.rtt_ms),
                     "rejected": self.rejected, "sent": self.sent},
            "messages": self.messages,
        }

    def write_record(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.record_dict(), indent=1))


def _codes(bits: int) -> list[str]:
    from groundstation.hud_state import SAFETY_CODE_BITS

    return [name for bit, name in SAFETY_CODE_BITS if bits & bit]


def _from_json(value: object) -> object:
    if value is None:
        return float("nan")          # NaN/inf were recorded as null
    if isinstance(value, list):
        return [_from_json(v) for v in value]
    if isinstance(value, str):
        return value.encode()
    return value


def replay_record(path: str | Path, until_s: float | None = None) -> tuple[HudState, float]:
    """HUD state after replaying a ``--record`` file (telemetry and the inputs that were sent) up to
    ``until_s`` (default: all of it), and the time of the last entry replayed."""
    data = json.loads(Path(path).read_text())
    state = HudState()
    state.input_source = f"recording {Path(path).name}"
    sent = [e for e in data["messages"] if e["type"] == SENT_INPUT and (until_s is None or e["t_s"] <= until_s)]
    if sent:
        f = sent[-1]["fields"]
        state.sticks = (f["x"], f["y"], f["z"], f["r"])
        state.buttons = f["buttons"]
    last = 0.0
    for t, msg in load_recorded_messages(path):
        if until_s is not None and t > until_s:
            break
        state.update(msg, t)
        last = t
    return state, last


def load_recorded_messages(path: str | Path, dialect: object | None = None) -> list[tuple[float, object]]:
    """Rebuild (t_s, message) pairs from a ``--record`` file, e.g. to render the HUD from a recording."""
    d = dialect or load_dialect()
    data = json.loads(Path(path).read_text())
    out = []
    for entry in data["messages"]:
        cls = getattr(d, f"MAVLink_{entry['type'].lower()}_message", None)
        if cls is None:
            continue
        kwargs = {k: _from_json(v) for k, v in entry["fields"].items()}
        msg = cls(**kwargs)
        msg._header = d.MAVLink_header(msg.id, seq=entry.get("seq", 0), srcSystem=entry["src"],
                                       srcComponent=1)
        out.append((entry["t_s"], msg))
    return out
