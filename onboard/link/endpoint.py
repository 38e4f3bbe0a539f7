"""The robot's MAVLink endpoint: one I/O thread beside the control loop, never blocking it.

The thread waits on the transport with ``select`` (plus a wake pipe for outgoing traffic), parses every
datagram with its own parser per peer (a garbage datagram cannot corrupt the next one), checks signatures
(:mod:`onboard.link.signing`), enforces control authority and hands results over through small locked slots:

- :meth:`take_input` - latest valid MANUAL_CONTROL as :class:`OperatorInput`, with the button edges pressed
  since the previous take accumulated (never lost between ticks);
- :meth:`take_commands` - COMMAND_LONG/COMMAND_INT/COMMAND_CANCEL for the service
  (:mod:`onboard.link.commands`), answered with :meth:`ack` (COMMAND_ACK, IN_PROGRESS with progress allowed
  any number of times before the final result) or :meth:`ack_cancelled`;
- parameter protocol served from the :class:`ParamStore` (changes reach the loop through ``take_changes``),
  PARAM_VALUE bursts paced at ``param_rate_hz``;
- :meth:`send_telemetry` - latest :class:`TelemetrySnapshot`, streamed at ``telemetry_rate_hz`` or at the
  intervals set with SET_MESSAGE_INTERVAL (:mod:`onboard.link.streams`); on a serial line within a share of
  its capacity;
- :meth:`statustext` - by priority and rate limited (:mod:`onboard.link.statustext`); a change of the
  active safety codes is reported by itself; repeated refusals are summarised.

Containment: every handler runs guarded. A packet whose handling raises is counted (``handler_errors``),
logged with its bytes (logger ``onboard.link``), answered (COMMAND_ACK FAILED, PARAM_ERROR) and dropped;
the thread goes on. :meth:`alive` says whether the thread runs and made progress within ``stall_s``;
:meth:`restart` replaces a dead or stuck thread (and its socket), keeping parameters, keys and counters.

Budgets (:mod:`onboard.link.budget`): frames and parse time per source; the owner's socket is read first
with its own budget; a source becomes a peer only after a valid frame (valid signature when signing is on)
and the owner's address is never evicted (:mod:`onboard.link.transport`).

Identity (DESIGN.md contract): sysid 1, compid 1, MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC, HEARTBEAT at
``heartbeat_rate_hz`` with MAV_MODE_FLAG_SAFETY_ARMED when armed and the teleop mode in ``custom_mode``.

Control authority: the service reports who armed the robot with :meth:`set_armed`; while owned,
MANUAL_CONTROL, commands and PARAM_SET from other system ids are dropped or answered TEMPORARILY_REJECTED,
except an e-stop (DO_FLIGHTTERMINATION, MAVSDK ``kill()`` = ARM_DISARM 0 with 21196, or the rising edge of
the e-stop button in a non-owner's MANUAL_CONTROL), delivered as ``Command(kind="estop")`` from any
authenticated station when ``estop_from_any_gcs``. Authority is released on disarm or when the owner's
HEARTBEAT is older than ``operator_heartbeat_timeout_s`` (the service's watchdog stops and disarms then).
Late MANUAL_CONTROL (a sequence number not newer than the last one of that station) is dropped, so a
delayed or copied packet cannot make a second button edge even without signing.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from onboard.link import button_map, commands, param_protocol, statustext
from onboard.link import constants as C
from onboard.link.budget import BudgetSpec, RxBudgets, SourceBudget
from onboard.link.config import LinkConfig
from onboard.link.dialect_loader import load_dialect
from onboard.link.manual_control import ManualControlRejected, decode_manual_control
from onboard.link.params import ParamStore
from onboard.link.signing import (
    Keyring,
    SignatureVerifier,
    TimestampStore,
    attach,
    enable_outgoing,
    read_keys,
)
from onboard.link.streams import StreamIntervalError, Streams
from onboard.link.telemetry import RobotInfo, TelemetrySnapshot, encode_snapshot, robot_info_message
from onboard.link.transport import SHARED, Transport, UdpTransport, open_transport
from onboard.teleop.operator_input import OperatorInput

# short names of onboard.link.constants (the one definition), also kept for callers that imported them here
ACCEPTED, TEMPORARILY_REJECTED, DENIED = C.MAV_RESULT_ACCEPTED, C.MAV_RESULT_TEMPORARILY_REJECTED, C.MAV_RESULT_DENIED
UNSUPPORTED, FAILED, IN_PROGRESS = C.MAV_RESULT_UNSUPPORTED, C.MAV_RESULT_FAILED, C.MAV_RESULT_IN_PROGRESS
CANCELLED = C.MAV_RESULT_CANCELLED
EMERGENCY, ALERT, CRITICAL, ERROR = (C.MAV_SEVERITY_EMERGENCY, C.MAV_SEVERITY_ALERT, C.MAV_SEVERITY_CRITICAL,
                                     C.MAV_SEVERITY_ERROR)
WARNING, NOTICE, INFO, DEBUG = C.MAV_SEVERITY_WARNING, C.MAV_SEVERITY_NOTICE, C.MAV_SEVERITY_INFO, C.MAV_SEVERITY_DEBUG

log = logging.getLogger("onboard.link")

PacketHook = Callable[[str, object, bytes, str], None]
PARSERS_MAX = 64
FTP_NAK = 129
FTP_OPEN_OPCODES = (4, 6, 7, 8)        # OpenFileRO, CreateFile, OpenFileWO, ListDirectory's siblings
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
PENDING_MAX_S = 30.0     # a command the service has not answered for this long no longer blocks its retries
DATAGRAMS_PER_TURN = 64  # datagrams read from one source before the others (and the owner again) get a turn
DROP_PER_TURN = 64       # datagrams read and dropped unparsed from the shared socket over budget, per turn
MAINTAIN_S = 0.5
# streamed messages, in the order they are sent when a serial line cannot take them all
STREAM_PRIORITY = ("DUALARM_SAFETY_STATUS", "SYS_STATUS", "DUALARM_SYSTEM_STATUS", "DUALARM_TOOL_STATE",
                   "DUALARM_JOINT_STATE", "DUALARM_ROBOT_INFO")
SIGNATURE_FAILURES = {"unsigned": "unsigned", "replayed": "replayed", "stale_stream": "stale_stream",
                      "future": "future_timestamp"}


@dataclass
class LinkCounters:
    """Every packet the endpoint refused, by reason, and some totals."""

    datagrams: int = 0
    rx_over_budget: int = 0         # over budget: shared-socket datagrams dropped unparsed, or a peer's turn skipped
    rx_frames_over_budget: int = 0  # datagrams cut short (rest of the frames dropped) by the budget
    packets_in: int = 0
    packets_out: int = 0
    bad_prefix: int = 0             # garbage bytes before a frame marker
    bad_crc: int = 0
    bad_length: int = 0
    truncated: int = 0              # datagram ended inside a frame
    malformed: int = 0              # any other parse error
    unsigned: int = 0               # signing on, packet had no signature
    bad_signature: int = 0          # wrong key, or no key for the claimed sysid
    replayed: int = 0               # timestamp not increasing on its stream
    stale_stream: int = 0           # new stream more than a minute behind our clock
    future_timestamp: int = 0       # signed timestamp too far ahead of our clock
    unknown_message: int = 0
    own_sysid: int = 0              # a packet claiming our own system id
    not_for_us: int = 0             # target_system is another vehicle
    axis_out_of_range: int = 0
    late_input: int = 0             # MANUAL_CONTROL older than (or a copy of) the last one of its station
    input_not_owner: int = 0        # MANUAL_CONTROL from a non-owner while owned
    estop_from_non_owner: int = 0   # e-stop button edges of non-owners delivered as commands
    command_denied_authority: int = 0
    command_bad_params: int = 0
    command_unsupported: int = 0
    command_duplicate: int = 0
    command_queue_full: int = 0
    cancel_ignored: int = 0         # COMMAND_CANCEL with no such command running
    param_refused: int = 0
    param_denied_authority: int = 0
    authority_released_link_loss: int = 0
    handler_errors: int = 0         # a handler raised: packet dropped, answered FAILED / PARAM_ERROR
    hook_errors: int = 0
    seq_lost: int = 0               # sequence gaps seen in received streams
    statustext_dropped: int = 0
    statustext_summarised: int = 0  # repeated refusals folded into a summary
    telemetry_skipped: int = 0      # streamed messages left out to fit the serial line
    peers_admitted: int = 0
    peers_refused: int = 0          # no room: every peer slot is protected
    valid_inputs: int = 0
    commands_received: int = 0
    restarts: int = 0
    signing_save_errors: int = 0


@dataclass
class _Pending:
    command: commands.Command
    last_ack: object | None = None


@dataclass
class _Generation:
    """One run of the I/O thread: its stop flag and wake pipe (a restart makes a new one)."""

    thread: threading.Thread
    stop: threading.Event
    wake_r: int
    wake_w: int


class MavlinkEndpoint:
    def __init__(self, config: LinkConfig, params: ParamStore, signing_key: bytes | Keyring | None = None,
                 packet_hook: PacketHook | None = None) -> None:
        self.config = config
        self.params = params
        self.dialect = load_dialect()
        if signing_key is None and config.signing_key_file:
            signing_key = read_keys(config.signing_key_file)
        self.keyring: Keyring | None = (Keyring.shared(signing_key) if isinstance(signing_key, bytes)
                                        else signing_key)
        self.signing_key = self.keyring.first() if self.keyring is not None else None
        self._ts_store = TimestampStore(self._timestamp_path())
        self.verifier: SignatureVerifier | None = None
        if self.keyring is not None:
            restored, streams = self._ts_store.load()
            self.verifier = SignatureVerifier(self.keyring, config.signing_future_s, restored, streams)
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
        self._progress_s = 0.0
        # I/O thread state
        self._parsers: dict[object, object] = {}
        self._prev_bits: dict[int, int] = {}
        self._input_seq: dict[tuple, tuple[int, float]] = {}
        self._current_peer: object = None
        self._heartbeats: dict[int, float] = {}
        self._seq: dict[tuple[int, int], int] = {}
        self._pending: dict[tuple, _Pending] = {}
        self._recent_acks: dict[tuple, tuple[float, object]] = {}
        self._cancels_delivered: set[int] = set()
        self._reported_codes: frozenset[str] = frozenset()
        self._window = [0, 0, 0]   # received, lost, drop rate in 1e-4
        now = time.monotonic()
        self._texts = statustext.StatusTextQueue(config.statustext_rate_hz, config.statustext_burst,
                                                 config.statustext_queue_max, now)
        self._repeats = statustext.RepeatSummary(config.statustext_repeat_window_s)
        d = self.dialect
        self._stream_ids = {getattr(d, f"MAVLINK_MSG_ID_{n}"): n for n in STREAM_PRIORITY}
        self.streams = Streams(tuple(self._stream_ids), 1.0 / config.telemetry_rate_hz, 50.0)
        self._robot_info: RobotInfo | None = None   # the vehicle's structure (set_robot_info)
        self._info_next = 0                         # the DUALARM_ROBOT_INFO item streamed next
        self._param_queue: deque[str] = deque()
        self._param_bucket = statustext.TokenBucket(config.param_rate_hz, max(1.0, config.param_rate_hz / 50), now)
        self._peer_sysid: dict[object, int] = {}
        self._owner_synced: tuple[int | None, int] = (None, -1)
        self._budgets = RxBudgets(
            BudgetSpec(config.rx_owner_frames_s, config.rx_owner_frames_s / 4, config.rx_owner_cpu_share,
                       config.rx_burst_cpu_s * 2),
            BudgetSpec(config.rx_peer_frames_s, config.rx_peer_burst_frames, config.rx_peer_cpu_share,
                       config.rx_burst_cpu_s),
            config.rx_others_cpu_share, config.rx_burst_cpu_s, now)
        self._blocked_until: dict[object, float] = {}
        self._tx = d.MAVLink(None, config.system_id, config.component_id)
        if self.keyring is not None:
            enable_outgoing(self._tx, self.keyring.first(), config.signing_link_id, self.verifier.local_timestamp)
        self.transport: Transport = open_transport(config.url, config.max_peers, config.peer_timeout_s)
        self._tx_budget: statustext.TokenBucket | None = None
        self._setup_tx_budget(now)
        self._gen: _Generation | None = None
        self._run_lock = threading.Lock()

    def _timestamp_path(self) -> Path | None:
        if self.config.signing_timestamp_file:
            return Path(self.config.signing_timestamp_file)
        if self.params.path is not None:
            return Path(self.params.path).with_name("signing_timestamp.json")
        return None

    def _setup_tx_budget(self, now: float) -> None:
        cap = self.transport.capacity_bytes_s
        if cap:
            rate = cap * self.config.serial_telemetry_share
            self._tx_budget = statustext.TokenBucket(rate, rate / self.config.telemetry_rate_hz * 2, now)

    # ------------------------------------------------------------------ public API (any thread)
    @property
    def local_address(self) -> tuple[str, int] | str:
        return self.transport.local_address

    def start(self) -> None:
        with self._run_lock:
            if self._gen is not None and self._gen.thread.is_alive():
                return
            wake_r, wake_w = os.pipe()
            os.set_blocking(wake_r, False)
            os.set_blocking(wake_w, False)
            stop = threading.Event()
            self._progress_s = time.monotonic()
            thread = threading.Thread(target=self._run_guarded, args=(stop, wake_r), name="mavlink-io", daemon=True)
            self._gen = _Generation(thread, stop, wake_r, wake_w)
            thread.start()

    def _stop_thread(self, join_s: float = 2.0) -> None:
        gen, self._gen = self._gen, None
        if gen is None:
            return
        gen.stop.set()
        try:
            os.write(gen.wake_w, b"x")
        except OSError:
            pass
        if gen.thread.is_alive() and gen.thread is not threading.current_thread():
            gen.thread.join(timeout=join_s)
        for fd in (gen.wake_r, gen.wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def stop(self) -> None:
        with self._run_lock:
            self._stop_thread()
            self._save_signing_state()
            self.transport.close()

    def alive(self) -> bool:
        """The I/O thread runs and went round its loop within ``stall_s``."""
        gen = self._gen
        return (gen is not None and gen.thread.is_alive() and not gen.stop.is_set()
                and time.monotonic() - self._progress_s < self.config.stall_s)

    def restart(self) -> None:
        """Stop the I/O thread (abandoning it after 0.1 s if it does not stop: it is a daemon and its stop flag
        is set; the control loop calling this is not held up), close and reopen the transport on the same
        address, start a new thread. Parameters, keys, counters, the signing state and control authority are
        kept."""
        with self._run_lock:
            self._stop_thread(join_s=0.1)
            address = self.transport.local_address
            try:
                self.transport.close()
            except OSError:
                pass
            url = self.config.url
            if isinstance(self.transport, UdpTransport) and self.transport.listen:
                url = f"udpin:{address[0]}:{address[1]}"
            self.transport = open_transport(url, self.config.max_peers, self.config.peer_timeout_s)
            self._parsers.clear()
            self._blocked_until.clear()
            self._owner_synced = (None, -1)
            self.counters.restarts += 1
        self.start()
        log.warning("MAVLink I/O thread restarted (%d restarts)", self.counters.restarts)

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
        ``text`` goes out as STATUSTEXT (INFO when accepted / in progress / cancelled, WARNING otherwise).

        A ``cancel`` command has no ACK of its own (COMMAND_CANCEL protocol): ``ack(cancel, CANCELLED)``
        answers the cancelled command with MAV_RESULT_CANCELLED (see :meth:`ack_cancelled`); any other result
        sends only the text, and the running command goes on. An e-stop from a gamepad button
        (``command_id`` 0) has no ACK either: only the text."""
        if command.kind == "cancel":
            if int(result) == CANCELLED and command.cancels is not None:
                self.ack(command.cancels, CANCELLED, text=text)
            elif text:
                self._text(WARNING, text)
                self._wake()
            return
        with self._lock:
            if command.command_id:
                self._outbox.append(("ack", command, int(result), progress))
            if text:
                severity = INFO if result in (ACCEPTED, IN_PROGRESS, CANCELLED) else WARNING
                self._texts.put(severity, text)
        self._wake()

    def ack_cancelled(self, cancel: commands.Command, text: str | None = None) -> None:
        """The service cancelled what ``cancel`` asked for: COMMAND_ACK(original command, CANCELLED)."""
        self.ack(cancel, CANCELLED, text=text)

    def statustext(self, severity: int, text: str) -> None:
        self._text(int(severity), text)
        self._wake()

    def _text(self, severity: int, text: str) -> None:
        with self._lock:
            self._texts.put(severity, text)

    def _refusal(self, key: str, text: str, severity: int = WARNING) -> None:
        """A refusal: sent once per ``statustext_repeat_window_s`` per key, repeats summarised."""
        out = self._repeats.offer(key, text, time.monotonic())
        if out is None:
            self.counters.statustext_summarised += 1
        else:
            self._text(severity, out)

    def set_robot_info(self, info: RobotInfo) -> None:
        """The vehicle's arms, joints and presets: streamed as DUALARM_ROBOT_INFO, one item per telemetry
        period in turn, every item at once on MAV_CMD_REQUEST_MESSAGE."""
        with self._lock:
            self._robot_info = info

    def send_telemetry(self, snapshot: TelemetrySnapshot) -> None:
        """Store the latest snapshot; the I/O thread streams it. Never blocks."""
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
        gen = self._gen
        if gen is None:
            return
        try:
            os.write(gen.wake_w, b"x")
        except OSError:
            pass

    def _run_guarded(self, stop: threading.Event, wake_r: int) -> None:
        try:
            self._run(stop, wake_r)
        except Exception:          # outside any packet (a bug in the loop itself): alive() turns false
            log.exception("MAVLink I/O thread failed; the service restarts it (MavlinkEndpoint.restart)")

    def _run(self, stop: threading.Event, wake_r: int) -> None:
        cfg = self.config
        now = time.monotonic()
        next_hb, next_window, next_maintain = now, now + 2.0, now + MAINTAIN_S
        next_save = now + cfg.signing_save_interval_s
        while not stop.is_set():
            now = time.monotonic()
            self._progress_s = now
            self._sync_owner()
            rfds: dict[int, object] = {}
            wake_at = now + cfg.select_timeout_s
            for fd, peer in self.transport.read_fds():
                until = self._blocked_until.get(peer, 0.0)
                if until > now:
                    wake_at = min(wake_at, until)
                else:
                    rfds[fd] = peer
            wake_at = min(wake_at, next_hb, self.streams.next_due_s())
            if self._param_queue:
                wake_at = min(wake_at, now + 1.0 / cfg.param_rate_hz)
            timeout = max(0.0, wake_at - now)
            wfds = self.transport.write_fds()
            try:
                ready, writable, _ = select.select(list(rfds) + [wake_r], wfds, [], timeout)
            except (OSError, ValueError):
                if stop.is_set():
                    break
                time.sleep(0.001)         # a transport fd closed under us (hang-up): reopen happens below
                self.transport.maintain(time.monotonic())
                continue
            if wake_r in ready:
                try:
                    os.read(wake_r, 4096)
                except OSError:
                    pass
            for fd in writable:
                self.transport.on_writable(fd)
            served = [fd for fd in ready if fd in rfds]
            served.sort(key=lambda fd: (0 if self._budgets.is_owner(rfds[fd]) else 1 if rfds[fd] != SHARED else 2))
            for fd in served:
                self._serve(fd, rfds[fd])
            now = time.monotonic()
            self._flush_outbox()
            if now >= next_hb:
                next_hb = now + 1.0 / cfg.heartbeat_rate_hz
                self._send_heartbeat()
                self._check_link_loss(now)
            self._send_streams(now)
            self._send_params(now)
            if now >= next_window:
                next_window = now + 2.0
                rx, lost, _ = self._window
                self._window = [0, 0, int(10000 * lost / (rx + lost)) if rx + lost else 0]
            self._flush_texts(now)
            if now >= next_maintain:
                next_maintain = now + MAINTAIN_S
                self.transport.maintain(now)
                if self.transport.capacity_bytes_s and self._tx_budget is None:
                    self._setup_tx_budget(now)
            if now >= next_save:
                next_save = now + cfg.signing_save_interval_s
                self._save_signing_state()

    def _save_signing_state(self) -> None:
        if self.verifier is None:
            return
        ts = max(self.verifier.local_timestamp, int(self._tx.signing.timestamp))
        self._ts_store.save(ts, dict(self.verifier.stream_timestamps))
        if self._ts_store.last_error:
            self.counters.signing_save_errors += 1
            self._ts_store.last_error = ""

    def _sync_owner(self) -> None:
        """Protect the owner's addresses from eviction and give them the owner's budget."""
        owner = self._owner
        state = (owner, len(self._peer_sysid))
        if state == self._owner_synced:
            return
        self._owner_synced = state
        addrs = {p for p, s in self._peer_sysid.items() if owner is not None and s == owner}
        self.transport.protect(addrs)
        self._budgets.set_owner(addrs)

    def _serve(self, fd: int, peer: object) -> None:
        """Read and parse datagrams from one source within its budget (the shared socket: each source's
        own budget and the pool of all non-owners)."""
        for _ in range(DATAGRAMS_PER_TURN):
            now = time.monotonic()
            if peer != SHARED:
                budget = self._budgets.of(peer, now)
                if not budget.allows(now):
                    self._over_budget(fd, peer, budget, now)
                    return
            elif self._budgets.pool.refill(now) <= 0.0:
                self._over_budget(fd, peer, None, now)
                return
            got = self.transport.recv_fd(fd)
            if got is None:
                return
            data, src = got
            if peer == SHARED:
                budget = self._budgets.of(src, now)
                if not budget.allows(now):
                    self.counters.rx_over_budget += 1
                    continue
            self._on_bytes(data, src, now, budget)

    def _over_budget(self, fd: int, peer: object, budget: SourceBudget | None, now: float) -> None:
        """Leave a peer's own socket unread until its budget refills (the kernel drops the rest of its queue,
        costing us nothing); the shared socket of unknown sources is drained a little, so that a newcomer's
        first frame is not stuck behind a flood."""
        if peer == SHARED:
            for _ in range(DROP_PER_TURN):
                if self.transport.recv_fd(fd) is None:
                    break
                self.counters.rx_over_budget += 1
        else:
            self.counters.rx_over_budget += 1
        wait = budget.seconds_until_allowed() if budget is not None else self._budgets.pool.seconds_until(1e-9)
        self._blocked_until[peer] = now + min(max(wait, 0.001), 0.1)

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

    def _on_bytes(self, data: bytes, peer: object, now: float, budget: SourceBudget | None = None) -> None:
        self.counters.datagrams += 1
        mav = self._parser(peer)
        chunk: bytes = data
        clock = time.perf_counter
        while True:
            if budget is not None and not budget.allows(now):
                self.counters.rx_frames_over_budget += 1
                mav.buf, mav.buf_index = bytearray(), 0
                break
            t0 = clock()
            if self.verifier is not None:
                self.verifier.last_result = None
            try:
                msg = mav.parse_char(chunk)
            except Exception:            # the parser must never take the thread down
                self.counters.malformed += 1
                mav.buf, mav.buf_index = bytearray(), 0
                msg = None
            chunk = b""
            if msg is not None:
                self._classify(msg, now, peer)
            if budget is not None:
                budget.charge(1 if msg is not None else 0, clock() - t0)
            if msg is None:
                break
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

    def _classify(self, msg: object, now: float, peer: object = None) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            sig = self._signing_result(False)
            if reason.startswith("Invalid signature"):
                name = SIGNATURE_FAILURES.get(sig, "bad_signature")
                setattr(self.counters, name, getattr(self.counters, name) + 1)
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
        self._current_peer = peer
        if peer is not None:
            self._admit(peer, src, now)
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
        if handler is None:
            return
        try:
            handler(self, msg, now)
        except Exception as e:          # contain it: count, log with the bytes, answer, drop
            self._handler_failed(msg, e)

    def _admit(self, peer: object, sysid: int, now: float) -> None:
        """A valid frame (signature checked when signing is on): ``peer`` is a ground station."""
        known = self._peer_sysid.get(peer)
        if self.transport.admit(peer, now):
            if known is None:
                self.counters.peers_admitted += 1
                if len(self._peer_sysid) >= 4 * PARSERS_MAX:
                    live = set(self.transport.peers())
                    for p in [p for p in self._peer_sysid if p not in live]:
                        del self._peer_sysid[p]
            self._peer_sysid[peer] = sysid
        else:
            self.counters.peers_refused += 1

    def _handler_failed(self, msg: object, error: Exception) -> None:
        self.counters.handler_errors += 1
        try:
            raw = bytes(msg.get_msgbuf()).hex()
        except Exception:
            raw = "?"
        log.warning("dropped %s from sysid %s: its handler raised %s: %s; bytes %s", msg.get_type(),
                    msg.get_srcSystem(), type(error).__name__, error, raw)
        try:
            self._answer_failure(msg, error)
        except Exception as e2:
            log.warning("could not answer the failed %s: %s: %s", msg.get_type(), type(e2).__name__, e2)

    def _answer_failure(self, msg: object, error: Exception) -> None:
        mtype = msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._send_ack(int(msg.command), FAILED, src, comp)
        elif mtype in ("PARAM_SET", "PARAM_REQUEST_READ"):
            name = param_protocol.decode_param_id(msg.param_id)
            self._param_error(msg, name, self.dialect.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            if mtype == "PARAM_SET" and name in self.params.names():
                self._send(param_protocol.param_value_message(self.dialect, self.params, name))
        self._refusal(f"internal:{mtype}", f"{mtype} dropped: internal error {type(error).__name__}", ERROR)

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

    def _late(self, src: int, comp: int, seq: int, now: float) -> bool:
        """MANUAL_CONTROL not newer than the last one of (peer, src, comp): late or a copy (sequence numbers wrap
        at 256; a station silent for ``late_input_reset_s`` may have restarted its sequence)."""
        key = (self._current_peer, src, comp)
        last = self._input_seq.get(key)
        if last is not None and now - last[1] < self.config.late_input_reset_s:
            ahead = (seq - last[0]) % 256
            if ahead == 0 or ahead >= 128:
                return True
        if last is None and len(self._input_seq) >= 4 * PARSERS_MAX:
            self._input_seq.pop(next(iter(self._input_seq)))
        self._input_seq[key] = (seq, now)
        return False

    def _on_manual_control(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target):
            return
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        try:
            axes = decode_manual_control(msg)
        except ManualControlRejected:
            self.counters.axis_out_of_range += 1
            return
        if self._late(src, comp, msg.get_seq(), now):
            self.counters.late_input += 1
            return
        functions = self._functions
        held = button_map.functions_of_bits(axes.bits, functions)
        prev = button_map.functions_of_bits(self._prev_bits.get(src, 0), functions)
        self._prev_bits[src] = axes.bits
        if not self._owner_allows(src):
            self.counters.input_not_owner += 1
            if "estop" in held - prev and self.config.estop_from_any_gcs:
                self.counters.estop_from_non_owner += 1
                self._queue_command(commands.button_estop(src, comp, now), None)
            return
        with self._lock:
            self.counters.valid_inputs += 1
            self._pressed |= held - prev
            self._latest = OperatorInput(stamp_s=now, source_sysid=src, x=axes.x, y=axes.y, z=axes.z,
                                         r=axes.r, held=held, pressed=frozenset(),
                                         invalid_axes=axes.invalid_axes, seq=self.counters.valid_inputs)
            self._extension = axes.extension

    def _queue_command(self, command: commands.Command, key: tuple | None) -> bool:
        with self._lock:
            if len(self._commands) >= self.config.command_queue_max:
                self.counters.command_queue_full += 1
                return False
            self._commands.append(command)
        if key is not None:
            self._pending[key] = _Pending(command)
        return True

    def _on_command(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        self.counters.commands_received += 1
        cmd_id = int(msg.command)
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if cmd_id in commands.ENDPOINT_COMMANDS:
            self._endpoint_command(msg, cmd_id, now)
            return
        if cmd_id not in commands.SERVICE_COMMANDS:
            self.counters.command_unsupported += 1
            self._send_ack(cmd_id, UNSUPPORTED, src, comp)
            return
        key = commands.retry_key(src, comp, cmd_id, commands.command_params(msg))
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
            with self._lock:
                info = self._robot_info
            command = (commands.parse_command(msg, now) if info is None else
                       commands.parse_command(msg, now, info.joints, len(info.arms)))
        except commands.CommandRejected as e:
            self.counters.command_bad_params += 1
            self._send_ack(cmd_id, DENIED, src, comp)
            self._refusal(f"params:{src}:{cmd_id}", str(e))
            return
        estop_exempt = command.kind == "estop" and self.config.estop_from_any_gcs
        if not estop_exempt and not self._owner_allows(src):
            self.counters.command_denied_authority += 1
            self._send_ack(cmd_id, TEMPORARILY_REJECTED, src, comp)
            self._refusal(f"authority:{src}", f"GCS {src} refused: robot is controlled by GCS {self._owner}")
            return
        if not self._queue_command(command, key):
            self._send_ack(cmd_id, TEMPORARILY_REJECTED, src, comp)

    def _on_command_cancel(self, msg: object, now: float) -> None:
        """COMMAND_CANCEL: a ``cancel`` command for the running command of that id (the sender's own first)."""
        if not self._for_us(msg.target_system, msg.target_component):
            return
        cmd_id, src, comp = int(msg.command), msg.get_srcSystem(), msg.get_srcComponent()
        running = [p.command for p in self._pending.values()
                   if p.command.command_id == cmd_id and cmd_id in commands.CANCELLABLE_COMMANDS]
        running.sort(key=lambda c: (c.source_sysid != src, c.source_compid != comp))
        if not running:
            self.counters.cancel_ignored += 1
            return
        target = running[0]
        if target.token in self._cancels_delivered:     # a retry of the cancel: the service has it already
            return
        if self._queue_command(commands.cancel_command(target, src, comp, now), None):
            self._cancels_delivered.add(target.token)

    def _required_message_id(self, value: float) -> int:
        return commands.required_int("request message: param1 (message id)", float(value), range(1 << 24))

    def _endpoint_command(self, msg: object, cmd_id: int, now: float) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        d = self.dialect
        try:
            if cmd_id == commands.CMD_SET_MESSAGE_INTERVAL:
                self.streams.set_interval(float(msg.param1), float(msg.param2), now)
                self._send_ack(cmd_id, ACCEPTED, src, comp)
                return
            if cmd_id == commands.CMD_GET_MESSAGE_INTERVAL:
                interval = self.streams.interval_us(float(msg.param1))
                self._send_ack(cmd_id, ACCEPTED, src, comp)
                self._send(d.MAVLink_message_interval_message(int(msg.param1), interval))
                return
            if cmd_id == commands.CMD_REQUEST_MESSAGE:
                wanted = self._required_message_id(msg.param1)
            elif cmd_id == commands.CMD_REQUEST_PROTOCOL_VERSION:
                wanted = d.MAVLINK_MSG_ID_PROTOCOL_VERSION
            else:
                wanted = d.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        except (commands.CommandRejected, StreamIntervalError) as e:
            self.counters.command_bad_params += 1
            self._send_ack(cmd_id, DENIED, src, comp)
            self._refusal(f"params:{src}:{cmd_id}", str(e))
            return
        reply = self._message_on_request(wanted)
        if not reply:
            self.counters.command_unsupported += 1
            self._send_ack(cmd_id, UNSUPPORTED, src, comp)
            return
        self._send_ack(cmd_id, ACCEPTED, src, comp)
        for m in reply:
            self._send(m)

    def _message_on_request(self, wanted: int) -> list[object]:
        d = self.dialect
        if wanted == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (d.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                    | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
            return [d.MAVLink_autopilot_version_message(caps, 0x00010000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                        0, 0, 0)]
        if wanted == d.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return [d.MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)]
        if wanted == d.MAVLINK_MSG_ID_HEARTBEAT:
            return [self._heartbeat_message()]
        if wanted == d.MAVLINK_MSG_ID_DUALARM_ROBOT_INFO:
            with self._lock:
                info = self._robot_info
            return [robot_info_message(d, item) for item in info.items()] if info is not None else []
        if wanted in self._stream_ids:
            return [m for m in self._telemetry_messages() if m.id == wanted]
        return []

    def _param_error(self, msg: object, name: str, error: int) -> None:
        d = self.dialect
        index = self.params.index(name) if name in self.params.names() else -1
        self._send(d.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                 name.encode("ascii", "replace")[:16], index, error))

    def _on_param_request_list(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        self._param_queue = deque(self.params.names())     # a new request restarts the burst

    def _send_params(self, now: float) -> None:
        while self._param_queue and self._param_bucket.take(now):
            name = self._param_queue.popleft()
            if name in self.params.names():
                self._send(param_protocol.param_value_message(self.dialect, self.params, name))

    def _on_param_request_read(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        index = int(msg.param_index)
        name = param_protocol.decode_param_id(msg.param_id)
        try:
            if index >= 0:
                name = self.params.name_at(index)
            self._send(param_protocol.param_value_message(self.dialect, self.params, name))
        except KeyError:
            self.counters.param_refused += 1
            self._param_error(msg, name, self.dialect.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self._refusal(f"param_read:{msg.get_srcSystem()}", f"no parameter {name!r}")

    def _on_param_set(self, msg: object, now: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        d = self.dialect
        name = param_protocol.decode_param_id(msg.param_id)
        src = msg.get_srcSystem()
        if name not in self.params.names():
            self.counters.param_refused += 1
            self._param_error(msg, name, d.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self._refusal(f"param:{src}", f"PARAM_SET refused: no parameter {name!r}")
            return
        if not self._owner_allows(src):
            self.counters.param_denied_authority += 1
            self._param_error(msg, name, d.MAV_PARAM_ERROR_PERMISSION_DENIED)
            self._refusal(f"authority:{src}", f"PARAM_SET {name} refused: robot is controlled by GCS {self._owner}")
        elif not param_protocol.type_acceptable(self.params, name, int(msg.param_type)):
            self.counters.param_refused += 1
            self._param_error(msg, name, d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            self._refusal(f"param:{src}", f"PARAM_SET {name} refused: wrong type {int(msg.param_type)}")
        else:
            value = param_protocol.decode_set_value(self.params, name, int(msg.param_type), float(msg.param_value))
            result = self.params.set(name, value)
            if not result.accepted:
                self.counters.param_refused += 1
                self._param_error(msg, name, d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
                self._refusal(f"param:{src}", f"PARAM_SET refused: {result.reason}")
            elif name.startswith("BTN"):
                self._functions = button_map.functions_from_store(self.params)
        self._send(param_protocol.param_value_message(d, self.params, name))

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
        "COMMAND_CANCEL": _on_command_cancel,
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
    HANDLED_MESSAGES = tuple(_HANDLERS)

    # --- sending ---
    def _send(self, msg: object, budget: statustext.TokenBucket | None = None) -> bool:
        """Pack and send to every peer (signed with each peer's station key when keys are per station).
        With ``budget`` (bytes), the message is left out when the budget cannot pay for it."""
        if self.verifier is not None:
            self._tx.signing.timestamp = max(self._tx.signing.timestamp, self.verifier.local_timestamp)
        keyring = self.keyring
        groups: dict[bytes | None, list[object]] = {}
        if keyring is not None and keyring.per_station:
            for peer in self.transport.peers():
                key = keyring.key_for(self._peer_sysid.get(peer, -1))
                if key is not None:
                    groups.setdefault(key, []).append(peer)
            if not groups:
                return False
        else:
            groups[None] = []
        first: bytes | None = None
        for key, peers in groups.items():
            if key is not None:
                self._tx.signing.secret_key = key
            try:
                buf = bytes(msg.pack(self._tx))
            except Exception:
                self.counters.malformed += 1
                return False
            if first is None:
                if budget is not None and not budget.take(time.monotonic(), len(buf)):
                    self.counters.telemetry_skipped += 1
                    return False
                first = buf
            if key is None:
                self.transport.send(buf)
            else:
                for peer in peers:
                    self.transport.send_to(buf, peer)
        self._tx.seq = (self._tx.seq + 1) % 256
        self.counters.packets_out += 1
        self._hook("out", msg, first or b"", "signed" if self.keyring is not None else "off")
        return True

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
                self._cancels_delivered.discard(command.token)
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

    def _telemetry_messages(self) -> list[object]:
        with self._lock:
            snap = self._snapshot
        errors = sum(getattr(self.counters, f) for f in (
            "bad_prefix", "bad_crc", "bad_length", "truncated", "malformed", "unsigned", "bad_signature",
            "replayed", "stale_stream", "future_timestamp", "axis_out_of_range", "handler_errors"))
        t_ms = int((time.monotonic() - self._boot_s) * 1000)
        msgs = encode_snapshot(self.dialect, snap or TelemetrySnapshot(), t_ms, self._window[2], errors)
        if snap is None:             # before the service reports: SYS_STATUS alone (what it knows is the link)
            msgs = [m for m in msgs if m.get_type() == "SYS_STATUS"]
        with self._lock:
            info = self._robot_info
        if info is not None:         # one item of the robot's structure, the next one each time
            items = info.items()
            msgs.append(robot_info_message(self.dialect, items[self._info_next % len(items)]))
        return msgs

    def _send_streams(self, now: float) -> None:
        if self.streams.next_due_s() > now:
            return
        due = self.streams.due(now)
        if not due:
            return
        msgs = [m for m in self._telemetry_messages() if m.id in due]
        if any(m.get_type() == "DUALARM_ROBOT_INFO" for m in msgs):
            self._info_next += 1
        msgs.sort(key=lambda m: STREAM_PRIORITY.index(m.get_type()))
        for m in msgs:
            self._send(m, self._tx_budget)

    def _flush_texts(self, now: float) -> None:
        for summary in self._repeats.flush(now):
            self._text(WARNING, summary)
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
            if not len(self._texts):
                return
            due = self._texts.due(now)
        for severity, raw, text_id, seq in due:
            self._send(self.dialect.MAVLink_statustext_message(severity, raw, text_id, seq))
