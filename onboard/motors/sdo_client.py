"""SDO transfers to one drive through the ``canopen`` package's client (expedited and segmented transfers,
aborts sent on timeout, CiA 301 7.2.4), on the master's own python-can bus.

``canopen.SdoClient`` needs a "network" with ``send_message``; responses are fed to it by whoever drains the
bus (:meth:`DriveSdo.on_frame`, called from the master's receive path). So the blocking transfers run in a
worker thread per drive while the master's thread keeps draining the bus and producing its heartbeat.
Values are encoded and decoded with the EDS object dictionary's data types (``canopen.objectdictionary``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from onboard.motors import sdo as sdo_codec

SendFn = Callable[[int, bytes], None]
# the client logs every abort it sends; the master raises a named error instead
logging.getLogger("canopen.sdo.client").setLevel(logging.CRITICAL)


class _Network:
    """The part of ``canopen.Network`` an SdoClient uses."""

    def __init__(self, send: SendFn) -> None:
        self._send = send

    def send_message(self, can_id: int, data: bytes | bytearray) -> None:
        self._send(can_id, bytes(data))


class SdoFailed(Exception):
    """An SDO transfer failed; ``abort_code`` is set when the drive (or we, on a timeout) aborted it."""

    def __init__(self, message: str, abort_code: int | None) -> None:
        super().__init__(message)
        self.abort_code = abort_code


class DriveSdo:
    def __init__(self, node_id: int, od: canopen.ObjectDictionary, send: SendFn, timeout_s: float) -> None:
        self.node_id = node_id
        self.od = od
        self.client = canopen.sdo.SdoClient(0x600 + node_id, 0x580 + node_id, od)
        self.client.network = _Network(send)  # type: ignore[assignment]
        self.client.RESPONSE_TIMEOUT = timeout_s
        self.client.MAX_RETRIES = 1
        self.lock = threading.Lock()  # one transfer at a time per drive (CiA 301: one SDO channel)
        self.in_transfer = False      # set while a transfer waits for the drive's answers

    def on_frame(self, data: bytes | bytearray, timestamp: float) -> bool:
        """Hand a server -> client frame to the transfer in progress; False (dropped) if none is: an answer
        nobody asked for (a late answer to a transfer that timed out, another client on the channel) must not
        be taken as the answer to the next request."""
        if not self.in_transfer:
            return False
        self.client.on_response(0x580 + self.node_id, data, timestamp)
        return True

    def _var(self, index: int, sub: int) -> canopen.objectdictionary.ODVariable:
        var = self.od.get_variable(index, sub)
        if var is None:
            raise SdoFailed(f"0x{index:04X}:{sub:02X} is not in the drive's EDS", None)
        return var

    def read(self, index: int, sub: int) -> int | str:
        var = self._var(index, sub)
        with self.lock:
            raw = self._transfer(lambda: self.client.upload(index, sub), index, sub, "read")
        value = var.decode_raw(raw)
        return value if isinstance(value, str) else int(value)

    def write(self, index: int, sub: int, value: int) -> None:
        var = self._var(index, sub)
        data = var.encode_raw(value)
        with self.lock:
            self._transfer(lambda: self.client.download(index, sub, data), index, sub, "write")

    def _transfer(self, fn: Callable, index: int, sub: int, what: str):  # noqa: ANN202
        self.in_transfer = True
        try:
            return fn()
        except SdoAbortedError as e:
            code = int(e.code)
            raise SdoFailed(
                f"{what} of 0x{index:04X}:{sub:02X} aborted: 0x{code:08X} ({sdo_codec.abort_text(code)})", code
            ) from e
        except SdoCommunicationError as e:
            raise SdoFailed(
                f"{what} of 0x{index:04X}:{sub:02X}: {e} within {1000 * self.client.RESPONSE_TIMEOUT:.0f} ms "
                "(abort 0x05040000 sent)",
                None,
            ) from e
        finally:
            self.in_transfer = False
