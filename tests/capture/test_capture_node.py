"""The capture node's recording: a restarted node keeps what the crashed one recorded."""

import logging

import numpy as np
import pytest

from capture.node import CaptureNode
from capture.recorder import read_csv, read_raw, read_video
from capture.source import CapturedFrame, FrameSource
from rig.config import load_config


class PatternSource(FrameSource):
    """``n`` frames, index from 0 (a camera that restarted with its node), pixels ``value`` + index."""

    name = "pattern"

    def __init__(self, n, value):
        self.n, self.value, self.i = n, value, 0
        self.shape, self.fps = (16, 20), 50.0

    def open(self):
        self.i = 0  # a camera starts at its frame 0

    def read(self):
        px = np.full(self.shape, self.value + self.i, np.uint8)
        t = 10**12 + self.i * 20_000_000
        f = CapturedFrame(px, self.i, t, t + 5, trigger=100 + self.i)
        self.i += 1
        return f


def run_node(config, source):
    node = CaptureNode(config, install_signals=False, source=source)
    try:
        node.open()
        for _ in range(source.n):
            node.step()
    finally:
        node.close()
    return node


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_restarted_capture_node_records_after_what_the_first_one_recorded(tmp_path, codec, caplog):
    folder = tmp_path / "recording"
    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run")},
                                "record": {"enabled": True, "dir": str(folder), "codec": codec, "min_free_mb": 0}})
    first = run_node(config, PatternSource(6, value=10))
    with caplog.at_level(logging.WARNING):
        second = run_node(config, PatternSource(4, value=100))  # the launcher restarted the node: same [record] dir
    suffix = ".mkv" if codec == "ffv1" else ".raw"
    assert sorted(p.name for p in folder.iterdir()) == ["video_0000.csv", f"video_0000{suffix}", "video_0001.csv", f"video_0001{suffix}"]
    for name, n, value in [("video_0000", 6, 10), ("video_0001", 4, 100)]:
        video = folder / (name + suffix)
        pixels = [np.array(p) for p in read_raw(video).pixels] if codec == "raw" else list(read_video(video))
        assert [int(p[0, 0]) for p in pixels] == [value + i for i in range(n)]
        assert read_csv(folder / (name + ".csv"))[:, 1:3].tolist() == [[i, 100 + i] for i in range(n)]
    assert first.runtime.figures["record_written"] == 6 and first.runtime.figures["record_first_segment"] == 0
    assert second.runtime.figures["record_written"] == 4 and second.runtime.figures["record_first_segment"] == 1
    assert any("already holds segments" in r.getMessage() and "segment 0001" in r.getMessage() for r in caplog.records)


@pytest.mark.slow
def test_a_capture_node_killed_in_a_running_rig_comes_back_in_a_new_epoch(tmp_path):
    """Real node processes: after the capture node is SIGKILLed and restarted, its frames start at 0
    again in a new epoch; end-to-end samples go on (rig/latency.py took every later frame for an old
    one), and poses.csv never repeats a frame of an epoch."""
    import os
    import signal
    import threading

    from rig.launch_cli import load_sim_config
    from rig.launcher import Launcher
    from rig.nodes import node_available
    from rig.poses import read_poses
    from tests.rig.support import TextSink, wait_for

    if not node_available("tracker"):
        pytest.skip("the tracker node is not in this installation")
    nodes = ["capture", "tracker"]  # end to end then ends at the pose (t.tracked): the frames' chain is what restarts
    config = load_sim_config(None, {"capture": {"source": "sim", "fps": 100.0, "width": 320, "height": 256},
                                    "rig": {"runtime_dir": str(tmp_path / "run"), "restart_backoff_s": 0.1, "nodes": nodes}},
                             (320, 180))
    figure = "end_to_end"
    out = TextSink()
    launcher = Launcher(config, tmp_path / "session", seconds=0, live=False, out=out)
    launcher.start()
    runner = threading.Thread(target=launcher.run)
    runner.start()
    try:
        assert wait_for(lambda: launcher.latency.array(figure).size > 50, 60), out.text
        capture = launcher.procs["capture"]
        old_pid = capture.pid
        os.kill(old_pid, signal.SIGKILL)
        assert wait_for(lambda: capture.pid != old_pid and capture.ready, 60), out.text
        after = launcher.latency.array(figure).size
        assert wait_for(lambda: launcher.latency.array(figure).size > after + 50, 60), out.text
    finally:
        launcher.request_stop()
        runner.join(10)
        launcher.finish(launcher.stop())
        launcher.close()
    poses = read_poses(tmp_path / "session" / "poses.csv")
    epochs = sorted(set(poses.epoch.tolist()))
    assert len(epochs) == 2, epochs
    for epoch in epochs:
        frames = poses.frame[poses.epoch == epoch]
        assert frames.size > 50 and np.unique(frames).size == frames.size, epoch
    assert poses.frame[poses.epoch == epochs[1]].min() < 10  # the restarted camera counted from 0 again


