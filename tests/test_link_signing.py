"""MAVLink 2 signing on the endpoint: what is dropped, what is counted, and no lock-out by forgery."""

import os
import stat

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link.signing import (  # noqa: E402
    SignatureVerifier,
    SigningKeyError,
    mavlink_timestamp_now,
    read_key_file,
    write_key_file,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


@pytest.fixture
def ep(tmp_path):
    e = make_endpoint(tmp_path, key=KEY)
    e.start()
    yield e
    e.stop()


def test_signed_input_is_accepted_and_replies_are_signed(ep):
    g = RawGcs(ep.local_address[1], key=KEY)
    try:
        g.heartbeat()
        g.manual(x=250)
        assert wait_for(ep.take_input).x == 0.25
        hb = g.wait("HEARTBEAT")
        buf = bytearray(hb.get_msgbuf())
        assert buf[2] & 0x01                                   # MAVLINK_IFLAG_SIGNED
        assert SignatureVerifier(KEY).check(buf, 1, 1)
        assert not SignatureVerifier(OTHER_KEY).check(buf, 1, 1)
    finally:
        g.close()


def test_unsigned_and_badly_signed_packets_are_dropped_and_counted(ep):
    plain = RawGcs(ep.local_address[1])
    forger = RawGcs(ep.local_address[1], key=OTHER_KEY)
    try:
        plain.manual(x=500)
        forger.manual(x=500)
        assert wait_for(lambda: ep.counters.unsigned >= 1 and ep.counters.bad_signature >= 1)
        assert ep.take_input() is None and ep.counters.valid_inputs == 0
    finally:
        plain.close()
        forger.close()


def test_replayed_packet_is_dropped_and_counted(ep):
    g = RawGcs(ep.local_address[1], key=KEY)
    try:
        raw = g.manual(x=100)
        assert wait_for(ep.take_input).x == 0.1
        for _ in range(3):
            g.send_raw(raw)
        assert wait_for(lambda: ep.counters.replayed >= 3)
        assert ep.counters.valid_inputs == 1
    finally:
        g.close()


def test_new_stream_more_than_a_minute_old_is_refused(ep):
    g = RawGcs(ep.local_address[1], key=KEY, link_id=7)
    try:
        g.mav.signing.timestamp = mavlink_timestamp_now() - 120 * 100_000
        g.manual(x=100)
        assert wait_for(lambda: ep.counters.stale_stream >= 1)
        assert ep.take_input() is None
    finally:
        g.close()


def test_forged_packet_with_future_timestamp_does_not_lock_out_the_real_operator(ep):
    real = RawGcs(ep.local_address[1], key=KEY)
    forger = RawGcs(ep.local_address[1], key=OTHER_KEY)     # same sysid/compid/link id as the operator
    try:
        real.manual(x=100)
        assert wait_for(ep.take_input).x == 0.1
        forger.mav.signing.timestamp = 2**48 - 10
        forger.manual(x=900)
        wait_for(lambda: ep.counters.bad_signature >= 1)
        real.manual(x=200)
        assert wait_for(lambda: (i := ep.take_input()) is not None and i.x == 0.2)
        assert ep.counters.replayed == 0
    finally:
        real.close()
        forger.close()


def test_key_file_is_written_mode_0600_and_read_back(tmp_path):
    path = tmp_path / "key.bin"
    key = write_key_file(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and read_key_file(path) == key
    with pytest.raises(SigningKeyError):
        write_key_file(path)                                   # never overwrite silently
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "hex").chmod(0o600)
    assert read_key_file(tmp_path / "hex") == KEY
    (tmp_path / "short").write_bytes(b"abc")
    (tmp_path / "short").chmod(0o600)
    with pytest.raises(SigningKeyError):
        read_key_file(tmp_path / "short")
    with pytest.raises(SigningKeyError):
        read_key_file(tmp_path / "missing")
