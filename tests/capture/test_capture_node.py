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
        pass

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
