"""UDP loopback: a plain pymavlink client and raw packets against the real endpoint."""

import os
import struct
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link import endpoint as ep_mod  # noqa: E402
from onboard.link.button_map import bit_of  # noqa: E402
from onboard.link.modes import CMD_FAULT_RESET, CMD_HOME, CMD_PRESET_SWITCH  # noqa: E402
from onboard.link.telemetry import TelemetrySnapshot  # noqa: E402


def test_plain_pymavlink_client_sees_heartbeat_lists_sets_params_arms_and_drives(ep, tmp_path):
    port = ep.local_address[1]
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
    try:
        c.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_GENERIC
        assert c.target_system == 1 and not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        c.mav.param_request_list_send(1, 1)
        seen = {}
        deadline = time.monotonic() + 3
        while len(seen) < len(ep.params) and time.monotonic() < deadline:
            m = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m:
                seen[m.param_id] = m
        assert len(seen) == len(ep.params) and seen["BTN9_FN"].param_count == len(ep.params)
        # the parameter protocol's client retries a PARAM_SET that is not answered (a loaded host's receive
        # budget may have dropped it right after the list's burst: one CI run did)
        for _ in range(3):
            c.mav.param_set_send(1, 1, b"BTN15_FN", 3, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
            pv = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=2,
                              condition="PARAM_VALUE.param_id=='BTN15_FN'")
            if pv is not None:
                break
        assert pv.param_value == 3 and ep.params.get("BTN15_FN") == 3
        assert ep.params.take_changes() == {"BTN15_FN": 3}
        c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        cmds = wait_for(ep.take_commands)
        assert [(k.kind, k.source_sysid) for k in cmds] == [("arm", 250)]
        ep.set_armed(True, cmds[0].source_sysid)
        ep.ack(cmds[0], ep_mod.ACCEPTED)
        ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        assert ack.command == 400 and ack.result == 0
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=3,
                          condition="HEARTBEAT.base_mode & 128")
        assert hb is not None
        c.mav.manual_control_send(1, 300, -400, 1000, -1000, 1 << bit_of("LB"), 0)
        inp = wait_for(ep.take_input)
        assert (inp.x, inp.y, inp.z, inp.r) == (0.3, -0.4, 1.0, -1.0)
        assert inp.held == {"deadman"} and inp.source_sysid == 250
    finally:
        c.close()


def test_pressed_edges_accumulate_between_takes_and_held_follows_latest(ep, gcs):
    a, lb = 1 << bit_of("A"), 1 << bit_of("LB")
    gcs.manual(buttons=a)
    gcs.manual(buttons=0)
    gcs.manual(buttons=lb)
    wait_for(lambda: ep.counters.valid_inputs >= 3)
    inp = ep.take_input()
    assert inp.pressed == {"mode_cartesian", "deadman"} and inp.held == {"deadman"}
    again = ep.take_input()
    assert again.pressed == frozenset() and again.held == {"deadman"}


def test_int16_max_axis_is_invalid_and_zero(ep, gcs):
    gcs.manual(x=32767, y=500)
    inp = wait_for(ep.take_input)
    assert inp.x == 0.0 and inp.y == 0.5 and inp.invalid_axes == {"x"}


def test_garbage_truncated_bad_crc_out_of_range_unknown_are_counted_and_produce_no_input(ep, gcs):
    good = gcs.pack(gcs.d.MAVLink_manual_control_message(1, 100, 0, 0, 0, 0, 0))
    gcs.send_raw(b"\x00\x01garbage" * 10)
    gcs.send_raw(good[:-4])                                   # truncated
    bad = bytearray(good)
    bad[-1] ^= 0xFF                                           # wrong CRC
    gcs.send_raw(bytes(bad))
    gcs.manual(x=1001)                                        # out of range
    gcs.manual(r=-5000)
    # unknown message id 60999 with a plausible MAVLink 2 header
    hdr = struct.pack("<BBBBBBBHB", 0xFD, 1, 0, 0, 0, 255, 190, 60999 & 0xFFFF, 60999 >> 16)
    gcs.send_raw(hdr + b"\x01\x00\x00")
    gcs.send_raw(b"")
    gcs.send_raw(bytes(range(256)) * 4)
    assert wait_for(lambda: ep.counters.axis_out_of_range >= 2 and ep.counters.unknown_message >= 1)
    c = ep.counters
    assert c.bad_prefix >= 1 and c.truncated >= 1 and c.bad_crc >= 1
    assert ep.take_input() is None and c.valid_inputs == 0
    gcs.manual(x=100)                                         # still alive afterwards
    assert wait_for(ep.take_input).x == 0.1


