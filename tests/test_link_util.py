"""Helpers shared by the link tests (no tests here): endpoint on a free loopback port, raw UDP client."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")

from onboard.link.config import LinkConfig  # noqa: E402
from onboard.link.dialect_loader import load_dialect  # noqa: E402
from onboard.link.endpoint import MavlinkEndpoint  # noqa: E402
from onboard.link.params import ParamStore  # noqa: E402


class WaitTimeout(AssertionError):
    """``wait_for`` gave up: the condition never held (a bare ``wait_for(...)`` call fails the test)."""


def wait_for(pred: Callable[[], object], timeout_s: float = 3.0, step_s: float = 0.005) -> object:
    """The first truthy value of ``pred()`` within ``timeout_s``; raises :class:`WaitTimeout` otherwise (it used
    to return the falsy value, so a bare call passed whatever happened)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(step_s)
    value = pred()
    if not value:
        raise WaitTimeout(f"timed out after {timeout_s} s waiting for {getattr(pred, '__name__', pred)}")
    return value


def make_endpoint(tmp_path=None, key: bytes | None = None, **cfg) -> MavlinkEndpoint:
    cfg.setdefault("url", "udpin:127.0.0.1:0")
    cfg.setdefault("telemetry_rate_hz", 20.0)
    store = ParamStore(tmp_path / "params.json" if tmp_path is not None else None)
    return MavlinkEndpoint(LinkConfig(**cfg), store, signing_key=key)


class RawGcs:
    """A minimal ground station: its own pymavlink MAVLink packer/parser on a plain UDP socket."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, key: bytes | None = None,
                 link_id: int = 0) -> None:
        self.d = load_dialect()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.addr = ("127.0.0.1", port)
        self.mav = self.d.MAVLink(None, sysid, compid)
        self.rx = self.d.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True
        if key is not None:
            from onboard.link.signing import enable_outgoing
            enable_outgoing(self.mav, key, link_id)
        self.received: list[object] = []
        self.backlog: list[object] = []

    def pack(self, msg: object) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: object) -> bytes:
        buf = self.pack(msg)
        self.sock.sendto(buf, self.addr)
        return buf

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def poll(self, duration_s: float = 0.05) -> list[object]:
        deadline = time.monotonic() + duration_s
        new = []
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            msgs = self.rx.parse_buffer(data) or []
            new.extend(m for m in msgs if m.get_type() != "BAD_DATA")
        self.received.extend(new)
        self.backlog.extend(new)
        return new

    def wait(self, mtype: str, timeout_s: float = 3.0,
             pred: Callable[[object], bool] | None = None) -> object:
        deadline = time.monotonic() + timeout_s
        while True:
            for i, m in enumerate(self.backlog):
                if m.get_type() == mtype and (pred is None or pred(m)):
                    del self.backlog[i]
                    return m
            if time.monotonic() > deadline:
                break
            self.poll(0.02)
        raise AssertionError(f"no {mtype} within {timeout_s} s")

    def heartbeat(self) -> bytes:
        return self.send(self.d.MAVLink_heartbeat_message(self.d.MAV_TYPE_GCS, self.d.MAV_AUTOPILOT_INVALID,
                                                          0, 0, 0, 3))

    def manual(self, x=0, y=0, z=0, r=0, buttons=0, buttons2=0, target=1) -> bytes:
        return self.send(self.d.MAVLink_manual_control_message(target, x, y, z, r, buttons, buttons2))

    def command(self, cmd: int, *params: float, confirmation: int = 0) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(self.d.MAVLink_command_long_message(1, 1, cmd, confirmation, *p))

    def close(self) -> None:
        self.sock.close()
