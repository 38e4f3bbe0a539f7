"""A writer process killed with SIGKILL leaves a file readable to its last complete chunk, the loss reported
and bounded (~flush interval); SIGTERM closes the file properly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from onboard.record.info import format_info
from onboard.record.reader import read_log
from onboard.record.tools import main as log_main

REPO = Path(__file__).resolve().parent.parent


def _start_writer(path: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO), MAVLINK20="1")
    p = subprocess.Popen(
        [sys.executable, "-m", "onboard.record.synthetic", str(path), "--realtime", "--duration", "60"],
        stdout=subprocess.PIPE,
        env=env,
        cwd=REPO,
    )
    assert p.stdout.readline().strip() == b"started"
    return p


def test_kill_9_mid_run_leaves_a_readable_prefix_and_the_loss_is_reported(tmp_path: Path, capsys) -> None:
    path = tmp_path / "killed.mcap"
    p = _start_writer(path)
    time.sleep(2.5)
    t_kill_ns = time.time_ns()
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    log = read_log(path)
    assert not log.complete and log.truncation
    states = log.topic("/supervisor/status")
    assert len(states) > 100  # ~2 s of 200 Hz ticks survived
    ticks = [m["tick"] for _, m in states]
    assert ticks == list(range(len(ticks)))  # a gap-free prefix
    lost_s = (t_kill_ns - states[-1][0]) * 1e-9
    print(f"kill -9 loss: {lost_s:.3f} s of data (flush interval 0.25 s)")
    assert lost_s < 1.0
    assert log_main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and "anything later is lost" in out
    assert log_main(["check", str(path)]) == 0  # clean motion: the readable part passes
    assert "log is incomplete" in capsys.readouterr().out


def test_sigterm_closes_the_file_with_summary_and_index(tmp_path: Path) -> None:
    path = tmp_path / "term.mcap"
    p = _start_writer(path)
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    assert p.wait(20) == 0
    log = read_log(path)
    assert log.complete, log.truncation
    assert log.last("/recorder/stats")["final"] is True
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 100 and summary.chunk_indexes


def test_file_cut_mid_chunk_reports_the_torn_chunk_time_span(tmp_path: Path) -> None:
    path = tmp_path / "whole.mcap"
    from onboard.record.config import RecordConfig
    from onboard.record.recorder import Recorder
    from onboard.record.synthetic import write_synthetic_run

    # the recorder stamps its own /recorder/stats with the wall clock; a run on a synthetic clock (2023) must not
    # get one in the middle (a slow host took over a second to write it: a chunk then ended in 2026)
    with Recorder(path, RecordConfig(stats_interval_s=60.0)) as rec:
        write_synthetic_run(rec, duration_s=3.0, t0_ns=1_700_000_000_000_000_000)
    data = path.read_bytes()
    # cut in the middle of a chunk that is not the first: where half the file falls depends on how well each chunk
    # compresses (a cut at len // 2 once fell into a MESSAGE_INDEX record), so walk the records (MCAP spec: 8-byte
    # magic, then opcode u8, length u64 little-endian, body) and pick the chunk that holds the middle or follows it
    chunks, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        if opcode == 0x06:  # CHUNK
            chunks.append((pos, pos + 9 + length))
        pos += 9 + length
    assert len(chunks) >= 2, "a 3 s synthetic run fills more than one chunk"
    start, end = next(((s, e) for s, e in chunks[1:] if e > len(data) // 2), chunks[-1])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: (start + end) // 2])
    log = read_log(cut)
    assert not log.complete and "CHUNK" in log.truncation
    assert log.torn_chunk_span_ns is not None and log.last_chunk_end_ns is not None
    assert log.torn_chunk_span_ns[0] >= log.last_chunk_end_ns
    assert "torn chunk lost" in format_info(log)
