"""The console node on its own: `vfish console` serves and stops, a busy port is one line, and the
state it sends holds no NaN."""

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from console.node import finite, zones_px
from tests.rig.support import wait_for


def test_finite_makes_nan_null():
    assert finite({"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": "x", "e": 2}) == \
        {"a": None, "b": [1.0, None, {"c": None}], "d": "x", "e": 2}


def test_zones_of_a_running_trial():
    trial = {"phase": "choice", "zones": {"left": {"px": [[0, 0], [10, 0], [10, 10]]}, "none": {"px": []}, "bad": 3}}
    assert zones_px(trial) == [("left", [[0, 0], [10, 0], [10, 10]])]
    assert zones_px(None) == [] and zones_px({"phase": ""}) == []


def config_file(tmp_path, port):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\nstate_dir = "{tmp_path / "state"}"\n[console]\nport = {port}\n')
    return cfg


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vfish(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "rig.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(Path.cwd())}, **kw)


def test_a_busy_port_is_one_line(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = vfish("console", "--config", str(config_file(tmp_path, 1)), "--port", str(port))
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 78
    assert err.strip().splitlines()[-1] == (f"console: error: [console] port {port} on 127.0.0.1 is in use "
                                            "(another console? set [console] port or pass --port)")
    assert "Traceback" not in err and out == ""


@pytest.mark.slow
def test_vfish_console_serves_with_its_token_and_stops_on_sigterm(tmp_path):
    port = free_port()
    proc = vfish("console", "--config", str(config_file(tmp_path, port)))
    lines = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        assert wait_for(lambda: lines or proc.poll() is not None, 60, 0.05), proc.stderr.read()
        token = (tmp_path / "state" / "console.token").read_text().strip()
        assert lines[0].strip() == f"console: http://127.0.0.1:{port}/?token={token}"
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=10)
        assert err.value.code == 401
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state?token={token}", timeout=10) as r:
            assert r.status == 200 and b'"nodes"' in r.read()  # no rig runs: every node's panel is down
    finally:
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(10)
    assert code == 0 and time.monotonic() - t0 < 2.0
