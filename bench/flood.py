"""A stranger on another machine, as the link's bench and tests use it: full UDP datagrams (~1470 bytes) of
valid MAVLink 2 frames (MANUAL_CONTROL and HEARTBEAT from sysid 77), as fast as one process can send.

``python -m bench.flood PORT SECONDS`` prints ``datagrams_sent bytes_per_datagram frames_per_datagram``.
"""

from __future__ import annotations

import os
import socket
import sys
import time

MAX_DATAGRAM = 1472


def datagram() -> tuple[bytes, int]:
    os.environ["MAVLINK20"] = "1"
    from onboard.link.dialect_loader import load_dialect

    d = load_dialect()
    mav = d.MAVLink(None, 77, 190)
    frames = []
    for i in range(64):
        m = (d.MAVLink_manual_control_message(1, 900, -900, 500, 0, 1 << 6, 0) if i % 2
             else d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        frames.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    blob, i = b"", 0
    while len(blob) + len(frames[i % 64]) <= MAX_DATAGRAM:
        blob += frames[i % 64]
        i += 1
    return blob, i


def main(argv: list[str]) -> int:
    port, seconds = int(argv[0]), float(argv[1])
    blob, frames = datagram()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", port)
    t_end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < t_end:
        for _ in range(100):
            try:
                s.sendto(blob, addr)
                n += 1
            except OSError:
                pass
    print(n, len(blob), frames)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
