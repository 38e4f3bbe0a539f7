"""SDO and EMCY frame codecs (CiA 301): round trips, and malformed frames decode to None instead of
raising."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from onboard.motors import emcy, sdo


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFF), st.binary(min_size=1, max_size=4))
def test_expedited_download_round_trips(index, sub, data):
    f = sdo.decode(sdo.download_request(index, sub, data))
    assert (f.command, f.index, f.subindex, f.data, f.expedited) == (1, index, sub, data, True)


def test_upload_response_and_abort_decode():
    f = sdo.decode(sdo.upload_response(0x6061, 0, b"\x08"))
    assert (f.command, f.data) == (sdo.SCS_UPLOAD_INITIATE, b"\x08")
    a = sdo.decode(sdo.abort(0x6060, 0, sdo.ABORT_INVALID_VALUE))
    assert a.command == sdo.CS_ABORT and a.abort_code == 0x06090030
    assert sdo.abort_text(a.abort_code) == "invalid value for parameter"


@given(st.binary(max_size=16))
def test_any_bytes_decode_or_return_none_never_raise(data):
    for decode in (sdo.decode, emcy.decode):
        r = decode(data)
        assert (r is None) == (len(data) != 8)


def test_emcy_codes_are_described_by_class():
    e = emcy.decode(emcy.encode(0x8130, 0x11))
    assert e.is_error and e.description == "EMCY 0x8130 (life guard or heartbeat error), error register 0x11"
    assert emcy.describe_code(0x2399) == "current"
    assert not emcy.decode(emcy.encode(0, 0)).is_error
    assert emcy.error_register_bit_for(0x4310) == 0x09
