"""The robot's MAVLink endpoint: one I/O thread beside the control loop, never blocking it.

The thread drains the transport with ``select`` (plus a wake pipe for outgoing traffic), parses every datagram
with its own parser per peer (a garbage datagram cannot corrupt the next one), checks signatures
(:mod:`onboard.link.signing`), enforces control authority and hands results over through small locked slots:

- :meth:`take_input` - latest valid MANUAL_CONTROL as :class:`OperatorInput`, with the button edges pressed
  since the previous take accumulated (never lost between ticks);
- :meth:`take_commands` - COMMAND_LONG/COMMAND_INT for the service (:mod:`onboard.link.commands`), answered
  with :meth:`ack` (COMMAND_ACK, IN_PROGRESS with progress allowed any number of times before the final
  result);
- parameter protocol served from the :class:`ParamStore` (changes reach the loop through ``take_changes``);
- :meth:`send_telemetry` - latest :class:`TelemetrySnapshot`, sent at ``telemetry_rate_hz``;
- :meth:`statustext` - rate limited; a change of the active safety codes is reported by itself.

Identity (DESIGN.md contract): sysid 1, compid 1, MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC, HEARTBEAT at
``heartbeat_rate_hz`` with MAV_MODE_FLAG_SAFETY_ARMED when armed and the teleop mode in ``custom_mode``.

Control authority: the service reports who armed the robot with :meth:`set_armed`; while owned,
MANUAL_CONTROL, commands and PARAM_SET from other system ids are dropped or answered DENIED (e-stop
excepted when ``estop_from_any_gcs``). Authority is released on disarm or when the owner's HEARTBEAT is
older than ``operator_heartbeat_timeout_s`` (the service's watchdog should hold/disarm at that point too).
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from onboard.link import button_map, commands, param_protocol, statustext
from onboard.link.config import LinkConfig
from onboard.link.dialect_loader import load_dialect
from onboard.link.manual_control import ManualControlRejected, decode_manual_control
from onboard.link.params import ParamStore
from onboard.link.signing import SignatureVerifier, attach, enable_outgoing, read_key_file
from onboard.link.telemetry import TelemetrySnapshot, encode_snapshot
from onboard.link.transport import Transport, open_transport
from onboard.teleop.operator_input import OperatorInput

# MAV_RESULT (common.xml)
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS, CANCELLED = range(7)
# MAV_SEVERITY
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)

PacketHook = Callable[[str, object, bytes, str], None]
PARSERS_MAX = 64
FTP_NAK = 129
FTP_OPEN_OPCODES = (4, 6, 7, 8)        # OpenFileRO, CreateFile, OpenFileWO, ListDirectory's siblings
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
PENDING_MAX_S = 30.0     # a command the service has not answered for this long no longer blocks its retries


@dataclass
class LinkCounters:
    """Every packet the endpoint refused, by reason, and some totals."""

    datagrams: int = 0
    rx_over_budget: int = 0         # datagrams read and dropped unparsed beyond the receive budget (a flood)
    packets_in: int = 0
    packets_out: int = 0
    bad_prefix: int = 0             # garbage bytes before a frame marker
    bad_crc: int = 0
    bad_length: int = 0
    truncated: int = 0              # datagram ended inside a frame
    malformed: int = 0              # any other parse error
    unsigned: int = 0               # signing on, packet had no signature
    bad_signature: int = 0
    replayed: int = 0               # timestamp not increasing on its stream
    stale_stream: int = 0           # new stream more than a minute behind our clock
    unknown_message: int = 0
    own_sysid: int = 0              # a packet claiming our own system id
    not_for_us: int = 0             # target_system is another vehicle
    axis_out_of_range: int = 0
    input_not_owner: int = 0        # MANUAL_CONTROL from a non-owner while owned
    command_denied_authority: int = 0
    command_bad_params: int = 0
    command_unsupported: int = 0
    command_duplicate: int = 0
    command_queue_full: int = 0
    param_refused: int = 0
    param_denied_authority: int = 0
    authority_released_link_loss: int = 0
    hook_errors: int = 0
    seq_lost: int = 0               # sequence gaps seen in received streams
    statustext_dropped: int = 0
    valid_inputs: int = 0
    commands_received: int = 0


@dataclass
class _Pending:
    command: commands.Command
    last_ack: object | None = None


class MavlinkEndpoint:
    def __init__(self, config: LinkConfig, params: ParamStore, signing_key: bytes | None = None,
                 packet_hook: PacketHook | None = None) -> None:
        self.config = config
        self.params = params
        self.dialect = load_dialect()
        if signing_key is None and config.signing_key_file:
            signing_key = read_key_file(config.signing_key_file)
        self.signing_key = signing_key
        self.verifier = SignatureVerifier(signing_key) if signing_key is not None else None
        self.packet_hook = packet_hook
        if button_map.param_name(0) not in params.names():
            button_map.register_button_params(params)
        self._functions = button_map.functions_from_store(params)
        self.counters = LinkCounters()
        self._lock = threading.Lock()
        self._boot_s = time.monotonic()
        # state shared with the caller (under _lock)
        self._latest: OperatorInput | None = None
        self._pressed: set[str] = set()
        self._extension: dict[str, float] = {}
        self._commands: deque[commands.Command] = deque()
        self._outbox: deque[tuple] = deque()
        self._snapshot: TelemetrySnapshot | None = None
        self._armed = False
        self._owner: int | None = None
        self._mode = 0
        # I/O thread state
        self._parsers: dict[object, object] = {}
        self._prev_bits: dict[int, int] = {}
        self._heartbeats: dict[int, float] = {}
        self._seq: dict[tuple[int, int], int] = {}
        self._pending: dict[tuple, _Pending] = {}
        self._recent_acks: dict[tuple, tuple[float, object]] = {}
        self._reported_codes: frozenset[str] = frozenset()
        self._window = [0, 0, 0]   # received, lost, drop rate in 1e-4
        self._texts = statustext.StatusTextQueue(config.statustext_rate_hz, config.statustext_burst,
                                                 config.statustext_queue_max, time.monotonic())
        self._tx = self.dialect.MAVLink(None, config.system_id, config.component_id)
        if signing_key is not None:
            enable_outgoing(self._tx, signing_key, config.signing_link_id)
        self.transport: Transport = open_transport(config.url, config.max_peers, config.peer_timeout_s)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ public API (any thread)
    @property
    def local_address(self) -> tuple[str, int] | str:
        return self.transport.local_address

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.transport.close()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> MavlinkEndpoint:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def take_input(self) -> OperatorInput | None:
        """Latest valid operator input (None before the first one), with ``pressed`` = the rising edges
        accumulated since the previous call."""
        with self._lock:
            if self._latest is None:
                return None
            out = dataclasses.replace(self._latest, pressed=frozenset(self._pressed))
            self._pressed.clear()
            return out

    def extension_axes(self) -> dict[str, float]:
        """MANUAL_CONTROL extension axes (s, t, aux1..aux6) of the latest input, where present."""
        with self._lock:
            return dict(self._extension)

    def take_commands(self) -> list[commands.Command]:
        with self._lock:
            out = list(self._commands)
            self._commands.clear()
            return out

    def ack(self, command: commands.Command, result: int, progress: float | None = None,
            text: str | None = None) -> None:
        """COMMAND_ACK to the sender. ``progress`` is a fraction 0..1 (sent as percent with IN_PROGRESS);
        ``text`` goes out as STATUSTEXT (INFO when accepted / in progress, WARNING otherwise)."""
        with self._lock:
            self._outbox.append(("ack", command, int(result), progress))
            if text:
                severity = INFO if result in (ACCEPTED, IN_PROGRESS) else WARNING
                self._texts.put(severity, text)
        self._wake()

    def statustext(self, severity: int, text: str) -> None:
        self._text(int(severity), text)
        self._wake()

    def _text(self, severity: int, text: str) -> None:
        with self._lock:
            self._texts.put(severity, text)

    def send_telemetry(self, snapshot: TelemetrySnapshot) -> None:
        """Store the latest snapshot; the I/O thread sends it at ``telemetry_rate_hz``. Never blocks."""
        with self._lock:
            self._snapshot = snapshot
            self._mode = snapshot.mode

    def set_armed(self, armed: bool, owner_sysid: int | None = None) -> None:
        """The service's arming state: armed with the owner (the ground station that armed), or disarmed
        (authority released)."""
        with self._lock:
            self._armed = bool(armed)
            self._owner = owner_sysid if armed else None
            if armed and self._latest is not None and self._latest.source_sysid != owner_sysid:
                self._latest = None
                self._pressed.clear()

    def set_mode(self, mode: int) -> None:
        with self._lock:
            self._mode = int(mode)

    @property
    def owner_sysid(self) -> int | None:
        with self._lock:
            return self._owner

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._armed

    def operator_heartbeat_age_s(self) -> float:
        """Age of the owner's last HEARTBEAT (any GCS's while nobody owns the robot); inf if none."""
        with self._lock:
            owner = self._owner
            beats = dict(self._heartbeats)
        now = time.monotonic()
        if owner is not None:
            t = beats.get(owner)
            return math.inf if t is None else now - t
        return min((now - t for t in beats.values()), default=math.inf)

    def heartbeat_age_s(self, sysid: int) -> float:
        """Age of the last HEARTBEAT from ground station ``sysid``; inf if it never sent one."""
        with self._lock:
            t = self._heartbeats.get(sysid)
        return math.inf if t is None else time.monotonic() - t

    def counters_dict(self) -> dict[str, int]:
        with self._lock:
            out = dataclasses.asdict(self.counters)
        out["statustext_dropped"] = self._texts.dropped
        return out

    # ------------------------------------------------------------------ I/O thread
    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    def _run(self) -> None:
        cfg = self.config
        next_hb = next_tm = time.monotonic()
        next_window = next_hb + 2.0
        fd = self.transport.fileno()
        tokens, t_tokens = float(cfg.rx_burst), time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = max(0.0, min(cfg.select_timeout_s, next_hb - now, next_tm - now))
            try:
                ready, _, _ = select.select([fd, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                break
            if self._wake_r in ready:
                try:
                    os.read(self._wake_r, 4096)
                except OSError:
                    pass
            if fd in ready:
                now = time.monotonic()
                tokens = min(cfg.rx_burst, tokens + (now - t_tokens) * cfg.rx_budget_datagrams_s)
                t_tokens = now
                for _ in range(1024):
                    got = self.transport.recv()
                    if got is None:
                        break
                    if tokens >= 1.0:
                        tokens -= 1.0
                        self._on_bytes(got[0], got[1], time.monotonic())
                    else:
                        self.counters.rx_over_budget += 1
            now = time.monotonic()
            self._flush_outbox()
            if now >= next_hb:
                next_hb = now + 1.0 / cfg.heartbeat_rate_hz
                self._send_heartbeat()
                self._check_link_loss(now)
            if now >= next_tm:
                next_tm = now + 1.0 / cfg.telemetry_rate_hz
                self._send_telemetry_now()
            if now >= next_window:
                next_window = now + 2.0
                rx, lost, _ = self._window
                self._window = [0, 0, int(10000 * lost / (rx + lost)) if rx + lost else 0]
            self._flush_texts(now)

    def _parser(self, peer: object) -> object:
        mav = self._parsers.get(peer)
        if mav is None:
            if len(self._parsers) >= PARSERS_MAX:
                self._parsers.pop(next(iter(self._parsers)))
            mav = self.dialect.MAVLink(None, 0, 0)
            mav.robust_parsing = True
            if self.verifier is not None:
                attach(mav, self.verifier)
            self._parsers[peer] = mav
        return mav

    def _on_bytes(self, data: bytes, peer: object, now: float) -> None:
        self.counters.datagrams += 1
        mav = self._parser(peer)
        chunk: bytes = data
        while True:
            if self.verifier is not None:
                self.verifier.last_result = None
            try:
                msg = mav.parse_char(chunk)
            except Exception:            # the parser must never take the thread down
                self.counters.malformed += 1
                mav.buf, mav.buf_index = bytearray(), 0
                break
            chunk = b""
            if msg is None:
                break
            self._classify(msg, now)
        if self.transport.datagram and mav.buf_len() > 0:
            self.counters.truncated += 1
            mav.buf, mav.buf_index = bytearray(), 0
            mav.expected_length = 8

    def _signing_result(self, ok_msg: bool) -> str:
        if self.verifier is None:
            return "off"
        result = self.verifier.last_result
        if result is None:
            return "unsigned"
        return result if not ok_msg or result != "ok" else "ok"

    def _hook(self, direction: str, msg: object, raw: bytes, signing_result: str) -> None:
        if self.packet_hook is None:
            return
        try:
            self.packet_hook(direction, msg, raw, signing_result)
        except Exception:
            self.counters.hook_errors += 1

    def _classify(self, msg: object, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            sig = self._signing_result(False)
            if reason.startswith("Invalid signature"):
                if sig == "unsigned":
                    self.counters.unsigned += 1
                elif sig == "replayed":
                    self.counters.replayed += 1
                elif sig == "stale_stream":
                    self.counters.stale_stream += 1
                else:
                    self.counters.bad_signature += 1
            elif "CRC" in reason:
                self.counters.bad_crc += 1
            elif "prefix" in reason or "incompat" in reason:
                self.counters.bad_prefix += 1
            elif "length" in reason:
                self.counters.bad_length += 1
            else:
                self.counters.malformed += 1
            self._hook("in", msg, bytes(msg.data), sig)
            return
        sig = self._signing_result(True)
        self._hook("in", msg, bytes(msg.get_msgbuf()), sig)
        if mtype.startswith("UNKNOWN"):
            self.counters.unknown_message += 1
            return
        self.counters.packets_in += 1
        src = msg.get_srcSystem()
        if src == self.config.system_id:
            self.counters.own_sysid += 1
            return
        key = (src, msg.get_srcComponent())
        last = self._seq.get(key)
        if last is not None:
            gap = (msg.get_seq() - last - 1) % 256
            if gap < 128:               # larger "gaps" are reorders or restarts, not loss
                self.counters.seq_lost += gap
                self._window[1] += gap
        self._seq[key] = msg.get_seq()
        self._window[0] += 1
        handler = self._HANDLERS.get(mtype)
        if handler is not None:
            handler(self, msg, now)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.config.system_id) and (
            target_component is None or target_component in (0, self.config.component_id))
        if not ok:
            self.counters.not_for_us += 1
        return ok

    def _owner_allows(self, sysid: int) -> bool:
        with self._lock:
            return self._owner is None or self._owner == sysid

    # --- handlers ---
    def _on_heartbeat(self, msg: object, now: float) -> None:
        with self._lock:
            self._heartbeats[msg.get_srcSystem()] = now

    def _on_manual_control(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target):
            return
        src = msg.get_srcSystem()
        if not self._owner_allows(src):
            self.counters.input_not_owner += 1
            return
        try:
            axes = decode_manual_control(msg)
        except ManualControlRejected:
            self.counters.axis_out_of_range += 1
            return
        functions = self._functions
        held = button_map.functions_of_bits(axes.bits, functions)
        prev = button_map.functions_of_bits(self._prev_bits.get(src, 0), functions)
        self._prev_bits[src] = axes.bits
        with self._lock:
            self.counters.valid_inputs += 1
            self._pressed |= held - prev
            self._latest = OperatorInput(stamp_s=now, source_sysid=src, x=axes.x, y=axes.y, z=axes.z,
                                         r=axes.r, held=held, pressed=frozenset(),
                                         invalid_axes=axes.invalid_axes, seq=self.counters.valid_inputs)
            self._extension = axes.extension

    def _on_command(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        self.counters.commands_received += 1
        cmd_id = int(msg.command)
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        key = commands.retry_key(src, comp, cmd_id, commands.command_params(msg))
        if cmd_id in commands.ENDPOINT_COMMANDS:
            self._endpoint_command(msg, cmd_id)
            return
        if cmd_id not in commands.SERVICE_COMMANDS:
            self.counters.command_unsupported += 1
            self._send_ack(cmd_id, UNSUPPORTED, src, comp)
            return
        pending = self._pending.get(key)
        if pending is not None and now - pending.command.received_s > PENDING_MAX_S:
            del self._pending[key]          # the service never answered: let the retry through
            pending = None
        if pending is not None:
            self.counters.command_duplicate += 1
            if pending.last_ack is not None:
                self._send(pending.last_ack)
            return
        recent = self._recent_acks.get(key)
        confirmation = int(getattr(msg, "confirmation", 0) or 0)
        if recent is not None and confirmation > 0 and now - recent[0] <= self.config.command_dedup_window_s:
            self.counters.command_duplicate += 1
            self._send(recent[1])
            return
        try:
            command = commands.parse_command(msg, now)
        except commands.CommandRejected as e:
            self.counters.command_bad_params += 1
            self._send_ack(cmd_id, DENIED, src, comp)
            self._text(WARNING, str(e))
            return
        estop_exempt = command.kind == "estop" and self.config.estop_from_any_gcs
        if not estop_exempt and not self._owner_allows(src):
            self.counters.command_denied_authority += 1
            self._send_ack(cmd_id, DENIED, src, comp)
            self._text(WARNING, f"GCS {src} denied: robot is controlled by GCS {self._owner}")
            return
        with self._lock:
            if len(self._commands) >= self.config.command_queue_max:
                self.counters.command_queue_full += 1
                full = True
            else:
                self._commands.append(command)
                full = False
        if full:
            self._send_ack(cmd_id, TEMPORARILY_REJECTED, src, comp)
            return
        self._pending[key] = _Pending(command)

    def _endpoint_command(self, msg: object, cmd_id: int) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        d = self.dialect
        if cmd_id == commands.CMD_REQUEST_MESSAGE:
            wanted = int(msg.param1)
        elif cmd_id == commands.CMD_REQUEST_PROTOCOL_VERSION:
            wanted = d.MAVLINK_MSG_ID_PROTOCOL_VERSION
        else:
            wanted = d.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        reply = None
        if wanted == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (d.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                    | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
            reply = d.MAVLink_autopilot_version_message(caps, 0x00010000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                        0, 0, 0)
        elif wanted == d.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            reply = d.MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)
        elif wanted == d.MAVLINK_MSG_ID_HEARTBEAT:
            reply = self._heartbeat_message()
        if reply is None:
            self.counters.command_unsupported += 1
            self._send_ack(cmd_id, UNSUPPORTED, src, comp)
            return
        self._send_ack(cmd_id, ACCEPTED, src, comp)
        self._send(reply)

    def _on_param_request_list(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        for name in self.params.names():
            self._send(param_protocol.param_value_message(self.dialect, self.params, name))

    def _on_param_request_read(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        try:
            name = (self.params.name_at(int(msg.param_index)) if int(msg.param_index) >= 0
                    else param_protocol.decode_param_id(msg.param_id))
            self._send(param_protocol.param_value_message(self.dialect, self.params, name))
        except KeyError:
            self.counters.param_refused += 1
            self._text(WARNING, f"no parameter {param_protocol.decode_param_id(msg.param_id)!r}")

    def _on_param_set(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        name = param_protocol.decode_param_id(msg.param_id)
        if name not in self.params.names():
            self.counters.param_refused += 1
            self._text(WARNING, f"PARAM_SET refused: no parameter {name!r}")
            return
        src = msg.get_srcSystem()
        if not self._owner_allows(src):
            self.counters.param_denied_authority += 1
            self._text(WARNING, f"PARAM_SET {name} refused: robot is controlled by GCS {self._owner}")
        elif not param_protocol.type_acceptable(self.params, name, int(msg.param_type)):
            self.counters.param_refused += 1
            self._text(WARNING, f"PARAM_SET {name} refused: wrong type {int(msg.param_type)}")
        else:
            result = self.params.set(name, float(msg.param_value))
            if not result.accepted:
                self.counters.param_refused += 1
                self._text(WARNING, f"PARAM_SET refused: {result.reason}")
            elif name.startswith("BTN"):
                self._functions = button_map.functions_from_store(self.params)
        self._send(param_protocol.param_value_message(self.dialect, self.params, name))

    def _on_mission_request_list(self, msg: object, now: float) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            self._send(self.dialect.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)))

    def _on_mission_other(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        d = self.dialect
        clear = msg.get_type() == "MISSION_CLEAR_ALL"
        result = d.MAV_MISSION_ACCEPTED if clear else d.MAV_MISSION_UNSUPPORTED
        self._send(d.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                 getattr(msg, "mission_type", 0)))

    def _on_timesync(self, msg: object, now: float) -> None:
        if int(msg.tc1) == 0:   # a request: answer with our time, echoing ts1 (TIMESYNC protocol)
            self._send(self.dialect.MAVLink_timesync_message(time.monotonic_ns(), int(msg.ts1)))

    def _on_file_transfer(self, msg: object, now: float) -> None:
        """MAVLink FTP (https://mavlink.io/en/services/ftp.html) is not offered: every request gets a NAK
        (FileNotFound for opens, UnknownCommand otherwise) so clients such as MAVProxy fall back to the
        parameter protocol at once instead of timing out."""
        if not self._for_us(msg.target_system, msg.target_component):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            self.counters.malformed += 1
            return
        seq = int.from_bytes(payload[0:2], "little")
        session, opcode = payload[2], payload[3]
        error = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_OPEN_OPCODES else FTP_ERR_UNKNOWN_COMMAND
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2], reply[3], reply[4], reply[5] = session, FTP_NAK, 1, opcode
        reply[12] = error
        self._send(self.dialect.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                                       msg.get_srcComponent(), list(reply)))

    _HANDLERS: dict[str, Callable] = {
        "HEARTBEAT": _on_heartbeat,
        "MANUAL_CONTROL": _on_manual_control,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "MISSION_COUNT": _on_mission_other,
        "MISSION_CLEAR_ALL": _on_mission_other,
        "MISSION_REQUEST_INT": _on_mission_other,
        "MISSION_REQUEST": _on_mission_other,
        "TIMESYNC": _on_timesync,
        "FILE_TRANSFER_PROTOCOL": _on_file_transfer,
    }

    # --- sending ---
    def _send(self, msg: object) -> None:
        if self.signing_key is not None:
            self._tx.signing.timestamp = max(self._tx.signing.timestamp,
                                             self.verifier.local_timestamp if self.verifier else 0)
        try:
            buf = msg.pack(self._tx)
        except Exception:
            self.counters.malformed += 1
            return
        self._tx.seq = (self._tx.seq + 1) % 256
        self.transport.send(buf)
        self.counters.packets_out += 1
        self._hook("out", msg, bytes(buf), "signed" if self.signing_key is not None else "off")

    def _send_ack(self, cmd_id: int, result: int, sysid: int, compid: int, progress: int = 0) -> object:
        msg = self.dialect.MAVLink_command_ack_message(cmd_id, result, progress, 0, sysid, compid)
        self._send(msg)
        return msg

    def _flush_outbox(self) -> None:
        now = time.monotonic()
        while True:
            with self._lock:
                if not self._outbox:
                    return
                item = self._outbox.popleft()
            _, command, result, progress = item
            key = commands.retry_key(command.source_sysid, command.source_compid, command.command_id,
                                     command.params)
            pct = 255 if progress is None else int(round(100 * min(max(progress, 0.0), 1.0)))
            msg = self._send_ack(command.command_id, result, command.source_sysid, command.source_compid,
                                 pct if result == IN_PROGRESS else 0)
            if result == IN_PROGRESS:
                pending = self._pending.setdefault(key, _Pending(command))
                pending.last_ack = msg
            else:
                self._pending.pop(key, None)
                self._recent_acks[key] = (now, msg)
                if len(self._recent_acks) > 256:
                    self._recent_acks.pop(next(iter(self._recent_acks)))

    def _heartbeat_message(self) -> object:
        d = self.dialect
        with self._lock:
            armed, mode, snap = self._armed, self._mode, self._snapshot
        base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (d.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        if snap is not None and snap.estop:
            state = d.MAV_STATE_EMERGENCY
        else:
            state = d.MAV_STATE_ACTIVE if armed else d.MAV_STATE_STANDBY
        return d.MAVLink_heartbeat_message(d.MAV_TYPE_GROUND_ROVER, d.MAV_AUTOPILOT_GENERIC, base, mode,
                                           state, 3)

    def _send_heartbeat(self) -> None:
        self._send(self._heartbeat_message())

    def _check_link_loss(self, now: float) -> None:
        with self._lock:
            owner = self._owner
            t = self._heartbeats.get(owner) if owner is not None else None
            lost = owner is not None and (t is None or now - t > self.config.operator_heartbeat_timeout_s)
            if lost:
                self._owner = None
                self.counters.authority_released_link_loss += 1
        if lost:
            self._text(CRITICAL, f"operator link lost (GCS {owner}): control authority released")

    def _send_telemetry_now(self) -> None:
        with self._lock:
            snap = self._snapshot
        if snap is None:
            return
        errors = sum(getattr(self.counters, f) for f in (
            "bad_prefix", "bad_crc", "bad_length", "truncated", "malformed", "unsigned", "bad_signature",
            "replayed", "stale_stream", "axis_out_of_range"))
        t_ms = int((time.monotonic() - self._boot_s) * 1000)
        for msg in encode_snapshot(self.dialect, snap, t_ms, self._window[2], errors):
            self._send(msg)

    def _flush_texts(self, now: float) -> None:
        with self._lock:
            snap = self._snapshot
            codes = frozenset(snap.active_codes) if snap is not None else self._reported_codes
            report = codes != self._reported_codes and self._texts.bucket.take(now)
        if report:
            added = sorted(codes - self._reported_codes)
            removed = sorted(self._reported_codes - codes)
            text = "safety: " + (",".join(sorted(codes)) or "clear")
            if added or removed:
                text += " (" + " ".join([f"+{c}" for c in added] + [f"-{c}" for c in removed]) + ")"
            self._reported_codes = codes
            severity = WARNING if added else INFO
            for raw, text_id, seq in statustext.chunks(text, 0xFFFF):
                self._send(self.dialect.MAVLink_statustext_message(severity, raw, text_id, seq))
        with self._lock:
            due = self._texts.due(now)
        for severity, raw, text_id, seq in due:
            self._send(self.dialect.MAVLink_statustext_message(severity, raw, text_id, seq))