def test_second_ground_station_cannot_drive_or_command_while_the_first_owns(ep, gcs):
    other = RawGcs(ep.local_address[1], sysid=200)
    try:
        other.heartbeat()
        ep.set_armed(True, 255)
        other.manual(x=900)
        wait_for(lambda: ep.counters.input_not_owner >= 1)
        assert ep.take_input() is None
        other.command(400, 0)                                 # disarm attempt
        ack = other.wait("COMMAND_ACK")
        assert ack.result == ep_mod.TEMPORARILY_REJECTED and ep.take_commands() == []   # not now: owned
        other.send(other.d.MAVLink_param_set_message(1, 1, b"BTN0_FN", 0, 6))
        other.wait("PARAM_VALUE")
        assert ep.params.get("BTN0_FN") != 0 and ep.counters.param_denied_authority == 1
        other.command(185, 1)                                 # e-stop from anyone is still taken
        assert [k.kind for k in wait_for(ep.take_commands)] == ["estop"]
        gcs.manual(x=500)
        assert wait_for(ep.take_input).source_sysid == 255
        ep.set_armed(False)                                   # disarm releases authority
        other.manual(x=-500)
        assert wait_for(lambda: (i := ep.take_input()) is not None and i.source_sysid == 200)
    finally:
        other.close()


def test_authority_is_released_when_the_owner_heartbeat_is_lost(tmp_path):
    e = make_endpoint(tmp_path, operator_heartbeat_timeout_s=0.5, heartbeat_rate_hz=10.0)
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        g.heartbeat()
        wait_for(lambda: e.operator_heartbeat_age_s() < 1)
        e.set_armed(True, 255)
        assert e.owner_sysid == 255
        assert wait_for(lambda: e.owner_sysid is None, timeout_s=3)
        assert e.counters.authority_released_link_loss == 1
        assert g.wait("STATUSTEXT", pred=lambda m: "link lost" in m.text)
    finally:
        g.close()
        e.stop()


def test_preset_switch_reports_progress_then_result_with_statustext(ep, gcs):
    gcs.command(CMD_PRESET_SWITCH, 0, 1)
    (cmd,) = wait_for(ep.take_commands)
    assert (cmd.kind, cmd.arm, cmd.preset) == ("preset", 0, 1)
    ep.ack(cmd, ep_mod.IN_PROGRESS, progress=0.4)
    ack = gcs.wait("COMMAND_ACK")
    assert ack.result == ep_mod.IN_PROGRESS and ack.progress == 40
    gcs.command(CMD_PRESET_SWITCH, 0, 1, confirmation=1)      # a retry is not a second command
    gcs.wait("COMMAND_ACK", pred=lambda m: m.result == ep_mod.IN_PROGRESS)
    ep.ack(cmd, ep_mod.FAILED, text="preset extended: no collision-free path found")
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.result == ep_mod.FAILED)
    assert gcs.wait("STATUSTEXT", pred=lambda m: "no collision-free path" in m.text)
    assert ep.take_commands() == [] and ep.counters.command_duplicate == 1


def test_set_mode_fault_reset_bad_params_and_unknown_commands(ep, gcs):
    gcs.command(176, 1, 2)
    gcs.command(CMD_FAULT_RESET)
    cmds = []                                                 # the two may arrive in different takes
    wait_for(lambda: cmds.extend(ep.take_commands()) or len(cmds) >= 2)
    assert [(c.kind, c.mode) for c in cmds] == [("set_mode", 2), ("fault_reset", None)]
    gcs.command(176, 1, 7)                                    # no such custom mode
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 176).result == ep_mod.DENIED
    gcs.command(12345)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 12345).result == ep_mod.UNSUPPORTED


