"""Launch tests: real node processes on the sim camera; every topic that exists arrives."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rig.launch_cli import load_sim_config
from rig.launcher import launch
from rig.node import nodes_in_run
from rig.nodes import node_available
from rig.poses import read_poses
from tests.rig.support import TextSink, wait_for

pytestmark = pytest.mark.slow


def follow(stream) -> list:
    """The lines of ``stream`` as they arrive, read by a thread (a test waits on them with a deadline
    even when nothing more comes)."""
    lines = []

    def read():
        for line in stream:
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    return lines


def children_of(pid: int) -> list[int]:
    """Processes whose parent is ``pid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def running(pid: int) -> bool:
    """The process exists and has not exited (a zombie that nobody reaped has)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def sim_config(tmp_path, **capture):
    overrides = {"capture": {"source": "sim", "fps": 100.0, "width": 640, "height": 480, **capture},
                 "rig": {"runtime_dir": str(tmp_path / "run"), "restart_backoff_s": 0.2}}
    return load_sim_config(None, overrides, (320, 180))


def test_sim_runs_every_node_and_every_topic_arrives(tmp_path):
    config = sim_config(tmp_path)
    out = TextSink()
    launcher = launch(config, tmp_path / "session", seconds=4.0, live=True, out=out)
    assert launcher.status == 0, out.text
    s = launcher.summary
    nodes = [n for n in nodes_in_run(config) if node_available(n)]  # display.NAME: one node per display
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
    # overstated it by a few per cent); how close to 100 it gets is the machine's speed, for the benches
    assert 0.0 < s["camera_fps_achieved"] <= 100.5, s["camera_fps_achieved"]


def test_sim_command_line_exits_cleanly_on_sigint(tmp_path):
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--size", "320x240", "--fps", "50", "--sessions", str(tmp_path / "s"),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = follow(proc.stdout)
    try:
        assert wait_for(lambda: any("rig up" in l for l in lines), 90), "".join(lines)  # fails on time, output or not
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    finally:
        proc.kill()
    rest = "".join(lines)
    assert proc.returncode == 0, rest
    assert time.monotonic() - t0 < 5
    assert wait_for(lambda: "latency" in "".join(lines) and "published" in "".join(lines), 10), "".join(lines)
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
            while time.monotonic() < deadline and launcher.stats.get("animator", {}).get("figures", {}).get("behaviour.main") != "hover":
                time.sleep(0.05)
            assert launcher.stats["animator"]["figures"]["behaviour.main"] == "hover"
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


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGKILL])
def test_nodes_do_not_outlive_the_launcher(tmp_path, sig):
    """SIGHUP (the terminal closed) stops the rig like SIGTERM; a launcher killed outright takes its
    nodes with it (they get SIGTERM from the kernel)."""
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nnodes = ["capture"]\nruntime_dir = "{tmp_path / "run"}"\n'
                      '[capture]\nsource = "sim"\nwidth = 160\nheight = 120\nfps = 20.0\n')
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--config", str(config), "--quiet", "--sessions", str(tmp_path / "s")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = follow(proc.stdout)
    nodes = []
    try:
        assert wait_for(lambda: any("rig up" in l for l in lines), 90), "".join(lines)
        nodes = children_of(proc.pid)
        assert nodes and all(running(pid) for pid in nodes)
        proc.send_signal(sig)
        proc.wait(20)
        assert wait_for(lambda: not any(running(pid) for pid in nodes), 20), [Path(f"/proc/{p}/cmdline").read_bytes() for p in nodes if running(p)]
    finally:
        proc.kill()
        for pid in nodes:  # only what this test started
            if running(pid):
                os.kill(pid, signal.SIGKILL)
    if sig == signal.SIGHUP:
        assert proc.returncode == 0, "".join(lines)
        summary = json.loads(next((tmp_path / "s").iterdir()).joinpath("summary.json").read_text())
        assert summary["exit_codes"] == {"capture": 0}


def test_a_file_source_at_its_end_ends_the_run_with_status_0(tmp_path):
    """The clip ends: the capture node exits 0, which ends the run (not a crash: no restart, no
    failure); the other nodes are stopped as usual."""
    import cv2

    clip = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), 30, (160, 120), False)
    for i in range(15):
        frame = np.full((120, 160), 200, np.uint8)
        cv2.circle(frame, (20 + 8 * i, 60), 8, 30, -1)
        w.write(frame)
    w.release()
    nodes = ["capture", "tracker"] if node_available("tracker") else ["capture"]
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nnodes = {json.dumps(nodes)}\nruntime_dir = "{tmp_path / "run"}"\nrestart_limit = 2\nrestart_backoff_s = 0.1\n'
                      f'[capture]\nsource = "file"\nfile = "{clip}"\nloop = false\n')
    run = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--config", str(config), "--quiet", "--sessions", str(tmp_path / "s")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "node capture ended (exit status 0" in run.stdout and "restarting" not in run.stdout, run.stdout
    summary = json.loads(next((tmp_path / "s").iterdir()).joinpath("summary.json").read_text())
    assert summary["ended_by"] == "capture" and summary["exit_codes"] == {n: 0 for n in nodes}
    assert summary["stages"]["capture"]["counts"]["published"] == 15
