"""The same endpoint code over a serial line (a pseudo-terminal pair stands in for the radio)."""

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import make_endpoint, wait_for  # noqa: E402

from onboard.link.dialect_loader import load_dialect  # noqa: E402


def test_endpoint_works_over_a_serial_tty_including_split_frames():
    master, slave = os.openpty()
    e = make_endpoint(url=f"serial:{os.ttyname(slave)}:115200")
    e.start()
    try:
        d = load_dialect()
        mav = d.MAVLink(None, 255, 190)
        frame = bytes(d.MAVLink_manual_control_message(1, 700, 0, 0, 0, 0, 0).pack(mav))
        os.write(master, b"\x00noise" + frame[:5])            # a frame split across reads
        time.sleep(0.05)
        os.write(master, frame[5:])
        assert wait_for(e.take_input).x == 0.7
        os.set_blocking(master, False)
        rx = d.MAVLink(None, 0, 0)
        deadline, seen = time.monotonic() + 3, []
        while time.monotonic() < deadline and "HEARTBEAT" not in seen:
            try:
                seen += [m.get_type() for m in rx.parse_buffer(os.read(master, 4096)) or []]
            except BlockingIOError:
                time.sleep(0.02)
        assert "HEARTBEAT" in seen
    finally:
        e.stop()
        os.close(master)
        os.close(slave)