def test_home_command_names_one_joint_or_all_and_denies_a_bad_index(ep, gcs):
    """DUALARM_CMD_HOME: param1 a DUALARM_JOINT_STATE index, NaN or -1 for every unreferenced joint; any other
    value is denied by the link (the service never sees it)."""
    gcs.command(CMD_HOME, 14)
    gcs.command(CMD_HOME, float("nan"))
    gcs.command(CMD_HOME, -1)
    cmds = []
    wait_for(lambda: cmds.extend(ep.take_commands()) or len(cmds) >= 3)
    assert [(c.kind, c.joint) for c in cmds] == [("home", "front_flipper"), ("home", None), ("home", None)]
    for bad in (18, 2.5, -2):
        gcs.command(CMD_HOME, bad)
        ack = gcs.wait("COMMAND_ACK", pred=lambda m: m.command == CMD_HOME)
        assert ack.result == ep_mod.DENIED, bad
    assert ep.take_commands() == []


def test_request_message_autopilot_version_protocol_version_and_empty_mission(ep, gcs):
    d = gcs.d
    gcs.command(512, d.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = gcs.wait("AUTOPILOT_VERSION")
    assert av.capabilities & d.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    gcs.command(512, d.MAVLINK_MSG_ID_PROTOCOL_VERSION)
    assert gcs.wait("PROTOCOL_VERSION").max_version == 200
    gcs.send(d.MAVLink_mission_request_list_message(1, 1, 0))
    assert gcs.wait("MISSION_COUNT").count == 0


def test_invalid_parameter_set_is_refused_echoed_and_explained(ep, gcs):
    ep.params.register("SC_THRESH", 0.05, minimum=0.01, maximum=0.5)
    gcs.send(gcs.d.MAVLink_param_set_message(1, 1, b"SC_THRESH", 2.0, 9))
    pv = gcs.wait("PARAM_VALUE")
    assert pv.param_id == "SC_THRESH" and abs(pv.param_value - 0.05) < 1e-6
    assert "out of range" in gcs.wait("STATUSTEXT").text
    gcs.send(gcs.d.MAVLink_param_set_message(1, 1, b"BTN0_FN", 2.5, 9))    # not an integer
    before = ep.params.get("BTN0_FN")
    assert gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "BTN0_FN").param_value == before
    assert ep.counters.param_refused == 2 and ep.params.take_changes() == {}


def test_telemetry_is_sent_at_rate_and_safety_changes_produce_statustext(ep, gcs):
    snap = TelemetrySnapshot(joint_positions={"long_arm_elbow": 0.5}, active_codes=("WALL_CONTACT",),
                             long_walls=frozenset({"x_max"}), min_distance_m=(0.2, 0.07), threshold_m=0.05)
    ep.send_telemetry(snap)
    safety = gcs.wait("DUALARM_SAFETY_STATUS")
    assert safety.active_codes == gcs.d.DUALARM_SAFETY_CODE_WALL_CONTACT and safety.wall_contacts == [2, 0]
    assert gcs.wait("DUALARM_JOINT_STATE").position[2] == 0.5
    assert "WALL_CONTACT" in gcs.wait("STATUSTEXT").text
    gcs.poll(1.0)
    n = sum(m.get_type() == "DUALARM_SAFETY_STATUS" for m in gcs.received)
    system = [m for m in gcs.received if m.get_type() == "DUALARM_SYSTEM_STATUS"]
    assert system and system[-1].can_joints_unreferenced_mask == 0
    assert 10 <= n <= 30                                     # configured 20 Hz
    assert any(m.get_type() == "SYS_STATUS" for m in gcs.received)


