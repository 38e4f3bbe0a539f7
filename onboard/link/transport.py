"""Byte transports under the MAVLink parser: UDP (listen or send-first) and serial, all non-blocking fds.

URLs as pymavlink writes them: ``udpin:HOST:PORT`` listens, ``udpout:HOST:PORT`` sends to one address and
accepts replies, ``serial:/dev/ttyUSB0:57600`` (or ``/dev/ttyX:BAUD``) opens a tty in raw mode. Port 0
binds a free port (tests); ``local_address`` tells which.

UDP listen: who is a peer. A source address becomes a peer only when the endpoint :meth:`admit` s it, after
a valid frame from it (a valid signature when signing is on): a spoofed source with one garbage byte earns
nothing. Each peer gets its own socket, bound to the same local address and ``connect()`` ed to the peer;
the kernel delivers a connected socket's datagrams to it rather than to the shared one (a connected UDP
socket scores higher in the lookup), so a flood from one source fills that source's queue and no other. The
endpoint reads the owner's socket first, and each queue within its own budget. At most ``max_peers`` peers;
the oldest unprotected one makes room, a protected one (the owner's address) is never evicted. Replies go to
the peers heard from within ``peer_timeout_s``.

Serial: writes never block and never lose the tail of a frame (what the tty does not take waits in an
output buffer, flushed when the fd is writable; whole frames are dropped, counted, when that buffer is
full); a hang-up (EOF or EIO: the radio unplugged, the pty's other side closed) closes the device and
reopens it every ``reopen_s`` without spinning. ``capacity_bytes_s`` (baud / 10) lets the endpoint fit its
telemetry to the line.
"""

from __future__ import annotations

import errno
import os
import socket
import termios
import time
import tty
from abc import ABC, abstractmethod
from dataclasses import dataclass

Peer = tuple[str, int] | str
SHARED = "shared"          # read_fds() tag of the socket where unknown sources arrive


class TransportError(OSError):
    """A transport cannot be opened; the message names the URL and what to check."""


class Transport(ABC):
    datagram = True            # each recv() is a whole datagram (parser buffer reset per datagram)
    capacity_bytes_s: float | None = None     # line rate, None when not a constraint (UDP)

    @abstractmethod
    def read_fds(self) -> list[tuple[int, Peer]]:
        """(fd, peer) to select for reading; peer is :data:`SHARED` for the socket of unknown sources."""

    @abstractmethod
    def recv_fd(self, fd: int) -> tuple[bytes, Peer] | None:
        """One datagram / chunk from ``fd``, or None when nothing is waiting (never blocks)."""

    @abstractmethod
    def send(self, data: bytes) -> int:
        """Send to every current peer; returns how many got it."""

    def send_to(self, data: bytes, peer: Peer) -> bool:
        return self.send(data) > 0

    def peers(self) -> list[Peer]:
        """Peers replies go to now."""
        return []

    def admit(self, peer: Peer, now_s: float) -> bool:
        """``peer`` sent a valid frame: make it a peer (or refresh it). False if there is no room."""
        return True

    def protect(self, peers: set[Peer]) -> None:  # noqa: B027 - optional: transports without peers ignore it
        """These peers are never evicted (the owner's addresses)."""

    def write_fds(self) -> list[int]:
        return []

    def on_writable(self, fd: int) -> None:  # noqa: B027 - optional: only buffered transports write later
        """``fd`` from :meth:`write_fds` can take more bytes."""

    def maintain(self, now_s: float) -> None:  # noqa: B027 - optional
        """Periodic housekeeping (expire peers, reopen a hung-up device)."""

    @abstractmethod
    def close(self) -> None: ...

    # compatibility: the first readable source
    def fileno(self) -> int:
        fds = self.read_fds()
        return fds[0][0] if fds else -1

    def recv(self) -> tuple[bytes, Peer] | None:
        for fd, _ in self.read_fds():
            got = self.recv_fd(fd)
            if got is not None:
                return got
        return None

    @property
    def local_address(self) -> tuple[str, int] | str:
        return ""


@dataclass
class _UdpPeer:
    sock: socket.socket | None     # connected socket, or None (replies through the shared socket)
    last_s: float


