"""A structured fuzzer: valid frames of every message the endpoint handles (common and project dialect), with
random field values (NaN, inf, extremes, wrong targets, the command ids and magic numbers that matter),
signed and unsigned, many per datagram, from many source ports, while an owner drives.

The link must stay up, the owner keep control (its input keeps flowing, its authority is kept), and nothing
reach the service that the owner did not send, except e-stops (obeyed from anyone by design)."""

import math
import os
import random
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link import constants as C  # noqa: E402
from onboard.link.dialect_loader import load_dialect  # noqa: E402
from onboard.link.endpoint import MavlinkEndpoint  # noqa: E402
from onboard.link.signing import enable_outgoing  # noqa: E402

D = load_dialect()
KEY = bytes(range(32))
WRONG_KEY = bytes(range(5, 37))
OWNER = 255
STRANGERS = (2, 7, 100, 200, 254, 0, 1)            # 1 is the robot's own sysid, 0 is nobody's
COMMANDS = (400, 176, 185, 31010, 31011, 31012, 512, 511, 510, 519, 520, 0, 1, 65535, 21196)
FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 255.0, 256.0, 21196.0, 1e38, -1e38,
          3.4e38, 1e-45, 148.0, 300.0, 53200.0, 53202.0, 1e6, -1e6)
INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
              "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-2**63, 2**63 - 1)}
# the project dialect's own messages and the standard ones it adds are parsed (and must be harmless) too
DIALECT_MESSAGES = tuple(cls.msgname for cls in D.mavlink_map.values()
                         if cls.msgname.startswith("DUALARM_") or cls.msgname in ("COMMAND_CANCEL", "PROTOCOL_VERSION"))
FUZZED = tuple(dict.fromkeys(MavlinkEndpoint.HANDLED_MESSAGES + DIALECT_MESSAGES))


def _value(rng: random.Random, ftype: str, name: str):
    if ftype in ("float", "double"):
        return rng.choice(FLOATS) if rng.random() < 0.7 else rng.uniform(-2000, 2000)
    if ftype == "char":
        return bytes(rng.choice(b"BTN0_FNSC_THRESHx\x00\xff") for _ in range(rng.randint(0, 16)))
    lo, hi = INT_RANGES[ftype]
    if name in ("target_system", "target", "target_system_id"):
        return rng.choice((0, 1, 1, 1, 2, 255))
    if name in ("target_component",):
        return rng.choice((0, 1, 1, 190, 255))
    if name == "command":
        return rng.choice(COMMANDS)
    pick = rng.random()
    if pick < 0.3:
        return rng.choice((lo, hi, 0, 1, -1 if lo < 0 else 1, 32767 if hi >= 32767 else hi, 1000, -1000))
    return rng.randint(lo, hi)


def random_message(rng: random.Random):
    name = rng.choice(FUZZED)
    cls = getattr(D, f"MAVLink_{name.lower()}_message")
    kwargs = {}
    for field, ftype, n in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True):
        if n and ftype != "char":
            kwargs[field] = [_value(rng, ftype, field) for _ in range(n)]
        else:
            kwargs[field] = _value(rng, ftype, field)
    return cls(**kwargs)


def fuzz_datagrams(rng: random.Random, n: int, signed: bool) -> list[bytes]:
    packers = {}
    out = []
    for _ in range(n):
        blob = b""
        for _ in range(rng.choice((1, 1, 2, 5, 20, 60))):
            sysid = rng.choice(STRANGERS + ((OWNER,) if signed else ()))   # unsigned, 255 would *be* the owner
            how = rng.choice(("right", "wrong", "none")) if signed else "none"
            if sysid == OWNER and how == "right":
                how = "wrong"                                              # nobody holds the owner's key
            key = (sysid, how)
            mav = packers.get(key)
            if mav is None:
                mav = packers[key] = D.MAVLink(None, sysid, rng.choice((190, 1, 0, 250)))
                if how != "none":
                    enable_outgoing(mav, KEY if how == "right" else WRONG_KEY, rng.randint(0, 255))
            try:
                frame = bytes(random_message(rng).pack(mav))
            except Exception:           # pymavlink refuses to pack some values (e.g. out-of-range floats)
                continue
            mav.seq = (mav.seq + 1) % 256
            if len(blob) + len(frame) > 1472:
                break
            blob += frame
        if blob:
            out.append(blob)
    return out