@pytest.mark.slow
def test_sigterm_ends_a_recording_triggered_capture_node_within_1_5_s_with_its_files_complete(tmp_path):
    """ARCHITECTURE.md: SIGTERM stops a node within 1.5 s, capture included, its recorder drained and its
    trigger box closed (the launcher SIGKILLs at 2 s). No read blocks longer than 0.1 s, so the stop is
    seen at once; the recorder and the box close in bounded time."""
    import signal
    import subprocess
    import sys
    import time

    from rig.recording import read_csv, read_raw
    from tests.rig.support import wait_for

    rec = tmp_path / "rec"
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\nnodes = ["capture"]\n'
                      '[capture]\nsource = "sim"\nwidth = 320\nheight = 256\nfps = 100.0\ntrigger = "sim"\n'
                      f'[record]\nenabled = true\ndir = "{rec}"\nmode = "full"\ncodec = "raw"\nallow_drops = true\nmin_free_mb = 0\n')
    proc = subprocess.Popen([sys.executable, "-m", "rig.nodes", "capture", "--config", str(config)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: any(len(read_csv(p)) >= 50 for p in rec.glob("*.csv")) or proc.poll() is not None, 60)
        assert proc.poll() is None, proc.stdout.read()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        took = time.monotonic() - t0
    finally:
        proc.kill()
    out = proc.stdout.read()
    assert proc.returncode == 0, out
    print(f"\ncapture node (sim camera, sim trigger box, raw recording) out {took:.2f} s after SIGTERM (at most 1.5 s)")
    assert took < 1.5, f"stopped in {took:.2f} s\n{out}"
    assert "recording closed" in out
    for segment in sorted(rec.glob("*.raw")):  # every frame the CSV names is in the video, whole
        rows, video = read_csv(segment.with_suffix(".csv")), read_raw(segment)
        assert video.torn_bytes == 0 and len(video) == len(rows) > 0
        np.testing.assert_array_equal(video.records["frame"], rows[:, 1])


def test_the_sim_camera_draws_each_frame_straight_into_its_ring_slot(tmp_path, monkeypatch):
    """No copy in capture: the sim camera renders into the slot it is handed, the message names that
    slot once the frame is in, and a reader gets exactly the frame the camera renders for that index."""
    from rig import ring
    from sim.camera import SimCamera

    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run")},
                                "capture": {"source": "sim", "width": 320, "height": 256, "fps": 100.0, "realtime": False}})

    def no_copy(*args, **kwargs):
        raise AssertionError("a frame was copied into the ring")

    monkeypatch.setattr(ring.FrameRing, "write", no_copy)
    node = CaptureNode(config, install_signals=False)
    published = []
    node.runtime.publish = lambda topic, fields, frame, t, **kw: published.append((frame, fields))
    reader = ring.RingReader(ring.ring_name(config.rig.resolved_runtime_dir()))
    got = []
    try:
        assert node.fills
        node.open()
        for _ in range(15):  # more frames than slots: the ring goes round
            node.step()
            frame, fields = published[-1]
            got.append((frame, reader.read({**fields, "epoch": node.runtime.epoch})))
        camera = SimCamera(width=320, height=256, fps=100.0, seed=config.capture.seed, fish=config.fish, sim=config.sim)
        assert [f for f, _ in got] == list(range(15)) and node.ring.slots < 15
        for frame, pixels in got:
            np.testing.assert_array_equal(pixels, camera.render(frame))
        assert [fields["slot"] for _, fields in published] == [i % node.ring.slots for i in range(15)]
        assert reader.dropped == reader.missing == 0
    finally:
        reader.close()
        node.close()