class UdpTransport(Transport):
    def __init__(self, host: str, port: int, listen: bool, max_peers: int = 8,
                 peer_timeout_s: float = 10.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.listen = listen
        self.max_peers = max_peers
        self.peer_timeout_s = peer_timeout_s
        self._peers: dict[tuple[str, int], _UdpPeer] = {}
        self._by_fd: dict[int, tuple[str, int]] = {}
        self._protected: set[Peer] = set()
        self.send_errors = 0
        self.evicted = 0
        self.refused = 0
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
        self._local = self.sock.getsockname()

    @property
    def local_address(self) -> tuple[str, int]:
        return self._local

    def read_fds(self) -> list[tuple[int, Peer]]:
        if not self.listen:
            return [(self.sock.fileno(), self.fixed)]
        out: list[tuple[int, Peer]] = [(p.sock.fileno(), a) for a, p in self._peers.items() if p.sock is not None]
        out.append((self.sock.fileno(), SHARED))
        return out

    def recv_fd(self, fd: int) -> tuple[bytes, Peer] | None:
        addr = self._by_fd.get(fd)
        sock = self._peers[addr].sock if addr is not None and addr in self._peers else self.sock
        try:
            if sock is self.sock:
                data, src = sock.recvfrom(65535)
            else:
                data, src = sock.recv(65535), addr
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:            # e.g. ICMP port unreachable reported on Linux
            return None
        if not self.listen:
            return data, self.fixed if src == self.fixed else src
        return data, src

    def admit(self, peer: Peer, now_s: float) -> bool:
        if not self.listen or not isinstance(peer, tuple):
            return True
        known = self._peers.get(peer)
        if known is not None:
            known.last_s = now_s
            return True
        if len(self._peers) >= self.max_peers:
            candidates = [a for a in self._peers if a not in self._protected]
            if not candidates:
                self.refused += 1
                return False
            self._drop(min(candidates, key=lambda a: self._peers[a].last_s))
            self.evicted += 1
        self._peers[peer] = _UdpPeer(self._connected_socket(peer), now_s)
        if self._peers[peer].sock is not None:
            self._by_fd[self._peers[peer].sock.fileno()] = peer
        return True

    def _connected_socket(self, peer: tuple[str, int]) -> socket.socket | None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
            s.bind(self._local)
            s.connect(peer)
            s.setblocking(False)
            return s
        except OSError:            # not possible here: this peer shares the listening socket
            s.close()
            return None

    def _drop(self, addr: tuple[str, int]) -> None:
        p = self._peers.pop(addr)
        if p.sock is not None:
            self._by_fd.pop(p.sock.fileno(), None)
            p.sock.close()

    def protect(self, peers: set[Peer]) -> None:
        self._protected = set(peers)

    def peers(self) -> list[Peer]:
        if not self.listen:
            return [self.fixed]
        now = time.monotonic()
        return [a for a, p in self._peers.items() if now - p.last_s <= self.peer_timeout_s]

    def maintain(self, now_s: float) -> None:
        for a in [a for a, p in self._peers.items()
                  if now_s - p.last_s > 3 * self.peer_timeout_s and a not in self._protected]:
            self._drop(a)

    def send_to(self, data: bytes, peer: Peer) -> bool:
        p = self._peers.get(peer) if self.listen else None
        try:
            if p is not None and p.sock is not None:
                p.sock.send(data)
            else:
                self.sock.sendto(data, peer)
            return True
        except OSError:
            self.send_errors += 1
            return False

    def send(self, data: bytes) -> int:
        return sum(self.send_to(data, a) for a in self.peers())

    def close(self) -> None:
        for a in list(self._peers):
            self._drop(a)
        self.sock.close()


class SerialTransport(Transport):
    datagram = False

    def __init__(self, device: str, baud: int = 57600, out_max_bytes: int = 8192, reopen_s: float = 1.0) -> None:
        self.device = device
        self.baud = baud
        self.capacity_bytes_s = baud / 10.0        # 8N1: ten bits a byte
        self.out_max_bytes = out_max_bytes
        self.reopen_s = reopen_s
        self.send_errors = 0
        self.send_dropped = 0          # whole frames not queued because the output buffer was full
        self.hangups = 0
        self.reopens = 0
        self.fd: int | None = None
        self._out = bytearray()
        self._reopen_at = 0.0
        try:
            self._open()
        except OSError as e:
            raise TransportError(f"cannot open serial {device}: {e.strerror}; check the device") from e

    def _open(self) -> None:
        fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        if os.isatty(fd):
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = getattr(termios, f"B{self.baud}", None)
            if speed is not None:
                attrs[4] = attrs[5] = speed
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self.fd = fd

    @property
    def local_address(self) -> str:
        return self.device

    @property
    def is_open(self) -> bool:
        return self.fd is not None

    def read_fds(self) -> list[tuple[int, Peer]]:
        return [(self.fd, "serial")] if self.fd is not None else []

    def _hang_up(self) -> None:
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
        self.fd = None
        self._out.clear()
        self.hangups += 1
        self._reopen_at = time.monotonic() + self.reopen_s

    def maintain(self, now_s: float) -> None:
        if self.fd is None and now_s >= self._reopen_at:
            try:
                self._open()
                self.reopens += 1
            except OSError:
                self._reopen_at = now_s + self.reopen_s

    def recv_fd(self, fd: int) -> tuple[bytes, Peer] | None:
        if self.fd is None:
            return None
        try:
            data = os.read(self.fd, 4096)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                return None
            self._hang_up()            # EIO and the like: the other side is gone
            return None
        if not data:                   # EOF: hang-up
            self._hang_up()
            return None
        return data, "serial"

    def peers(self) -> list[Peer]:
        return ["serial"] if self.fd is not None else []

    def send(self, data: bytes) -> int:
        if self.fd is None:
            return 0
        if len(self._out) + len(data) > self.out_max_bytes:
            self.send_dropped += 1
            return 0
        self._out += data
        self._flush()
        return 1

    def pending_bytes(self) -> int:
        return len(self._out)

    def _flush(self) -> None:
        while self._out and self.fd is not None:
            try:
                n = os.write(self.fd, self._out)
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                    return
                self.send_errors += 1
                self._hang_up()
                return
            if n <= 0:
                return
            del self._out[:n]

    def write_fds(self) -> list[int]:
        return [self.fd] if self._out and self.fd is not None else []

    def on_writable(self, fd: int) -> None:
        self._flush()

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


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