def _run_fuzz(tmp_path, signed: bool, seed: int, n_datagrams: int = 3000, ports: int = 40):
    rng = random.Random(seed)
    datagrams = fuzz_datagrams(rng, n_datagrams, signed)
    e = make_endpoint(tmp_path, key=KEY if signed else None, heartbeat_rate_hz=5.0)
    e.start()
    owner = RawGcs(e.local_address[1], key=KEY if signed else None)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(ports)]
    params_before = e.params.values()
    lb = 1 << 9
    try:
        owner.heartbeat()
        wait_for(lambda: e.heartbeat_age_s(OWNER) < 1)
        e.set_armed(True, OWNER)
        owner.manual(x=500, buttons=lb)
        assert wait_for(e.take_input).source_sysid == OWNER
        inputs, commands, gaps = [], [], []
        last_fresh, last_seq = time.monotonic(), -1
        next_owner, next_hb = 0.0, 0.0
        i = 0
        t_end = time.monotonic() + 30
        while i < len(datagrams) and time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_owner:                    # the owner drives at 50 Hz, heartbeats at 2 Hz
                owner.manual(x=500, buttons=lb)
                next_owner = now + 0.02
                if now >= next_hb:
                    owner.heartbeat()
                    next_hb = now + 0.5
                inp = e.take_input()                 # the service's tick
                if inp is not None:
                    inputs.append(inp)
                    if inp.seq != last_seq:
                        gaps.append(now - last_fresh)
                        last_fresh, last_seq = now, inp.seq
                commands += e.take_commands()
            for _ in range(5):
                if i < len(datagrams):
                    socks[i % ports].sendto(datagrams[i], e.local_address)
                    i += 1
            time.sleep(0.004)
            assert e.alive(), f"link thread dead after {i} fuzz datagrams"
        time.sleep(0.2)
        commands += e.take_commands()
        final = e.take_input()
    finally:
        owner.close()
        for s in socks:
            s.close()
        e.stop()
    c = e.counters
    assert i == len(datagrams)
    assert c.handler_errors == 0, "a handler raised on a fuzz frame (see the log for its bytes)"
    assert e.owner_sysid == OWNER and c.authority_released_link_loss == 0      # no LINK_LOST
    assert all(inp.source_sysid == OWNER and inp.x == 0.5 and inp.held == {"deadman"} for inp in inputs)
    assert final is not None and final.source_sysid == OWNER
    assert max(gaps) < 0.5, f"the owner's input stalled for {max(gaps):.2f} s (STALE_INPUT)"
    assert {k.kind for k in commands} <= {"estop"}, [(k.kind, k.source_sysid) for k in commands]
    assert e.params.values() == params_before                                  # nobody else set a parameter
    return c


def test_fuzzed_valid_frames_unsigned_from_many_ports_while_the_owner_drives(tmp_path):
    c = _run_fuzz(tmp_path, signed=False, seed=13)
    assert c.packets_in > 1000 and c.not_for_us > 0 and c.command_bad_params > 0
    assert c.input_not_owner + c.axis_out_of_range > 0


def test_fuzzed_frames_signed_right_wrong_and_not_at_all_while_the_owner_drives(tmp_path):
    c = _run_fuzz(tmp_path, signed=True, seed=31)
    assert c.bad_signature > 0 and c.unsigned > 0 and c.packets_in > 500


@pytest.mark.parametrize("seed", range(3))
def test_every_fuzzed_frame_through_the_receive_path_alone(tmp_path, seed):
    """The same frames straight into the parser (no socket): every handler sees thousands of them."""
    rng = random.Random(1000 + seed)
    e = make_endpoint(tmp_path)
    e.set_armed(True, OWNER)
    try:
        for n, blob in enumerate(fuzz_datagrams(rng, 600, signed=False)):
            e._on_bytes(blob, ("127.0.0.1", 20000 + n % 50), time.monotonic())
        assert e.counters.handler_errors == 0 and e.counters.packets_in > 1000
        assert {k.kind for k in e.take_commands()} <= {"estop"} and e.take_input() is None
        assert C.MAV_RESULT_DENIED == 2
    finally:
        e.stop()