def test_unreferenced_joints_reach_the_hud_by_name(ep, gcs):
    """The MAVLink 2 extension field of DUALARM_SYSTEM_STATUS carries the joints without a position reference
    (DUALARM_JOINT_STATE order); the HUD state names them."""
    from groundstation.hud_state import HudState

    ep.send_telemetry(TelemetrySnapshot(unreferenced_joints=frozenset({"front_flipper", "long_arm_wrist3"})))
    msg = gcs.wait("DUALARM_SYSTEM_STATUS", pred=lambda m: m.can_joints_unreferenced_mask != 0)
    assert msg.can_joints_unreferenced_mask == (1 << 14) | (1 << 5)
    s = HudState()
    s.update(msg, 0.0)
    assert s.unreferenced == ("long_arm_wrist3", "front_flipper")


def test_packet_hook_sees_every_packet_in_and_out(tmp_path):
    seen = []
    e = make_endpoint(tmp_path)
    e.packet_hook = lambda direction, msg, raw, sig: seen.append((direction, msg.get_type(), len(raw), sig))
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        g.heartbeat()
        g.send_raw(b"junk")
        g.wait("HEARTBEAT")
        assert wait_for(lambda: any(s[:2] == ("in", "BAD_DATA") for s in seen))
        assert ("in", "HEARTBEAT") in [s[:2] for s in seen] and ("out", "HEARTBEAT") in [s[:2] for s in seen]
    finally:
        g.close()
        e.stop()


def test_statustext_is_rate_limited_and_long_text_is_chunked(tmp_path):
    e = make_endpoint(tmp_path, statustext_rate_hz=2.0, statustext_burst=2, statustext_queue_max=5)
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        g.heartbeat()
        g.wait("HEARTBEAT")
        for i in range(20):
            e.statustext(6, f"message {i}")
        g.poll(0.3)
        texts = [m for m in g.received if m.get_type() == "STATUSTEXT"]
        assert 1 <= len(texts) <= 3 and 12 <= e.counters_dict()["statustext_dropped"] <= 15
        e.statustext(4, "x" * 120)
        chunks = []
        deadline = time.monotonic() + 4
        while len(chunks) < 3 and time.monotonic() < deadline:
            chunks += [m for m in g.poll(0.1) if m.get_type() == "STATUSTEXT" and m.text.startswith("x")]
        assert [m.chunk_seq for m in chunks] == [0, 1, 2] and len({m.id for m in chunks}) == 1
    finally:
        g.close()
        e.stop()


def test_timesync_request_is_answered_with_the_echoed_stamp(ep, gcs):
    gcs.send(gcs.d.MAVLink_timesync_message(0, 123456789))
    reply = gcs.wait("TIMESYNC")
    assert reply.ts1 == 123456789 and reply.tc1 > 0


def test_mavlink_ftp_is_refused_with_a_nak_so_clients_fall_back(ep, gcs):
    payload = [0] * 251
    payload[0], payload[3] = 7, 4                             # seq 7, OpenFileRO
    gcs.send(gcs.d.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    reply = gcs.wait("FILE_TRANSFER_PROTOCOL")
    assert reply.payload[0] == 8 and reply.payload[3] == 129 and reply.payload[12] == 10


def test_link_config_loads_from_toml_and_rejects_bad_values():
    from onboard.config import ConfigError, load_section
    from onboard.link.config import LinkConfig

    cfg = load_section(LinkConfig, {"url": "udpin:0.0.0.0:14551", "telemetry_rate_hz": 10.0}, "link")
    assert cfg.telemetry_rate_hz == 10.0 and cfg.system_id == 1
    with pytest.raises(ConfigError, match="link.url"):
        load_section(LinkConfig, {"url": "tcp:1.2.3.4:5"}, "link")
    with pytest.raises(ConfigError, match="telemetry_rate_hz"):
        load_section(LinkConfig, {"telemetry_rate_hz": 500.0}, "link")


def test_command_int_is_handled_like_command_long(ep, gcs):
    gcs.send(gcs.d.MAVLink_command_int_message(1, 1, 0, 176, 0, 0, 1, 1, 0, 0, 0, 0, 0))
    (cmd,) = wait_for(ep.take_commands)
    assert (cmd.kind, cmd.mode) == ("set_mode", 1)
    ep.ack(cmd, ep_mod.ACCEPTED)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 176).result == ep_mod.ACCEPTED
