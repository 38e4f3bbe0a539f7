"""Arbitrary bytes and corrupted frames into the endpoint's receive path: never a crash, never an input."""

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import make_endpoint  # noqa: E402

from onboard.link.dialect_loader import load_dialect  # noqa: E402

D = load_dialect()
MAV = D.MAVLink(None, 255, 190)
FRAME = bytes(D.MAVLink_manual_control_message(1, 100, 200, 300, 400, 1, 0).pack(MAV))
V1 = D.MAVLink(None, 255, 190)


@pytest.fixture(scope="module")
def rx_ep():
    ep = make_endpoint()          # receive path only: the I/O thread is not started
    yield ep
    ep.stop()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_datagrams_never_crash_and_never_produce_input(rx_ep, data):
    before = rx_ep.counters.valid_inputs
    rx_ep._on_bytes(data, ("127.0.0.1", 9), 0.0)
    assert rx_ep.counters.valid_inputs == before


@settings(max_examples=300, deadline=None)
@given(st.integers(0, len(FRAME) * 8 - 1))
def test_any_single_bit_flip_of_a_valid_frame_is_rejected(rx_ep, bit):
    bad = bytearray(FRAME)
    bad[bit // 8] ^= 1 << (bit % 8)
    before = rx_ep.counters.valid_inputs
    rx_ep._on_bytes(bytes(bad), ("127.0.0.1", 10), 0.0)
    assert rx_ep.counters.valid_inputs == before


def test_the_unmodified_frame_and_a_mavlink1_frame_are_accepted(rx_ep):
    before = rx_ep.counters.valid_inputs
    rx_ep._on_bytes(FRAME, ("127.0.0.1", 11), 0.0)
    v1 = bytes(D.MAVLink_manual_control_message(1, -100, 0, 0, 0, 0, 0).pack(V1, force_mavlink1=True))
    rx_ep._on_bytes(v1, ("127.0.0.1", 12), 0.0)
    assert rx_ep.counters.valid_inputs == before + 2
    assert rx_ep.take_input().x == -0.1
