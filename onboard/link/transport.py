"""Byte transports under the MAVLink parser: UDP (listen or send-first) and serial, all non-blocking fds.

URLs as pymavlink writes them: ``udpin:HOST:PORT`` listens and replies to every peer heard from in the last
``peer_timeout_s`` (at most ``max_peers``, oldest evicted), ``udpout:HOST:PORT`` sends to one address and
accepts replies, ``serial:/dev/ttyUSB0:57600`` (or ``/dev/ttyX:BAUD``) opens a tty in raw mode. Port 0
binds a free port (tests); ``local_address`` tells which.
"""

from __future__ import annotations

import errno
import os
import socket
import termios
import time
import tty
from abc import ABC, abstractmethod

Peer = tuple[str, int] | str


class TransportError(OSError):
    """A transport cannot be opened; the message names the URL and what to check."""


class Transport(ABC):
    datagram = True            # each recv() is a whole datagram (parser buffer reset per datagram)

    @abstractmethod
    def fileno(self) -> int: ...

    @abstractmethod
    def recv(self) -> tuple[bytes, Peer] | None:
        """One datagram / chunk, or None when nothing is waiting (never blocks)."""

    @abstractmethod
    def send(self, data: bytes) -> int:
        """Send to every current peer; returns how many got it."""

    @abstractmethod
    def close(self) -> None: ...

    @property
    def local_address(self) -> tuple[str, int] | str:
        return ""


class UdpTransport(Transport):
    def __init__(self, host: str, port: int, listen: bool, max_peers: int = 8,
                 peer_timeout_s: float = 10.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.listen = listen
        self.max_peers = max_peers
        self.peer_timeout_s = peer_timeout_s
        self.peers: dict[tuple[str, int], float] = {}
        self.send_errors = 0
        try:
            if listen:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((host, port))
            else:
                self.sock.bind(("0.0.0.0", 0))
                self.fixed = (socket.gethostbyname(host), port)
        except OSError as e:
            self.sock.close()
            raise TransportError(f"cannot open UDP {host}:{port}: {e.strerror}; is the port in use?") from e

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def recv(self) -> tuple[bytes, Peer] | None:
        try:
            data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:            # e.g. ICMP port unreachable reported on Linux
            return None
        if self.listen:
            if addr not in self.peers and len(self.peers) >= self.max_peers:
                del self.peers[min(self.peers, key=self.peers.get)]
            self.peers[addr] = time.monotonic()
        return data, addr

    def send(self, data: bytes) -> int:
        if self.listen:
            now = time.monotonic()
            targets = [a for a, t in self.peers.items() if now - t <= self.peer_timeout_s]
        else:
            targets = [self.fixed]
        sent = 0
        for addr in targets:
            try:
                self.sock.sendto(data, addr)
                sent += 1
            except OSError:
                self.send_errors += 1
        return sent

    def close(self) -> None:
        self.sock.close()


class SerialTransport(Transport):
    datagram = False

    def __init__(self, device: str, baud: int = 57600) -> None:
        try:
            self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise TransportError(f"cannot open serial {device}: {e.strerror}; check the device") from e
        self.device = device
        self.send_errors = 0
        if os.isatty(self.fd):
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            speed = getattr(termios, f"B{baud}", None)
            if speed is not None:
                attrs[4] = attrs[5] = speed
                termios.tcsetattr(self.fd, termios.TCSANOW, attrs)

    def fileno(self) -> int:
        return self.fd

    @property
    def local_address(self) -> str:
        return self.device

    def recv(self) -> tuple[bytes, Peer] | None:
        try:
            data = os.read(self.fd, 4096)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR, errno.EIO):
                return None
            raise
        return (data, "serial") if data else None

    def send(self, data: bytes) -> int:
        try:
            os.write(self.fd, data)
            return 1
        except OSError:
            self.send_errors += 1
            return 0

    def close(self) -> None:
        os.close(self.fd)


def open_transport(url: str, max_peers: int = 8, peer_timeout_s: float = 10.0) -> Transport:
    scheme, _, rest = url.partition(":")
    if scheme in ("udpin", "udp", "udpout"):
        host, _, port = rest.rpartition(":")
        try:
            port_n = int(port)
        except ValueError:
            raise TransportError(f"{url!r}: expected {scheme}:HOST:PORT") from None
        return UdpTransport(host or "0.0.0.0", port_n, listen=scheme != "udpout", max_peers=max_peers,
                            peer_timeout_s=peer_timeout_s)
    if scheme == "serial" or url.startswith("/dev/"):
        spec = rest if scheme == "serial" else url
        device, _, baud = spec.rpartition(":")
        if not device or not baud.isdigit():
            device, baud = spec, "57600"
        return SerialTransport(device, int(baud))
    raise TransportError(f"{url!r}: use udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE:BAUD")
