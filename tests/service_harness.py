"""Integration harness: the real onboard service (pybullet drive emulators on python-can's virtual bus, the
MAVLink endpoint on UDP loopback, a real MCAP file) driven by a plain pymavlink operator client.

Both run in the test process: the service loop in a thread (as ``onboard run --sim`` runs it in the main
thread), the operator as a pymavlink UDP socket with its own sender thread (HEARTBEAT 1 Hz, MANUAL_CONTROL
50 Hz of whatever sticks and buttons the test holds).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from onboard.link.button_map import bit_of  # noqa: E402
from onboard.link.dialect_loader import load_dialect  # noqa: E402
from onboard.service.app import OnboardService  # noqa: E402
from onboard.service.config import load_config  # noqa: E402

_GEOMETRY = None


def geometry_model():
    """A RobotModel of the test's own for geometry queries from the test thread: the service's model keeps
    per-query scratch data (FK results) that its loop thread is using, so querying it from another thread could
    hand either thread the other's configuration."""
    global _GEOMETRY
    if _GEOMETRY is None:
        from onboard.model.robot_model import RobotModel

        _GEOMETRY = RobotModel()
    return _GEOMETRY


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Operator:
    """A ground station made of pymavlink: heartbeat, MANUAL_CONTROL, COMMAND_LONG, and what came back."""

    def __init__(self, port: int, sysid: int = 255, rate_hz: float = 50.0) -> None:
        self.dialect = load_dialect()
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                               source_component=190, dialect=None)
        self.conn.mav = self.dialect.MAVLink(self.conn, srcSystem=sysid, srcComponent=190)
        self.conn.mav.robust_parsing = True
        self.sysid = sysid
        self.sticks = {"x": 0.0, "y": 0.0, "z": 0.0, "r": 0.0}
        self.held: set[str] = set()
        self.sending = True          # MANUAL_CONTROL
        self.heartbeats = True
        self.rate_hz = rate_hz
        self.received: list[tuple[float, object]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._send_loop, daemon=True),
                         threading.Thread(target=self._recv_loop, daemon=True)]
        for t in self._threads:
            t.start()

    def connect(self, timeout_s: float = 5.0) -> Operator:
        """Wait until the robot's HEARTBEAT arrives (so ours has reached it too)."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.messages("HEARTBEAT"):
                time.sleep(0.05)
                return self
            time.sleep(0.02)
        raise TimeoutError("no HEARTBEAT from the robot")

    # -------------------------------------------------------------- operator actions
    def hold(self, *buttons: str) -> None:
        self.held |= set(buttons)

    def release(self, *buttons: str) -> None:
        self.held -= set(buttons)

    def press(self, button: str, s: float = 0.15) -> None:
        self.hold(button)
        time.sleep(s)
        self.release(button)

    def stick(self, **axes: float) -> None:
        self.sticks.update(axes)

    def neutral(self) -> None:
        self.stick(x=0.0, y=0.0, z=0.0, r=0.0)

    def command(self, command: int, *params: float, timeout_s: float = 5.0,
                until: Callable[[object], bool] | None = None) -> list[object]:
        """COMMAND_LONG (retried each 0.5 s until any ack); returns the acks received, waiting until
        ``until(ack)`` is true for one (default: the first final ack)."""
        p = list(params) + [0.0] * (7 - len(params))
        t_end = time.monotonic() + timeout_s
        start = len(self.received)
        next_send = 0.0
        final = until or (lambda a: a.result != 5)  # not IN_PROGRESS
        while time.monotonic() < t_end:
            acks = [m for _, m in self.received[start:] if m.get_type() == "COMMAND_ACK" and m.command == command]
            if any(final(a) for a in acks):
                return acks
            if not acks and time.monotonic() >= next_send:
                self.conn.mav.command_long_send(1, 1, command, 0, *p)
                next_send = time.monotonic() + 0.5
            time.sleep(0.01)
        got = [(m.result, m.progress) for _, m in self.received[start:] if m.get_type() == "COMMAND_ACK"]
        raise TimeoutError(f"no final COMMAND_ACK for command {command} within {timeout_s} s: {got}")

    def arm(self) -> int:
        result = self.command(400, 1.0)[-1].result
        if result != 0:  # say why (shown by pytest when the test fails)
            time.sleep(0.3)
            print(f"arm refused ({result}); robot said: {self.statustexts()[-5:]}")
        return result

    def disarm(self) -> int:
        return self.command(400, 0.0)[-1].result

    def statustexts(self) -> list[str]:
        return [m.text for _, m in self.received if m.get_type() == "STATUSTEXT"]

    def whole_statustexts(self, since: int = 0) -> list[str]:
        """The STATUSTEXTs received from ``received[since]`` on, each one whole: a text longer than one message's
        50 characters comes in chunks sharing an ``id`` (MAVLink 2), joined here in ``chunk_seq`` order."""
        order: list[str | int] = []   # a whole text, or the id of a chunked one (where its first chunk came)
        parts: dict[int, dict[int, str]] = {}
        for _, m in self.received[since:]:
            if m.get_type() != "STATUSTEXT":
                continue
            if not getattr(m, "id", 0):
                order.append(m.text)
                continue
            if m.id not in parts:
                parts[m.id] = {}
                order.append(int(m.id))
            parts[m.id][int(m.chunk_seq)] = m.text
        return [t if isinstance(t, str) else "".join(parts[t][k] for k in sorted(parts[t])) for t in order]

    def messages(self, mtype: str) -> list[object]:
        return [m for _, m in self.received if m.get_type() == mtype]

    # -------------------------------------------------------------- threads
    def _bits(self) -> int:
        bits = 0
        for b in self.held:
            bits |= 1 << bit_of(b)
        return bits

    def _send_loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if self.heartbeats and now >= next_hb:
                    self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                                 0, 0, 0)
                    next_hb = now + 1.0
                if self.sending:
                    bits = self._bits()
                    s = self.sticks
                    self.conn.mav.manual_control_send(1, int(s["x"] * 1000), int(s["y"] * 1000),
                                                      int(s["z"] * 1000), int(s["r"] * 1000),
                                                      bits & 0xFFFF, bits >> 16 & 0xFFFF)
            except OSError:
                pass
            time.sleep(period)

    def _recv_loop(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                continue
            if m is not None and m.get_type() != "BAD_DATA":
                with self._lock:
                    self.received.append((time.monotonic(), m))

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.conn.close()


MAX_PACE = 6.0   # ServiceRun.wait_for: a loop this many times slower than real time is given up on


class ServiceRun:
    """The service on its own thread for the duration of a test."""

    def __init__(self, tmp_path: Path, overrides: dict | None = None, signing_key: bytes | None = None,
                 config: Path | None = None) -> None:
        """``config``: a configuration file (another robot's), under ``overrides``."""
        self.port = free_udp_port()
        self.log_path = tmp_path / "run.mcap"
        # the twin shares a VM whose hypervisor steals the CPU in bursts: tolerant CAN timeouts (LoopConfig)
        tolerant = {"loop": {"sim_tolerant_timeouts": True}}
        self.cfg = load_config(config, overrides=tolerant if overrides is None else {
            **overrides, "loop": {**tolerant["loop"], **overrides.get("loop", {})}})
        self.svc = OnboardService(self.cfg, sim=True, mavlink_url=f"udpin:127.0.0.1:{self.port}",
                                  log_path=self.log_path, signing_key=signing_key,
                                  param_file=tmp_path / "params.json")
        try:
            self.startup_s = self.svc.start()
        except BaseException:
            self.svc.shutdown()   # a failed start must not leave its twin and link threads in the test process
            raise
        self.thread = threading.Thread(target=self._run, daemon=True, name="service-loop")
        self.error: BaseException | None = None
        self.exit_code: int | None = None
        self.thread.start()

    def _run(self) -> None:
        try:
            self.exit_code = self.svc.run()
        except BaseException as e:  # noqa: BLE001 - reported by stop()
            self.error = e

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Until ``predicate()``; the timeout is the service's own time: ``timeout_s`` of wall clock *and*
        ``timeout_s`` worth of loop ticks (the supervisor and teleop step by the nominal period, so on a host
        that runs the loop k times slower the arms take k times longer; measured 3-4x on this 2-core VM), at most
        ``MAX_PACE`` times ``timeout_s`` of wall clock."""
        t0 = time.monotonic()
        ticks0 = self.svc.stats.ticks
        need_ticks = timeout_s / self.svc.dt_s
        while True:
            if predicate():
                return
            if not self.thread.is_alive():
                raise AssertionError(f"service stopped while waiting for {what}: {self.error!r}")
            waited = time.monotonic() - t0
            if (waited >= timeout_s and self.svc.stats.ticks - ticks0 >= need_ticks) or waited >= MAX_PACE * timeout_s:
                break
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout_s} s of the service's time ({waited:.1f} s of wall clock, "
                             f"{self.svc.stats.ticks - ticks0} ticks) waiting for {what}; last codes {self.codes()}")

    def codes(self) -> list[str]:
        st = self.svc._last_status
        return list(st.codes) if st is not None else []

    def stop(self) -> int:
        self.svc.request_stop()
        self.thread.join(timeout=10.0)
        if self.error is not None:
            raise self.error
        assert not self.thread.is_alive(), "service loop did not stop"
        return self.exit_code if self.exit_code is not None else -1


def assert_arms_at_preset(run: ServiceRun, preset: str, tol_rad: float = 0.01) -> None:
    """Every arm joint of the twin (read on its pybullet joints) within ``tol_rad`` of ``preset``."""
    svc = run.svc
    q = svc.presets.full_configuration({a: preset for a in svc.model.arms})
    now = svc.sim_robot.joint_positions()
    for a in svc.model.description.arms:
        for j in a.joints:
            assert abs(now[j] - q[svc.model.q_index(j)]) < tol_rad, (j, now[j])


def first_word(frame: dict) -> int | None:
    """The first two bytes of a logged CAN frame, little endian: an RPDO1's controlword, a TPDO1's statusword."""
    data = bytes.fromhex(frame.get("data_hex", ""))
    return None if len(data) < 2 else int.from_bytes(data[:2], "little")


def param_set(op: Operator, name: str, value: float, ptype: int, attempts: int = 3) -> object | None:
    """PARAM_SET and the PARAM_VALUE that answers it (None if none came), resent after 3 s without an answer as
    the parameter protocol has a ground station do (https://mavlink.io/en/services/parameter.html: UDP may drop
    either message; a set is idempotent). The service is not excused: every attempt sends the same set."""
    for _ in range(attempts):
        start = len(op.received)
        op.conn.mav.param_set_send(1, 1, name.encode(), float(value), ptype)
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            for _, m in op.received[start:]:
                if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return m
            time.sleep(0.02)
    return None
