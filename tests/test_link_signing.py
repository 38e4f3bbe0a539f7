"""MAVLink 2 signing on the endpoint: what is dropped, what is counted, and no lock-out by forgery."""

import os
import stat

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link.signing import (  # noqa: E402
    SignatureVerifier,
    SigningKeyError,
    key_from_passphrase,
    mavlink_timestamp_now,
    read_key_file,
    read_keys,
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


# --- issue 13: timestamps persisted, future bound, per-station keys, passphrases, key-file mode, ground station


def _signed_at(gcs, ticks):
    gcs.mav.signing.timestamp = ticks
    return gcs.manual(x=100)


def test_signing_timestamp_is_saved_while_running_and_restored_as_max_of_clock_and_stored(tmp_path):
    ahead = mavlink_timestamp_now() + 100 * 100_000             # a station whose clock runs 100 s ahead
    e = make_endpoint(tmp_path, key=KEY, signing_save_interval_s=1.0)
    e.start()
    g = RawGcs(e.local_address[1], key=KEY)
    try:
        raw = _signed_at(g, ahead)
        assert wait_for(e.take_input)
        state = tmp_path / "signing_timestamp.json"
        assert wait_for(lambda: state.exists(), timeout_s=3)    # saved while running, not only at stop
        port = e.local_address[1]
    finally:
        e.stop()
    e2 = make_endpoint(tmp_path, key=KEY, url=f"udpin:127.0.0.1:{port}")     # "reboot"
    e2.start()
    try:
        assert e2.verifier.local_timestamp >= ahead             # max(clock, stored)
        assert e2._tx.signing.timestamp >= ahead                # and our own packets go out after it
        g.send_raw(raw)                                         # the recorded packet, replayed after the reboot
        assert wait_for(lambda: e2.counters.replayed + e2.counters.stale_stream >= 1)
        assert e2.take_input() is None
    finally:
        g.close()
        e2.stop()


def test_a_signed_packet_far_in_the_future_is_refused_and_cannot_wrap_our_timestamp(ep):
    attacker = RawGcs(ep.local_address[1], key=KEY)            # a key holder
    real = RawGcs(ep.local_address[1], key=KEY, link_id=3)
    try:
        _signed_at(attacker, 2**48 - 10)
        assert wait_for(lambda: ep.counters.future_timestamp >= 1)
        assert ep.take_input() is None
        assert ep.verifier.local_timestamp < 2**47 and ep._tx.signing.timestamp < 2**47
        real.heartbeat()
        real.manual(x=300)
        assert wait_for(ep.take_input).x == 0.3
        hb = real.wait("HEARTBEAT")
        assert int.from_bytes(bytearray(hb.get_msgbuf())[-12:-6], "little") < 2**47
    finally:
        attacker.close()
        real.close()


def test_per_station_keys_bind_a_sysid_and_replies_are_signed_with_each_stations_key(tmp_path):
    k255 = bytes([1] * 32)
    ring = tmp_path / "keys"
    ring.write_text(f"# sysid key\n255 {k255.hex()}\n200 passphrase:second station\n")
    ring.chmod(0o600)
    keys = read_keys(ring)
    assert keys.key_for(200) == key_from_passphrase("second station") and keys.key_for(7) is None
    e = make_endpoint(tmp_path, signing_key_file=str(ring), heartbeat_rate_hz=10.0)
    e.start()
    owner = RawGcs(e.local_address[1], key=k255)
    second = RawGcs(e.local_address[1], sysid=200, key=key_from_passphrase("second station"))
    impostor = RawGcs(e.local_address[1], sysid=255, key=key_from_passphrase("second station"), link_id=9)
    try:
        owner.heartbeat()
        second.heartbeat()
        owner.manual(x=100)
        assert wait_for(e.take_input).source_sysid == 255
        impostor.manual(x=900)                                  # station 200's key, claiming sysid 255
        assert wait_for(lambda: e.counters.bad_signature >= 1)
        assert e.take_input().x == 0.1
        hb_owner, hb_second = owner.wait("HEARTBEAT"), second.wait("HEARTBEAT")
        assert SignatureVerifier(k255).check(bytearray(hb_owner.get_msgbuf()), 1, 1)
        assert SignatureVerifier(key_from_passphrase("second station")).check(bytearray(hb_second.get_msgbuf()), 1, 1)
        assert not SignatureVerifier(k255).check(bytearray(hb_second.get_msgbuf()), 1, 1)
    finally:
        for g in (owner, second, impostor):
            g.close()
        e.stop()


def test_passphrase_key_is_sha256_of_the_passphrase_as_qgc_and_mavproxy_derive_it(tmp_path):
    import hashlib

    assert key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    f = tmp_path / "pass"
    f.write_text("passphrase:correct horse\n")
    f.chmod(0o600)
    assert read_key_file(f) == hashlib.sha256(b"correct horse").digest()
    assert read_keys(f).key_for(42) == read_key_file(f)         # one key: every station


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_key_file_readable_by_group_or_others_is_refused_with_the_chmod_that_fixes_it(tmp_path, mode):
    f = tmp_path / "key.bin"
    write_key_file(f)
    f.chmod(mode)
    for reader in (read_key_file, read_keys):
        with pytest.raises(SigningKeyError, match=f"chmod 600 {f}"):
            reader(f)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        make_endpoint(tmp_path, signing_key_file=str(f))


def test_ground_station_raises_its_timestamp_past_what_it_saw_and_each_instance_has_its_own_link_id(tmp_path):
    from groundstation.gcs_link import GcsLink

    e = make_endpoint(tmp_path, key=KEY, heartbeat_rate_hz=10.0)
    # the robot's restored timestamp runs 30 s ahead of this laptop (more than a minute: the spec refuses the
    # laptop's new streams as stale, and an operator must fix the laptop's clock)
    ahead = mavlink_timestamp_now() + 30 * 100_000
    e.verifier.local_timestamp = ahead
    e.start()
    links = [GcsLink(f"udpout:127.0.0.1:{e.local_address[1]}", signing_key=KEY) for _ in range(2)]
    try:
        assert links[0].link_id != links[1].link_id
        for link in links:
            link.send_heartbeat()
        seen = set()
        assert wait_for(lambda: seen.update(i for i, link in enumerate(links)
                                            if any(m.get_type() == "HEARTBEAT" for m in link.poll())) or len(seen) == 2)
        for link in links:
            link.send_manual(0.2, 0, 0, 0, 0)
        assert wait_for(lambda: (i := e.take_input()) is not None and i.x == 0.2)
        assert all(link.mav.signing.timestamp > ahead for link in links)
        assert e.counters.replayed == 0 and e.counters.stale_stream == 0
    finally:
        for link in links:
            link.close()
        e.stop()
