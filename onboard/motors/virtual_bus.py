"""python-can's in-process ``virtual`` bus with a cheaper ``send``, for the twin in the service's process
(``onboard run --sim``, the tests' service runs).

``can.interfaces.virtual.VirtualBus.send`` hands every receiver ``copy.deepcopy(msg)``; with the master and the
twin sharing one interpreter, those copies were a tenth of the GIL's time in the demo (py-spy ``--gil``, 11 % of
samples). Here every receiver gets a new :class:`can.Message` built from the frame's fields and a copy of its
data: the same frame, timestamp, channel and ``is_rx`` flag as the library's, at a fraction of the cost
(``tests/test_motors_virtual_bus.py`` checks it against the library's own bus on the same channel). Everything
else (channel registry, queues, receive, shutdown) is the library's.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus


class FastVirtualBus(VirtualBus):
    """``VirtualBus`` whose ``send`` copies a frame by its fields instead of ``copy.deepcopy`` (module docstring).
    Interoperates with ``can.Bus(interface="virtual")`` on the same channel."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        data = bytes(msg.data)
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=self.channel_id,
                dlc=msg.dlc,
                data=data,
                is_fd=msg.is_fd,
                is_rx=bus_queue is not self.queue,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator,
            )
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


def open_bus(interface: str, channel: Any, bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """``can.Bus(interface=..., channel=..., bitrate=...)``, with :class:`FastVirtualBus` for ``virtual``."""
    if interface == "virtual":
        return FastVirtualBus(channel=channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
