"""The master's SDO channel to one drive (onboard/motors/sdo_client.py, canopen's SdoClient underneath): an
answer that comes while no transfer is in progress (a late answer to a transfer that timed out, another
client on the channel) is refused, so the monitor can count it and it cannot answer the next request."""

from __future__ import annotations

import struct
import threading
import time

import canopen
import pytest

from onboard.config import MODELS_DIR
from onboard.motors.sdo_client import DriveSdo, SdoFailed


def _sdo(sent: list) -> DriveSdo:
    od = canopen.import_od(str(MODELS_DIR / "drives" / "gs402.eds"), 5)
    return DriveSdo(5, od, lambda cob, data: sent.append((cob, data)), timeout_s=0.3)


def _upload_answer(index: int, sub: int, value: int) -> bytes:
    # expedited upload response, 4 bytes indicated (CiA 301 7.2.4.3.6): 0x43
    return struct.pack("<BHBI", 0x43, index, sub, value)


def test_an_answer_while_no_transfer_runs_is_refused():
    sdo = _sdo([])
    assert sdo.on_frame(_upload_answer(0x1000, 0, 0x00020192), 0.0) is False
    assert sdo.client.responses.empty()


def test_an_answer_during_a_transfer_is_taken_and_decoded():
    sent: list = []
    sdo = _sdo(sent)
    out: dict = {}
    worker = threading.Thread(target=lambda: out.setdefault("v", sdo.read(0x1000, 0)))
    worker.start()
    t_end = time.monotonic() + 2.0
    while not sent and time.monotonic() < t_end:
        time.sleep(0.001)
    assert sent and sent[0][0] == 0x605
    assert sdo.on_frame(_upload_answer(0x1000, 0, 0x00020192), 0.0) is True
    worker.join(2.0)
    assert out["v"] == 0x00020192
    assert sdo.on_frame(_upload_answer(0x1000, 0, 0x00020192), 0.0) is False  # done: idle again


def test_a_late_answer_to_a_timed_out_read_is_not_the_answer_to_the_next_one():
    sent: list = []
    sdo = _sdo(sent)
    with pytest.raises(SdoFailed, match="0x1000:00"):
        sdo.read(0x1000, 0)          # nobody answers: timed out, abort sent
    assert sdo.on_frame(_upload_answer(0x1000, 0, 0x00020192), 0.0) is False   # the late answer: dropped
    assert sdo.client.responses.empty()
