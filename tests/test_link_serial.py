"""The same endpoint code over a serial line (a pseudo-terminal pair stands in for the radio)."""

import os
import threading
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


# --- issue 13: partial writes, hang-up and reopen, a telemetry budget that fits the baud

from onboard.link.telemetry import TelemetrySnapshot  # noqa: E402

KEY = bytes(range(32))


def _read_all(fd, seconds):
    os.set_blocking(fd, False)
    out, deadline = bytearray(), time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            out += os.read(fd, 65536)
        except (BlockingIOError, OSError):
            time.sleep(0.01)
    return bytes(out)


def _frames_and_errors(data):
    d = load_dialect()
    rx = d.MAVLink(None, 0, 0)
    rx.robust_parsing = True
    msgs = rx.parse_buffer(data) or []
    return [m for m in msgs if m.get_type() != "BAD_DATA"], [m for m in msgs if m.get_type() == "BAD_DATA"]


def test_a_slow_reader_gets_whole_frames_never_the_tail_of_a_partial_write():
    master, slave = os.openpty()
    e = make_endpoint(url=f"serial:{os.ttyname(slave)}:115200", telemetry_rate_hz=50.0, param_rate_hz=5000.0)
    e.start()
    try:
        d = load_dialect()
        mav = d.MAVLink(None, 255, 190)
        e.send_telemetry(TelemetrySnapshot(joint_positions={"long_arm_elbow": 0.5}))
        for _ in range(60):                                # ~120 KB of PARAM_VALUE, nobody reading
            os.write(master, d.MAVLink_param_request_list_message(1, 1).pack(mav))
            mav.seq = (mav.seq + 1) % 256
            time.sleep(0.03)
        time.sleep(0.5)
        good, bad = _frames_and_errors(_read_all(master, 1.0))
        assert len(good) > 100 and bad == [], f"{len(bad)} corrupt frames among {len(good)}"
        assert e.transport.send_dropped > 0                # whole frames were left out instead
        assert e.alive()
    finally:
        e.stop()
        os.close(master)
        os.close(slave)


def test_a_hang_up_does_not_spin_and_the_device_is_reopened(tmp_path):
    d = load_dialect()
    mav = d.MAVLink(None, 255, 190)

    def frame(x):
        buf = bytes(d.MAVLink_manual_control_message(1, x, 0, 0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    link = tmp_path / "radio"
    master, slave = os.openpty()
    link.symlink_to(os.ttyname(slave))
    e = make_endpoint(url=f"serial:{link}:57600")
    os.close(slave)
    e.start()
    try:
        os.write(master, frame(100))
        assert wait_for(e.take_input).x == 0.1
        os.close(master)                                   # the radio is unplugged
        time.sleep(0.3)                                    # the endpoint sees the hang-up
        io = [t for t in threading.enumerate() if t.name == "mavlink-io" and t.is_alive()]
        assert len(io) == 1
        clock = time.pthread_getcpuclockid(io[0].ident)
        cpu0, t0 = time.clock_gettime(clock), time.monotonic()
        time.sleep(1.0)
        cpu_share = (time.clock_gettime(clock) - cpu0) / (time.monotonic() - t0)
        assert cpu_share < 0.3, f"the I/O thread spins on the hung-up device ({cpu_share:.0%} of a core)"
        master, slave = os.openpty()                       # plugged in again (a new tty behind the same name)
        link.unlink()
        link.symlink_to(os.ttyname(slave))
        os.close(slave)
        deadline, inp = time.monotonic() + 5, None
        while time.monotonic() < deadline and (inp is None or inp.x != -0.2):
            os.write(master, frame(-200))                  # until the endpoint has reopened the device
            time.sleep(0.2)
            inp = e.take_input()
        assert inp is not None and inp.x == -0.2, "the device was not reopened"
        assert e.alive()
    finally:
        e.stop()
        os.close(master)


def test_signed_telemetry_fits_a_57600_baud_radio():
    master, slave = os.openpty()
    e = make_endpoint(url=f"serial:{os.ttyname(slave)}:57600", key=KEY, telemetry_rate_hz=15.0)
    e.start()
    try:
        e.send_telemetry(TelemetrySnapshot(joint_positions={"long_arm_elbow": 0.5}, active_codes=("WALL_CONTACT",)))
        _read_all(master, 0.5)                             # start-up burst
        data = _read_all(master, 3.0)
        good, _ = _frames_and_errors(data)
        rate = len(data) / 3.0
        assert rate <= 0.8 * 57600 / 10, f"{rate:.0f} B/s on a 5760 B/s line"
        kinds = {m.get_type() for m in good}
        assert {"HEARTBEAT", "DUALARM_SAFETY_STATUS", "SYS_STATUS"} <= kinds   # the important ones still flow
    finally:
        e.stop()
        os.close(master)
        os.close(slave)
