"""Launch tests: real node processes on the sim camera; every topic that exists arrives."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rig.launcher import _load_sim_config, launch
from rig.nodes import node_available
from rig.poses import read_poses
from tests.rig.support import TextSink

pytestmark = pytest.mark.slow


def sim_config(tmp_path, **capture):
    overrides = {"capture": {"source": "sim", "fps": 100.0, "width": 640, "height": 480, **capture},
                 "rig": {"runtime_dir": str(tmp_path / "run"), "restart_backoff_s": 0.2}}
    return _load_sim_config(None, overrides, (320, 180))


def test_sim_runs_every_node_and_every_topic_arrives(tmp_path):
    config = sim_config(tmp_path)
    out = TextSink()
    launcher = launch(config, tmp_path / "session", seconds=4.0, live=True, out=out)
    assert launcher.status == 0, out.text
    s = launcher.summary
    nodes = [n for n in ("capture", "tracker", "animator", "display") if node_available(n)]
    assert s["nodes"] == nodes
    for name in nodes:
        assert s["stages"][name]["counts"]["published"] > 0, name
    session = tmp_path / "session"
    for name in ("config.toml", "version.txt", "summary.json", "latency.json", "stats.jsonl", "logs/capture.log"):
        assert (session / name).exists(), name
    if "tracker" in nodes:
        poses = read_poses(session / "poses.csv")
        assert len(poses) > 100 and poses.found.any()
        # the run started only when the tracker listened: the first frame it received was frame 0
        # (it may skip some while it warms up, but those are counted, not lost before it joined)
        assert s["stages"]["tracker"]["figures"]["first_seq"] == 0
    if "display" in nodes:
        assert "end_to_end" in s["latency_ms"] and s["latency_ms"]["end_to_end"]["n"] > 50
        assert len((session / "shown.csv").read_text().splitlines()) > 50
    stop_s = s["stop_s"]
    assert max(stop_s.values()) < 2.0  # every node out within 2 s of SIGTERM
    assert "latency end_to_end" in out.text or "display" not in nodes
    # the achieved rate counts the frames over the exposures they span: never more than the 100 fps
    # configured (the run's wall time, which starts when the launcher has seen every node ready,
    # overstated it by a few per cent)
    assert 90.0 <= s["camera_fps_achieved"] <= 100.5, s["camera_fps_achieved"]


def test_sim_command_line_exits_cleanly_on_sigint(tmp_path):
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--size", "320x240", "--fps", "50", "--sessions", str(tmp_path / "s"),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    deadline = time.monotonic() + 90
    for line in proc.stdout:
        lines.append(line)
        if "rig up" in line or time.monotonic() > deadline:
            break
    assert any("rig up" in l for l in lines), "".join(lines)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, "".join(lines) + rest
    assert time.monotonic() - t0 < 5
    assert "latency" in rest and "published" in rest
    summary = json.loads(next((tmp_path / "s").iterdir()).joinpath("summary.json").read_text())
    assert summary["stages"]["capture"]["counts"]["published"] > 0


def test_dead_node_past_restart_limit_stops_the_rig_naming_it(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[capture]\nsource = "file"\nfile = "/nonexistent/clip.mkv"\n'
                   f'[rig]\nnodes = ["capture"]\nrestart_limit = 0\nruntime_dir = "{tmp_path / "run"}"\n')
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--config", str(bad), "--sessions", str(tmp_path / "s"), "--quiet"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "capture" in proc.stderr and "/nonexistent/clip.mkv" in proc.stderr + proc.stdout


def test_status_and_control_reach_a_running_rig(tmp_path, capsys):
    """`vfish status --once` shows every node up; `vfish control behaviour` lands in the session's control.csv."""
    import threading

    from rig.cli import main as vfish
    from rig.launcher import Launcher

    config = sim_config(tmp_path)
    cfg_file = tmp_path / "rig.toml"
    cfg_file.write_text(config.to_toml())
    launcher = Launcher(config, tmp_path / "session", seconds=0, live=False, out=TextSink())
    launcher.start()
    runner = threading.Thread(target=launcher.run)
    runner.start()
    try:
        assert vfish(["status", "--config", str(cfg_file), "--once", "--wait", "3"]) == 0
        table = capsys.readouterr().out
        for name in launcher.nodes:
            assert any(line.startswith(name) and " up " in line for line in table.splitlines()), table
        if "animator" in launcher.nodes:
            assert vfish(["control", "behaviour", "hover", "--config", str(cfg_file)]) == 0
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and launcher.stats.get("animator", {}).get("figures", {}).get("behaviour") != "hover":
                time.sleep(0.05)
            assert launcher.stats["animator"]["figures"]["behaviour"] == "hover"
    finally:
        launcher.request_stop()
        runner.join(10)
        launcher.finish(launcher.stop())
        launcher.close()
    if "animator" in launcher.nodes:
        assert "behaviour" in (tmp_path / "session" / "control.csv").read_text()


def test_sim_with_the_simulated_trigger_box_stamps_exposures_from_pulses(tmp_path):
    config = sim_config(tmp_path, trigger="sim")
    launcher = launch(config, tmp_path / "session", seconds=4.0, live=False, out=TextSink())
    assert launcher.status == 0
    cap = launcher.summary["stages"]["capture"]
    trig = cap["figures"]["trigger"]
    assert trig["paired"] > 100 and trig["missed_pulses"] == 0
    assert cap["figures"]["trigger_clock"]["ok"]
    # exposure (from the pulse, through the box's clock fit) precedes capture by the render time
    lat = launcher.latency.array("capture")
    assert lat.size > 100 and (lat > 0).mean() > 0.95 and float(np.median(lat)) < 50
