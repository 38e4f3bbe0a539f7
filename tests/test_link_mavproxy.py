"""Stock MAVProxy (PyPI) connects to the endpoint, lists and sets parameters (skipped if not installed)."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import make_endpoint, wait_for  # noqa: E402

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy not installed (pip install MAVProxy)")
def test_mavproxy_connects_lists_and_sets_parameters(tmp_path):
    out_params = []
    e = make_endpoint(tmp_path)
    e.packet_hook = lambda d, msg, raw, sig: out_params.append(msg) if (
        d == "out" and msg.get_type() == "PARAM_VALUE") else None
    e.start()
    env = dict(os.environ, MAVLINK20="1")
    proc = subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master=udpout:127.0.0.1:{e.local_address[1]}",
         f"--state-basedir={tmp_path}", "--nodtr"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
        cwd=tmp_path)
    try:
        assert wait_for(lambda: len(out_params) >= len(e.params), timeout_s=30)
        time.sleep(0.5)
        proc.stdin.write("param show BTN9_FN\nparam set BTN15_FN 4\n")
        proc.stdin.flush()
        assert wait_for(lambda: e.params.get("BTN15_FN") == 4, timeout_s=10)
        out, _ = proc.communicate("quit\n", timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        e.stop()
    assert f"Received {len(e.params)} parameters" in out
    assert "BTN9_FN" in out


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy not installed (pip install MAVProxy)")
def test_mavproxy_with_a_signing_passphrase_lists_and_sets_parameters(tmp_path):
    """MAVProxy's ~/.mavproxy/signing.keys passphrase (key = SHA-256 of it) and the robot's "passphrase:"
    key file agree: MAVProxy talks signed, the robot accepts it and signs its replies."""
    passphrase = "teleop-secret-13"
    key_file = tmp_path / "robot.key"
    key_file.write_text(f"passphrase:{passphrase}\n")
    key_file.chmod(0o600)
    signing, out_params = [], []
    e = make_endpoint(tmp_path, signing_key_file=str(key_file))

    def hook(d, msg, raw, sig):
        if d == "in":
            signing.append(sig)
        elif msg.get_type() == "PARAM_VALUE":
            out_params.append(msg)

    e.packet_hook = hook
    e.start()
    url = f"udpout:127.0.0.1:{e.local_address[1]}"
    (tmp_path / ".mavproxy").mkdir()
    (tmp_path / ".mavproxy" / "signing.keys").write_text(f"{url} {passphrase}\n")
    env = dict(os.environ, MAVLINK20="1", HOME=str(tmp_path))
    proc = subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master={url}", f"--state-basedir={tmp_path}", "--nodtr"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path)
    try:
        assert wait_for(lambda: len(out_params) >= len(e.params), timeout_s=30)
        time.sleep(0.5)
        proc.stdin.write("param set BTN15_FN 4\n")
        proc.stdin.flush()
        assert wait_for(lambda: e.params.get("BTN15_FN") == 4, timeout_s=10)
        out, _ = proc.communicate("quit\n", timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        e.stop()
    assert f"Received {len(e.params)} parameters" in out
    assert signing and set(signing) == {"ok"}, f"MAVProxy's packets: {sorted(set(signing))}"
    assert e.counters.unsigned == 0 and e.counters.bad_signature == 0
