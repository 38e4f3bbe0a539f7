"""Receive budgets and peer admission: a stranger cannot drown the owner, earn telemetry with a spoofed byte,
or evict the owner by rotating its source port."""

import os
import subprocess
import sys
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))

# a stranger on another machine: full datagrams (~1470 bytes) of valid frames, as fast as it can send
FLOOD = ["-m", "bench.flood"]   # python -m bench.flood PORT SECONDS (a separate process)


@pytest.mark.serial
def test_a_strangers_flood_of_full_datagrams_does_not_drop_the_owners_input(tmp_path):
    e = make_endpoint(tmp_path)
    e.start()
    owner = RawGcs(e.local_address[1])
    env = dict(os.environ, MAVLINK20="1")
    try:
        owner.heartbeat()
        wait_for(lambda: e.heartbeat_age_s(255) < 1)
        e.set_armed(True, 255)
        flood = subprocess.Popen([sys.executable, *FLOOD, str(e.local_address[1]), "4"],
                                 stdout=subprocess.PIPE, text=True, env=env,
                                 cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        time.sleep(1.0)                                   # the flood is running
        io = [t for t in threading.enumerate() if t.name == "mavlink-io" and t.is_alive()]
        clock = time.pthread_getcpuclockid(io[0].ident)
        cpu0, t0 = time.clock_gettime(clock), time.monotonic()
        before, sent = e.counters.valid_inputs, 0
        t_end = time.monotonic() + 2.0
        next_hb = 0.0
        while time.monotonic() < t_end:
            if time.monotonic() >= next_hb:
                owner.heartbeat()
                next_hb = time.monotonic() + 0.5
            owner.manual(x=sent % 1000)
            sent += 1
            time.sleep(0.02)                              # 50 Hz, a gamepad
        cpu_share = (time.clock_gettime(clock) - cpu0) / (time.monotonic() - t0)
        time.sleep(0.1)
        got = e.counters.valid_inputs - before
        out, _ = flood.communicate(timeout=20)
        n_flood, size, _frames = (int(v) for v in out.split())
    finally:
        owner.close()
        e.stop()
    assert n_flood > 2000 and size > 1400, "the flood did not run"
    # bounded: owner 30 % + all others 10 % of a core (config), far below the 82 % an unbudgeted parse took
    assert cpu_share < 0.45, f"the flood cost the I/O thread {cpu_share:.0%} of a core"
    assert got >= 0.9 * sent, f"owner: {got} of {sent} inputs arrived under a flood of {n_flood} datagrams"
    assert e.counters.rx_over_budget + e.counters.rx_frames_over_budget > 0   # the stranger hit its budget
    assert e.owner_sysid == 255 and e.counters.handler_errors == 0


def test_a_spoofed_garbage_byte_earns_no_telemetry(tmp_path):
    e = make_endpoint(tmp_path, heartbeat_rate_hz=10.0)
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        g.send_raw(b"\xfd")
        g.send_raw(b"\x00" * 1400)
        assert not g.poll(0.5), "a peer was registered before any valid frame"
        assert e.counters.peers_admitted == 0
        g.heartbeat()
        assert g.wait("HEARTBEAT")                        # a valid frame: now it is a peer
        assert e.counters.peers_admitted == 1
    finally:
        g.close()
        e.stop()


def test_with_signing_only_a_valid_signature_admits_a_peer(tmp_path):
    e = make_endpoint(tmp_path, key=KEY, heartbeat_rate_hz=10.0)
    e.start()
    forger, plain, real = (RawGcs(e.local_address[1], key=OTHER_KEY), RawGcs(e.local_address[1]),
                           RawGcs(e.local_address[1], key=KEY))
    try:
        forger.heartbeat()
        plain.heartbeat()
        time.sleep(0.3)
        assert not forger.poll(0.3) and not plain.poll(0.1)
        real.heartbeat()
        assert real.wait("HEARTBEAT")
    finally:
        for g in (forger, plain, real):
            g.close()
        e.stop()


def test_rotating_source_ports_never_evict_the_owner(tmp_path):
    e = make_endpoint(tmp_path, heartbeat_rate_hz=10.0, max_peers=4)
    e.start()
    owner = RawGcs(e.local_address[1])
    strangers = [RawGcs(e.local_address[1], sysid=100 + i) for i in range(20)]
    try:
        owner.heartbeat()
        owner.wait("HEARTBEAT")
        e.set_armed(True, 255)
        time.sleep(0.1)                                   # the I/O thread protects the owner's address
        for _ in range(3):
            for s in strangers:
                s.heartbeat()
        time.sleep(0.3)                                   # all of them heard
        owner.backlog.clear()
        got = [m for m in owner.poll(0.6) if m.get_type() == "HEARTBEAT"]
        assert len(got) >= 3, "the owner stopped receiving the robot's heartbeats"
        assert len(e.transport.peers()) <= 4
    finally:
        for g in [owner, *strangers]:
            g.close()
        e.stop()
