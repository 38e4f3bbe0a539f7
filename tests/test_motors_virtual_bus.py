"""FastVirtualBus (onboard/motors/virtual_bus.py) delivers what python-can's own virtual bus delivers: the same
frames with the same fields, timestamps, channel and is_rx flags, to library buses and ours on one channel, in
order, without sharing the sender's data; own messages only when asked; a closed bus refuses to send."""

from __future__ import annotations

import can
import pytest

from onboard.motors.virtual_bus import FastVirtualBus, open_bus

FRAMES = [
    can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),                      # SYNC
    can.Message(arbitration_id=0x183, data=bytes(range(8)), is_extended_id=False),          # a TPDO
    can.Message(arbitration_id=0x1ABCDE0, data=b"\x01\x02\x03", is_extended_id=True),
    can.Message(arbitration_id=0x705, is_remote_frame=True, dlc=1, is_extended_id=False),   # node guarding RTR
    can.Message(arbitration_id=0x20000004, is_error_frame=True, data=bytes(8), is_extended_id=True),
    can.Message(arbitration_id=0x123, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                error_state_indicator=True, is_extended_id=False),
]
FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc", "is_fd",
          "bitrate_switch", "error_state_indicator", "channel", "is_rx")


def _fields(m: can.Message) -> tuple:
    return tuple(getattr(m, f) for f in FIELDS) + (bytes(m.data),)


@pytest.mark.parametrize("preserve", [False, True])
def test_every_kind_of_frame_arrives_as_the_library_delivers_it(preserve):
    ch = f"fast-vs-stock-{preserve}"
    stock_tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=preserve)
    fast_tx = FastVirtualBus(channel=ch, preserve_timestamps=preserve)
    rx_stock = can.Bus(interface="virtual", channel=ch)
    rx_fast = FastVirtualBus(channel=ch)
    try:
        for i, f in enumerate(FRAMES):
            f.timestamp = 1000.0 + i
            got = {}
            for name, tx in (("stock", stock_tx), ("fast", fast_tx)):
                tx.send(f)
                got[name] = [rx_stock.recv(0.1), rx_fast.recv(0.1)]
                other = fast_tx if tx is stock_tx else stock_tx
                got[name].append(other.recv(0.1))          # the other sender is a receiver too
                assert tx.recv(0.0) is None                # not its own
            for a, b in zip(got["stock"], got["fast"], strict=True):
                assert a is not None and b is not None
                assert _fields(a) == _fields(b)
                if preserve:
                    assert a.timestamp == b.timestamp == f.timestamp
                else:
                    assert abs(a.timestamp - b.timestamp) < 1.0 and b.timestamp != f.timestamp
    finally:
        for b in (stock_tx, fast_tx, rx_stock, rx_fast):
            b.shutdown()


def test_order_is_kept_data_is_not_shared_and_own_messages_come_back_only_when_asked():
    tx = FastVirtualBus(channel="fast-order", receive_own_messages=True)
    rx = can.Bus(interface="virtual", channel="fast-order")
    try:
        msg = can.Message(arbitration_id=0x201, data=bytearray(8), is_extended_id=False)
        for k in range(50):
            msg.data[0] = k
            tx.send(msg)
        msg.data[0] = 0xFF                                  # the sender's buffer changes after sending
        seen = [rx.recv(0.1).data[0] for _ in range(50)]
        own = [tx.recv(0.1) for _ in range(50)]
        assert seen == list(range(50))
        assert [m.data[0] for m in own] == list(range(50)) and not any(m.is_rx for m in own)
        assert rx.recv(0.0) is None and tx.recv(0.0) is None
    finally:
        tx.shutdown()
        rx.shutdown()


def test_a_shut_down_bus_refuses_to_send_and_open_bus_picks_ours_only_for_virtual():
    b = open_bus("virtual", "fast-closed")
    assert isinstance(b, FastVirtualBus)
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        b.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(Exception):                          # noqa: B017 - whatever python-can raises for it
        open_bus("no_such_interface", "x")

