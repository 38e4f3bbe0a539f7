"""STATUSTEXT by priority: critical texts are never pushed out by warnings; repeated refusals are summarised."""

import os

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link import constants as C  # noqa: E402
from onboard.link.statustext import RepeatSummary, StatusTextQueue  # noqa: E402


def test_warnings_never_evict_a_critical_text_and_the_most_severe_leaves_first():
    q = StatusTextQueue(rate_hz=1.0, burst=1, queue_max=5, now_s=0.0)
    q.bucket.take(0.0)                                  # the bucket is empty: everything waits
    q.put(C.MAV_SEVERITY_CRITICAL, "operator link lost")
    for i in range(20):
        q.put(C.MAV_SEVERITY_WARNING, f"refused {i}")
    q.put(C.MAV_SEVERITY_EMERGENCY, "drive fault")
    sent = [(sev, raw.decode()) for sev, raw, _, _ in q.due(100.0)]     # 100 s later: 1 token (burst 1)
    assert sent == [(C.MAV_SEVERITY_EMERGENCY, "drive fault")]
    q.bucket.burst = q.bucket.tokens = 10
    rest = [(sev, raw.decode()) for sev, raw, _, _ in q.due(100.0)]
    assert rest[0] == (C.MAV_SEVERITY_CRITICAL, "operator link lost")
    assert [t for _, t in rest[1:]] == ["refused 17", "refused 18", "refused 19"]   # newest warnings kept
    assert q.dropped == 17


def test_a_repeated_refusal_goes_out_once_per_window_then_as_a_summary():
    r = RepeatSummary(window_s=5.0)
    assert r.offer("authority:200", "GCS 200 refused", 0.0) == "GCS 200 refused"
    assert all(r.offer("authority:200", "GCS 200 refused", 0.1 * i) is None for i in range(1, 30))
    assert r.offer("authority:7", "GCS 7 refused", 1.0) == "GCS 7 refused"          # another key: its own
    assert r.flush(4.9) == []
    assert r.flush(5.0) == ["GCS 200 refused (+29 more in 5 s)"]


def test_a_strangers_flood_of_refused_commands_does_not_bury_the_link_lost_text(tmp_path):
    e = make_endpoint(tmp_path, operator_heartbeat_timeout_s=0.5, heartbeat_rate_hz=10.0,
                      statustext_rate_hz=2.0, statustext_burst=2, statustext_queue_max=5,
                      statustext_repeat_window_s=30.0)
    e.start()
    owner, other = RawGcs(e.local_address[1]), RawGcs(e.local_address[1], sysid=200)
    try:
        owner.heartbeat()
        other.heartbeat()
        wait_for(lambda: e.heartbeat_age_s(255) < 1)
        e.set_armed(True, 255)
        for i in range(40):
            other.command(176, 1, i % 3)                # refused each time: someone else owns the robot
        assert wait_for(lambda: e.counters.command_denied_authority >= 40)
        assert owner.wait("STATUSTEXT", timeout_s=5.0, pred=lambda m: "link lost" in m.text)
        texts = [m.text for m in owner.poll(0.5) + owner.received if m.get_type() == "STATUSTEXT"]
        assert sum("refused" in t for t in texts) <= 2
        assert e.counters.statustext_summarised >= 38
    finally:
        owner.close()
        other.close()
        e.stop()


def test_a_text_longer_than_one_message_reaches_the_hud_whole_as_one_line():
    """A fault's text names its joint past the 50th character (e.g. "STOP: PROTECTIVE_STOP: following error moves
    left_arm by up to 5.4 mm (most: left_s1 0.0047)"): the queue sends it in chunks sharing an id, the HUD joins
    them into one line; a short text after it is a line of its own."""
    from pymavlink.dialects.v20 import common

    from groundstation.hud_state import HudState

    text = "STOP: PROTECTIVE_STOP: following error moves left_arm by up to 5.4 mm (most: left_s1 0.0047)"
    q = StatusTextQueue(rate_hz=10.0, burst=5, queue_max=5, now_s=0.0)
    q.put(C.MAV_SEVERITY_CRITICAL, text)
    q.put(C.MAV_SEVERITY_CRITICAL, "e-stop")
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    hud = HudState()
    sent = q.due(0.0)
    assert len(sent) == 3 and sent[0][2] == sent[1][2] != 0 and [s[3] for s in sent[:2]] == [0, 1]
    for sev, raw, tid, seq in sent:
        m = mav.statustext_encode(sev, raw, tid, seq)
        m.pack(mav)   # the header: from the vehicle (system 1)
        hud.update(m, 0.0)
    assert list(hud.statustext) == [f"CRIT: {text}", "CRIT: e-stop"]
