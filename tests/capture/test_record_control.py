"""``vfish control record start [DIR] | stop``: the capture node starts and stops its recorder on command,
with the checks of a start at launch, and answers on the control topic."""

from __future__ import annotations

import subprocess
import sys
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from capture.node import CaptureNode
from capture.source import CapturedFrame, FrameSource
from rig.config import load_config
from rig.recording import read_csv, segments
from tests.rig.support import wait_for


class CountingSource(FrameSource):
    """Frames 0, 1, 2, ... of 16x20 pixels, ``fps`` a second (not paced)."""

    name = "counting"

    def __init__(self, fps=50.0):
        self.shape, self.fps, self.i = (16, 20), float(fps), 0

    def open(self):
        pass

    def read(self):
        px = np.full(self.shape, self.i % 256, np.uint8)
        t = 10**12 + self.i * 20_000_000
        f = CapturedFrame(px, self.i, t, t + 5, trigger=-1)
        self.i += 1
        return f


def command(node, action, **args):
    """Hand ``record ACTION`` to the node as its control subscriber would; step the camera until the
    node answers; returns (accepted, reason)."""
    answers = []
    node.runtime.answer = lambda request, ok, reason: answers.append((request["id"], ok, reason))
    msg = SimpleNamespace(header={"command": "record", "target": "capture", "id": action, "args": {"action": action, **args}})
    node.runtime.handle_control(msg)
    assert wait_for(lambda: node.step() or answers, 20)
    assert answers[0][0] == action and len(answers) == 1
    return answers[0][1:]


def node_for(tmp_path, source=None, **record):
    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run")},
                                "record": {"dir": str(tmp_path / "rec"), "mode": "full", "codec": "ffv1", "min_free_mb": 0, **record}})
    node = CaptureNode(config, install_signals=False, source=source or CountingSource())
    node.open()
    return node


def test_record_start_and_stop_on_command_record_every_frame_between(tmp_path):
    node = node_for(tmp_path)
    try:
        assert command(node, "stop") == (False, "not recording")
        for _ in range(5):
            node.step()
        ok, said = command(node, "start")
        assert ok and said.startswith(f"recording to {tmp_path / 'rec'} (ffv1, full;"), said
        first = node.source.i - 1  # from the frame of the step that answered on, every frame is recorded
        ok, said = command(node, "start")
        assert not ok and said == f"already recording to {tmp_path / 'rec'} (record stop first)"
        for _ in range(30):
            node.step()
        last = node.source.i - 1
        ok, said = command(node, "stop")
        n = last - first + 1
        assert ok and said == f"recording closed: {n} frames written, 0 dropped, in {tmp_path / 'rec'}", said
        for _ in range(5):  # stopped: nothing more goes to the files
            node.step()
    finally:
        node.close()
    (segment,) = segments(tmp_path / "rec")
    rows = read_csv(segment.with_suffix(".csv"))
    np.testing.assert_array_equal(rows[:, 1], np.arange(first, last + 1))
    from capture.recorder import read_video

    frames = list(read_video(segment))
    assert len(frames) == n and all(int(f[0, 0]) == i % 256 for f, i in zip(frames, range(first, last + 1)))


def test_a_record_start_is_refused_in_one_line_where_the_disk_or_the_machine_cannot_hold_it(tmp_path):
    node = node_for(tmp_path, min_free_mb=10_000_000)
    try:
        ok, said = command(node, "start")  # a frame comes first: the node needs one to measure
        assert not ok and said == "no camera frame yet: start the recording once the camera runs"
        node.step()
        ok, said = command(node, "start")
        assert not ok and "\n" not in said and said.endswith("MB free, below [record] min_free_mb = 10000000"), said
        assert node.recorder is None
    finally:
        node.close()
    fast = node_for(tmp_path, source=CountingSource(fps=1e6))  # a camera no encoder here holds
    try:
        fast.step()
        ok, said = command(fast, "start", dir=str(tmp_path / "other"))
        assert not ok and "\n" not in said
        assert said.startswith("recording 20x16 at 1e+06 fps cannot keep up on this machine: FFV1 (full) holds"), said
    finally:
        fast.close()


def follow(stream) -> list:
    lines = []
    threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")), daemon=True).start()
    return lines


