"""Link figures (issue 6): MAVLink packets/s the onboard endpoint parses (parser path alone, unsigned and
signed, and through the UDP socket and I/O thread), and the latency from sending a MANUAL_CONTROL datagram
to the OperatorInput being available from ``take_input()`` (median, p99).

Issue 13: the same latency for the owner while a stranger (another process, as another machine would be)
floods the robot with full datagrams (1472 bytes, ~60 valid frames each) as fast as this machine can send
them, and the CPU the flood costs: the I/O thread's CPU time per second of flood, and the whole process's.

Run: ``./run bench link`` (or ``python -m bench.bench_link``). Takes about 25 s.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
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
    """Offered and accepted packets/s when one sender blasts datagrams at the running endpoint (accepted is
    bounded by that source's receive budget, ``rx_peer_frames_s`` / ``rx_peer_cpu_share``, since issue 13)."""
    ep = MavlinkEndpoint(LinkConfig(url="udpin:127.0.0.1:0"), ParamStore(None))
    ep.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    frames = _frames(256, None)
    addr = ep.local_address
    sent = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < duration_s:
        for k in range(64):          # in sequence order (a repeated sequence number is a late packet, dropped)
            sock.sendto(frames[(sent + k) % 256], addr)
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


FLOOD = ["-m", "bench.flood"]   # python -m bench.flood PORT SECONDS (a separate process)


def _owner_latency(ep: MavlinkEndpoint, n: int, period_s: float = 0.004) -> np.ndarray:
    """The owner (sysid 255, armed) sends MANUAL_CONTROL every ``period_s``; send -> take_input() (us)."""
    d = load_dialect()
    mav = d.MAVLink(None, 255, 190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ep.local_address

    def send(msg: object) -> None:
        sock.sendto(bytes(msg.pack(mav)), addr)
        mav.seq = (mav.seq + 1) % 256

    send(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    time.sleep(0.2)
    ep.set_armed(True, 255)
    out, last_hb = [], time.monotonic()
    for i in range(n):
        if time.monotonic() - last_hb > 0.5:
            send(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            last_hb = time.monotonic()
        seq_before = ep.counters.valid_inputs
        t_send = time.monotonic()
        send(d.MAVLink_manual_control_message(1, i % 2000 - 1000, 0, 0, 0, 0, 0))
        deadline = t_send + 0.5
        while time.monotonic() < deadline:
            inp = ep.take_input()
            if inp is not None and inp.seq > seq_before:
                out.append((time.monotonic() - t_send) * 1e6)
                break
            time.sleep(0.00005)
        time.sleep(period_s)
    sock.close()
    return np.array(out)


def flood(duration_s: float = 8.0) -> dict[str, float]:
    """Owner latency and CPU with and without a stranger's flood of full datagrams of valid frames."""
    ep = MavlinkEndpoint(LinkConfig(url="udpin:127.0.0.1:0"), ParamStore(None))
    ep.start()
    io = next(t for t in threading.enumerate() if t.name == "mavlink-io" and t.is_alive())
    clock = time.pthread_getcpuclockid(io.ident)
    res: dict[str, float] = {}
    # quiet: the baseline
    c0, p0, t0 = time.clock_gettime(clock), time.process_time(), time.monotonic()
    quiet = _owner_latency(ep, 300)
    dt = time.monotonic() - t0
    res["quiet_io_thread_cpu_share"] = (time.clock_gettime(clock) - c0) / dt
    res["quiet_owner_p50_us"], res["quiet_owner_p99_us"] = np.percentile(quiet, 50), np.percentile(quiet, 99)
    # flood: a separate process (another machine's load is not on our GIL)
    proc = subprocess.Popen([sys.executable, *FLOOD, str(ep.local_address[1]), str(duration_s)],
                            stdout=subprocess.PIPE, text=True, env=dict(os.environ, MAVLINK20="1"),
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    time.sleep(1.0)
    c0, p0, t0 = time.clock_gettime(clock), time.process_time(), time.monotonic()
    before = dataclasses_counters(ep)
    loud = _owner_latency(ep, 800)
    dt = time.monotonic() - t0
    res["flood_io_thread_cpu_share"] = (time.clock_gettime(clock) - c0) / dt
    res["flood_process_cpu_share"] = (time.process_time() - p0) / dt
    after = dataclasses_counters(ep)
    out, _ = proc.communicate(timeout=duration_s + 30)
    n, size, frames = (int(v) for v in out.split())
    res["flood_datagrams_s"] = n / duration_s
    res["flood_frames_per_datagram"] = frames
    res["flood_datagram_bytes"] = size
    res["flood_parsed_frames_s"] = (after["packets_in"] - before["packets_in"]) / dt
    res["flood_dropped_unparsed_datagrams_s"] = (after["rx_over_budget"] - before["rx_over_budget"]) / dt
    res["owner_samples_sent"], res["owner_samples_received"] = 800, len(loud)
    res["flood_owner_p50_us"], res["flood_owner_p99_us"] = np.percentile(loud, 50), np.percentile(loud, 99)
    res["flood_owner_max_us"] = float(loud.max())
    ep.stop()
    return {k: float(v) for k, v in res.items()}


def dataclasses_counters(ep: MavlinkEndpoint) -> dict[str, int]:
    return ep.counters_dict()


def main() -> dict:
    res: dict[str, float] = {}
    res["parse_unsigned_pkt_s"] = parse_rate(20000, None)
    res["parse_signed_pkt_s"] = parse_rate(20000, KEY)
    offered, accepted = udp_rate()
    res["udp_offered_pkt_s"], res["udp_accepted_pkt_s"] = offered, accepted
    res.update(latency())
    res.update(flood())
    print(f"  parse path (no socket), unsigned         {res['parse_unsigned_pkt_s']:10.0f} packets/s")
    print(f"  parse path (no socket), signed           {res['parse_signed_pkt_s']:10.0f} packets/s")
    print(f"  UDP + I/O thread: offered / accepted     {offered:10.0f} / {accepted:.0f} packets/s"
          "   (one non-owner source: its budget)")
    print(f"  MANUAL_CONTROL send -> take_input()      median {res['send_to_take_input_median_us']:8.1f} us"
          f"   p99 {res['send_to_take_input_p99_us']:8.1f} us   (n={res['samples']})")
    print(f"  MANUAL_CONTROL send -> receive stamp     median {res['send_to_rx_stamp_median_us']:8.1f} us"
          f"   p99 {res['send_to_rx_stamp_p99_us']:8.1f} us")
    print(f"  owner MANUAL_CONTROL -> take_input(), quiet   median {res['quiet_owner_p50_us']:8.1f} us"
          f"   p99 {res['quiet_owner_p99_us']:8.1f} us")
    print(f"  the same under a stranger's flood              median {res['flood_owner_p50_us']:8.1f} us"
          f"   p99 {res['flood_owner_p99_us']:8.1f} us   max {res['flood_owner_max_us']:.0f} us"
          f"   ({res['owner_samples_received']:.0f} of {res['owner_samples_sent']:.0f} arrived)")
    print(f"  flood offered: {res['flood_datagrams_s']:.0f} datagrams/s of {res['flood_datagram_bytes']:.0f} B"
          f" ({res['flood_frames_per_datagram']:.0f} valid frames each); parsed {res['flood_parsed_frames_s']:.0f}"
          f" frames/s, {res['flood_dropped_unparsed_datagrams_s']:.0f} datagrams/s dropped unparsed")
    print(f"  CPU: I/O thread {res['quiet_io_thread_cpu_share']:.1%} of a core quiet, "
          f"{res['flood_io_thread_cpu_share']:.1%} under the flood; whole process {res['flood_process_cpu_share']:.1%}")
    return res


if __name__ == "__main__":
    main()
