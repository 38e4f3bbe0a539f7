"""Link figures (issue 6): MAVLink packets/s the onboard endpoint parses (parser path alone, unsigned and
signed, and through the UDP socket and I/O thread), and the latency from sending a MANUAL_CONTROL datagram
to the OperatorInput being available from ``take_input()`` (median, p99).

Run: ``./run bench link`` (or ``python -m bench.bench_link``). Takes about 10 s.
"""

from __future__ import annotations

import os
import socket
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from onboard.link.config import LinkConfig  # noqa: E402
from onboard.link.dialect_loader import load_dialect  # noqa: E402
from onboard.link.endpoint import MavlinkEndpoint  # noqa: E402
from onboard.link.params import ParamStore  # noqa: E402
from onboard.link.signing import enable_outgoing  # noqa: E402

KEY = bytes(range(32))


def _frames(n: int, key: bytes | None) -> list[bytes]:
    d = load_dialect()
    mav = d.MAVLink(None, 255, 190)
    if key is not None:
        enable_outgoing(mav, key, 0)
    out = []
    for i in range(n):
        out.append(bytes(d.MAVLink_manual_control_message(1, i % 2000 - 1000, 0, 0, 0, i & 0x200, 0).pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def parse_rate(n: int, key: bytes | None) -> float:
    """Packets/s through the endpoint's receive path (parser, signature check, input hand-over), no socket."""
    ep = MavlinkEndpoint(LinkConfig(url="udpin:127.0.0.1:0"), ParamStore(None), signing_key=key)
    frames = _frames(n, key)
    t0 = time.perf_counter()
    for f in frames:
        ep._on_bytes(f, ("127.0.0.1", 1), t0)
    dt = time.perf_counter() - t0
    assert ep.counters.valid_inputs == n, ep.counters_dict()
    ep.stop()
    return n / dt


def udp_rate(duration_s: float = 2.0) -> tuple[float, float]:
    """Offered and accepted packets/s when a sender blasts datagrams at the running endpoint."""
    ep = MavlinkEndpoint(LinkConfig(url="udpin:127.0.0.1:0"), ParamStore(None))
    ep.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    frames = _frames(256, None)
    addr = ep.local_address
    sent = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < duration_s:
        for f in frames[:64]:
            sock.sendto(f, addr)
        sent += 64
        time.sleep(0.0005)           # leave the I/O thread some CPU on a 2-core machine
    dt = time.perf_counter() - t0
    time.sleep(0.2)
    got = ep.counters.valid_inputs
    ep.stop()
    sock.close()
    return sent / dt, got / dt


def latency(n: int = 1500) -> dict[str, float]:
    """Send a MANUAL_CONTROL datagram, poll take_input() every 50 us until it shows up: send -> available
    (us), and send -> receive stamp of the I/O thread (us). A busy spin without sleeping would measure
    the GIL switch interval (5 ms) instead of the link."""
    ep = MavlinkEndpoint(LinkConfig(url="udpin:127.0.0.1:0"), ParamStore(None))
    ep.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    frames = _frames(n + 50, None)
    addr = ep.local_address
    avail, stamp = [], []
    for i, f in enumerate(frames):
        t_send = time.monotonic()
        sock.sendto(f, addr)
        deadline = t_send + 0.5
        while True:
            inp = ep.take_input()
            if inp is not None and inp.seq == i + 1:
                t_av = time.monotonic()
                break
            if time.monotonic() > deadline:
                inp = None
                break
            time.sleep(0.00005)      # poll like a control loop would, releasing the GIL between polls
        if inp is not None and i >= 50:
            avail.append((t_av - t_send) * 1e6)
            stamp.append((inp.stamp_s - t_send) * 1e6)
        time.sleep(0.001)
    ep.stop()
    sock.close()
    a, s = np.array(avail), np.array(stamp)
    return {"send_to_take_input_median_us": float(np.median(a)), "send_to_take_input_p99_us":
            float(np.percentile(a, 99)), "send_to_rx_stamp_median_us": float(np.median(s)),
            "send_to_rx_stamp_p99_us": float(np.percentile(s, 99)), "samples": len(a)}


def main() -> dict:
    res: dict[str, float] = {}
    res["parse_unsigned_pkt_s"] = parse_rate(20000, None)
    res["parse_signed_pkt_s"] = parse_rate(20000, KEY)
    offered, accepted = udp_rate()
    res["udp_offered_pkt_s"], res["udp_accepted_pkt_s"] = offered, accepted
    res.update(latency())
    print(f"  parse path (no socket), unsigned         {res['parse_unsigned_pkt_s']:10.0f} packets/s")
    print(f"  parse path (no socket), signed           {res['parse_signed_pkt_s']:10.0f} packets/s")
    print(f"  UDP + I/O thread: offered / accepted     {offered:10.0f} / {accepted:.0f} packets/s")
    print(f"  MANUAL_CONTROL send -> take_input()      median {res['send_to_take_input_median_us']:8.1f} us"
          f"   p99 {res['send_to_take_input_p99_us']:8.1f} us   (n={res['samples']})")
    print(f"  MANUAL_CONTROL send -> receive stamp     median {res['send_to_rx_stamp_median_us']:8.1f} us"
          f"   p99 {res['send_to_rx_stamp_p99_us']:8.1f} us")
    return res


if __name__ == "__main__":
    main()