def vfish(*args):
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.slow
def test_vfish_control_record_start_and_stop_in_a_running_sim(tmp_path):
    """A real rig (``vfish sim``, no recording at its start): ``vfish control record start`` records into
    the session's ``recording/``, ``record stop`` answers once the files are complete (every frame in
    between, in the CSV and the video), and ``record start DIR`` records into DIR."""
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nnodes = ["capture"]\nruntime_dir = "{tmp_path / "run"}"\n'
                      '[capture]\nsource = "sim"\nwidth = 160\nheight = 120\nfps = 50.0\n[record]\nmin_free_mb = 0\n')
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--config", str(config), "--quiet", "--sessions", str(tmp_path / "s")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = follow(proc.stdout)
    try:
        assert wait_for(lambda: any("rig up" in line for line in lines), 90), "".join(lines)
        (session,) = (tmp_path / "s").iterdir()
        recording = session / "recording"

        def rows(folder):
            return sum(len(read_csv(s.with_suffix(".csv"))) for s in segments(folder))

        stop = vfish("control", "record", "stop", "--config", str(config))
        assert stop.returncode == 2 and "record stop: refused by capture: not recording" in stop.stderr, stop.stderr
        start = vfish("control", "record", "start", "--config", str(config))
        assert start.returncode == 0 and f"record start: accepted by capture: recording to {recording} (" in start.stdout, start
        assert wait_for(lambda: rows(recording) >= 50, 60)
        stop = vfish("control", "record", "stop", "--config", str(config))
        assert stop.returncode == 0 and "record stop: accepted by capture: recording closed:" in stop.stdout, stop
        written = int(stop.stdout.split("recording closed: ")[1].split()[0])
        (segment,) = segments(recording)  # complete when the answer came
        csv = read_csv(segment.with_suffix(".csv"))
        assert len(csv) == written and "0 dropped" in stop.stdout
        from rig.video import VideoReader

        with VideoReader(segment) as reader:
            assert sum(1 for f in reader if f.pixels is not None) == written
        other = tmp_path / "other"
        start = vfish("control", "record", "start", str(other), "--config", str(config))
        assert start.returncode == 0 and f"recording to {other} (" in start.stdout, start
        assert wait_for(lambda: rows(other) >= 10, 60)
        stop = vfish("control", "record", "stop", "--config", str(config))
        assert stop.returncode == 0, stop
        assert rows(other) == int(stop.stdout.split("recording closed: ")[1].split()[0])
    finally:
        proc.terminate()
        proc.wait(20)
    assert proc.returncode == 0, "".join(lines)
    from rig.poses import read_poses

    published = read_poses(session / "poses.csv")  # a row per frame the camera published
    between = published.frame[(published.frame >= csv[0, 1]) & (published.frame <= csv[-1, 1])]
    np.testing.assert_array_equal(csv[:, 1], between)  # every frame published between start and stop is recorded


class RestartingSource(CountingSource):
    """A CountingSource that starts again from frame 0 at each open, and counts its opens."""

    def __init__(self):
        super().__init__()
        self.opens = 0

    def open(self):
        self.opens += 1
        self.i = 0


def test_a_recording_at_launch_is_measured_before_the_run_starts(tmp_path):
    # [record] enabled: the recorder is measured on a frame read at open, and the camera starts again,
    # so the measurement does not hold up the run's first exposures (a free-running camera drops them)
    source = RestartingSource()
    node = node_for(tmp_path, source, enabled=True)
    try:
        assert source.opens == 2 and node.recorder is not None  # measured, then the camera started again
        published = []
        node.runtime.publish = lambda topic, fields, frame, t, **kw: published.append(frame)
        node.write_ring = lambda pixels, announce=None: announce(0, 2) if announce else (0, 2)
        for _ in range(5):
            node.step()
        assert published == [0, 1, 2, 3, 4]  # the sample was not published: the run's frame 0 is the camera's
    finally:
        node.close()
    rows = np.concatenate([read_csv(s.with_suffix(".csv")) for s in segments(tmp_path / "rec")])
    assert rows[:, 1].tolist() == [0, 1, 2, 3, 4]  # every published frame recorded, and only those
