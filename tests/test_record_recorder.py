"""The recorder never blocks or crashes on bad input: drops and rejects are counted and logged in the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.record import topics as T
from onboard.record.config import RecordConfig
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder, RecorderError


def test_full_queue_drops_are_counted_and_logged_as_an_event_in_the_file(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "d.mcap", RecordConfig(queue_size=100)).start()
    results = [rec.write("/events", T.log_event(i, "INFO", "x")) for i in range(50_000)]
    st = rec.close()
    assert results.count(False) == st.dropped > 0
    assert st.dropped_by_topic == {"/events": st.dropped}
    log = read_log(tmp_path / "d.mcap")
    warnings = [m["message"] for _, m in log.topic("/events") if m["level"] == 3]
    assert any("recorder queue full" in w and f"total {st.dropped}" in w for w in warnings)
    assert log.last("/recorder/stats")["dropped"] == st.dropped


def test_written_plus_dropped_accounts_for_every_message(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "a.mcap", RecordConfig(queue_size=100)).start()
    n = 20_000
    ok = sum(rec.write("/events", T.log_event(i, "INFO", "x"), i) for i in range(n))
    st = rec.close()
    log = read_log(tmp_path / "a.mcap")
    data = [m for _, m in log.topic("/events") if m["message"] == "x"]
    assert len(data) == ok and ok + st.dropped == n


def test_bad_input_is_rejected_and_counted_never_a_crash(tmp_path: Path) -> None:
    with Recorder(tmp_path / "b.mcap") as rec:
        assert not rec.write("/no/such/topic", {"a": 1})
        assert not rec.write("/events", "not a dict")  # type: ignore[arg-type]
        assert rec.write("/events", {"timestamp": {"sec": 0, "nsec": 0}, "obj": object()})  # fails in writer
        assert rec.write("/events", {"nan": float("nan")})  # not JSON
        assert rec.write("/setpoints", {"positions": np.arange(3.0), "v": np.float32(1.5)})  # converted
        assert rec.write("/events", T.log_event(5, "INFO", "still alive"), 5)
    st = rec.stats()
    assert st.rejected == 4
    assert any(r.startswith("unknown_topic") for r in st.rejected_by_reason)
    log = read_log(tmp_path / "b.mcap")
    assert log.complete
    assert log.topic("/setpoints")[0][1]["positions"] == [0.0, 1.0, 2.0]
    assert any("rejected" in m["message"] for _, m in log.topic("/events"))
    assert not rec.write("/events", T.log_event(6, "INFO", "after close"))


def test_recorder_cannot_start_twice_and_reports_an_unwritable_path(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "c.mcap").start()
    with pytest.raises(RecorderError, match="already started"):
        rec.start()
    rec.close()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecorderError, match="cannot create log file"):
        Recorder(blocker / "sub" / "x.mcap").start()


def test_default_path_is_logs_utc_timestamp_mcap() -> None:
    assert str(RecordConfig().default_path(0.0)) == "logs/19700101T000000Z.mcap"
