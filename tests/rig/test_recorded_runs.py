"""Recordings of real ``vfish sim --record`` runs, read back by the one reader and tracked (issue 20):
every published frame is kept, a SIGKILLed capture node leaves its recording readable to its last
complete frame, and ``vfish track`` gives each frame its recorded exposure time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rig.config import load_config
from rig.poses import read_poses
from rig.recording import read_csv, segments
from rig.video import VideoReader
from tests.rig.support import wait_for

ROOT = Path(__file__).resolve().parents[2]
SIZE, FPS = (640, 480), 50.0  # [record] at its defaults otherwise: roi mode, 320 px crops, codec auto


def rig_config(tmp_path, nodes):
    path = tmp_path / "rig.toml"
    path.write_text(f'[rig]\nnodes = {nodes!r}\nruntime_dir = "{tmp_path / "run"}"\nrestart_backoff_s = 0.1\n'
                    '[record]\nmin_free_mb = 0\n'.replace("'", '"'))
    return path


def sim_command(config, session, seconds):
    return [sys.executable, "-m", "rig.cli", "sim", "--config", str(config), "--record", str(session), "--seconds", str(seconds),
            "--size", f"{SIZE[0]}x{SIZE[1]}", "--fps", f"{FPS:g}", "--quiet"]


def camera_of(session):
    from sim.camera import SimCamera

    conf = load_config(session / "config.toml")
    return SimCamera(width=SIZE[0], height=SIZE[1], fps=FPS, seed=conf.capture.seed, fish=conf.fish, sim=conf.sim)


def rows_of(folder):
    return np.concatenate([read_csv(s.with_suffix(".csv")) for s in segments(folder)])


def check_bit_exact(folder, camera):
    """Every frame the reader gives back: its CSV row, and its pixels (a crop over the crop) as rendered."""
    n = 0
    with VideoReader(folder) as reader:
        for f in reader:
            assert f.pixels is not None and f.stamp is not None, (f.index, f.error)
            want = camera.render(f.stamp[1])
            x, y, w, h = f.roi if f.roi is not None else (0, 0, SIZE[0], SIZE[1])
            assert np.array_equal(f.pixels[y:y + h, x:x + w], want[y:y + h, x:x + w]), f.stamp
            n += 1
    return n


def check_tracked_times(source, rows, tmp_path):
    """``vfish track`` on a recording: a row per recorded frame (``rows``, its CSV's), with its camera
    frame, epoch and exposure time."""
    out = tmp_path / "tracked.csv"
    run = subprocess.run([sys.executable, "-m", "rig.cli", "track", str(source), "-o", str(out), "--no-progress"],
                         check=False, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    poses = read_poses(out)
    np.testing.assert_array_equal(poses.frame, rows[:, 1])
    np.testing.assert_array_equal(poses.epoch, rows[:, 0])
    np.testing.assert_allclose(poses.t_s, (rows[:, 3] - rows[0, 3]) / 1e9, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_vfish_sim_record_keeps_every_published_frame_and_track_uses_their_exposure_times(tmp_path):
    config = rig_config(tmp_path, ["capture", "tracker"])
    session = tmp_path / "session"
    run = subprocess.run(sim_command(config, session, 4), check=False, capture_output=True, text=True, timeout=300, cwd=ROOT)
    # a tracker slow to stop on a loaded machine is another test's subject: capture and its recording are this one's
    assert run.returncode == 0 or "node tracker had to be killed while stopping" in run.stderr, run.stderr
    recording = session / "recording"
    rows = rows_of(recording)
    published = read_poses(session / "poses.csv")  # the frames capture published, as the tracker logged them
    published = set(zip(published.epoch.tolist(), published.frame.tolist()))
    recorded = set(zip(rows[:, 0].tolist(), rows[:, 1].tolist()))
    assert len(recorded) == len(rows) >= FPS
    assert published <= recorded, sorted(published - recorded)[:10]
    with VideoReader(recording) as reader:
        assert reader.mode == "roi"
    assert check_bit_exact(recording, camera_of(session)) == len(rows)  # every row read back
    check_tracked_times(recording, rows, tmp_path)


def node_pid(parent: int, name: str):
    """The pid of node ``name`` (``python -m rig.nodes NAME``) among ``parent``'s children, or None."""
    children = []
    for task in Path(f"/proc/{parent}/task").glob("*"):  # the launcher starts nodes from a thread of its own
        try:
            children += (task / "children").read_text().split()
        except OSError:
            continue
    for pid in children:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"rig.nodes" in argv and name.encode() in argv:
            return int(pid)
    return None


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="finds the capture node through /proc")
def test_a_sigkilled_capture_node_leaves_its_recording_readable_to_its_last_complete_frame(tmp_path):
    config = rig_config(tmp_path, ["capture"])
    session = tmp_path / "session"
    log = (tmp_path / "sim.log").open("w")
    proc = subprocess.Popen(sim_command(config, session, 300), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    recording = session / "recording"
    first_csv = recording / "video_0000.csv"
    try:
        assert wait_for(lambda: first_csv.exists() and len(read_csv(first_csv)) >= 100, 120), "no frames recorded"
        pid = node_pid(proc.pid, "capture")
        assert pid is not None, (tmp_path / "sim.log").read_text()
        os.kill(pid, signal.SIGKILL)
        # the launcher restarts it: a new segment in a new epoch, after the killed one
        assert wait_for(lambda: (recording / "video_0001.csv").exists(), 120), "capture did not come back"
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
        log.close()
    killed = recording / "video_0000.mkv"
    rows = read_csv(first_csv)
    camera = camera_of(session)
    with VideoReader(killed) as reader:
        got = [f for f in reader]
    assert all(f.pixels is not None for f in got)
    stamps = [f.stamp for f in got]
    assert stamps == [tuple(int(v) for v in r[:5]) for r in rows[:len(got)]]  # a prefix of the CSV, in order
    # lost at most what was in flight: the Matroska cluster being muxed (0.2 s) and the writer's queue
    # (0.5 s), with slack for a loaded machine
    assert len(rows) >= 100 and len(got) > 0 and len(rows) - len(got) <= 1.5 * FPS
    assert check_bit_exact(killed, camera) == len(got)
    check_tracked_times(killed, rows[:len(got)], tmp_path)
