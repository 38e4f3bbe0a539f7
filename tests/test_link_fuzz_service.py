"""The structured fuzzer (tests/test_link_fuzz_structured.py) against the running service while its owner
holds the robot armed with neutral sticks: the service stays up, the owner keeps control (no LINK_LOST,
no STALE_INPUT), and nothing moves (the owner commands no motion; e-stops from anyone are obeyed)."""

import random
import socket
import time

import numpy as np
import pytest
from service_harness import Operator, ServiceRun
from test_link_fuzz_structured import fuzz_datagrams


@pytest.mark.serial
def test_fuzzed_frames_from_many_ports_cannot_stop_the_service_or_take_the_owners_control(tmp_path):
    run = ServiceRun(tmp_path)
    op = Operator(run.port).connect()
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(30)]
    try:
        assert op.arm() == 0
        svc = run.svc
        time.sleep(0.5)
        q0 = np.array(svc.q_setpoint, copy=True)
        datagrams = fuzz_datagrams(random.Random(7), 2500, signed=False)
        seen_codes: set[str] = set()
        t_end = time.monotonic() + 30
        for i, blob in enumerate(datagrams):
            socks[i % len(socks)].sendto(blob, ("127.0.0.1", run.port))
            if i % 10 == 0:
                seen_codes |= set(run.codes())
                time.sleep(0.005)
                assert run.thread.is_alive(), f"the service stopped: {run.error!r}"
            if time.monotonic() > t_end:
                break
        time.sleep(0.5)
        seen_codes |= set(run.codes())
        assert run.thread.is_alive() and svc.link.alive()
        assert svc.link.counters.handler_errors == 0
        assert not seen_codes & {"LINK_LOST", "STALE_INPUT"}, sorted(seen_codes)
        assert svc.link.owner_sysid == op.sysid
        assert np.allclose(svc.q_setpoint, q0, atol=1e-9), "something moved that the owner did not command"
    finally:
        for s in socks:
            s.close()
        op.close()
        run.stop()
