"""The tracker node, run in a thread of this process, fed by a test publisher."""

import threading

import numpy as np
import pytest

from rig import wire
from rig.config import ConfigError, load_config
from rig.nodes import check_nodes
from tests.rig.support import wait_for
from tracker.node import TrackerNode


def _config(tmp_path, catch_up):
    return load_config(None, {"rig": {"runtime_dir": str(tmp_path), "ready_timeout_s": 5.0, "hwm": 2, "nodes": ["capture", "tracker"],
                                      "catch_up_frames": catch_up}})


def _burst_then_track(tmp_path, catch_up, n=12):
    """Publish ``n`` frames while the node is not yet reading, then run it until it has accounted for
    all of them. Returns the frames of the poses received, and the node's processed and skipped counts."""
    config = _config(tmp_path, catch_up)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    poses = wire.NewestSubscriber([config.rig.endpoint("tracker")], ["pose"], hwm=100)
    thread = None
    try:
        assert frames.wait_for_subscribers("frame", 1, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        pixels = np.full((48, 64), 200, np.uint8)
        fields = {"shape": [48, 64], "dtype": "uint8", "trigger": -1, "source": "test"}
        for i in range(n):
            frames.publish("frame", fields, frame=i, t={"captured": wire.now_ns()}, pixels=pixels)
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        got = []
        counts = node.runtime.counts
        assert wait_for(lambda: got.extend(m.frame for m in poses.receive_all(20)) is None
                        and counts["processed"] + node.runtime.input.skipped() == n and got[-1:] == [n - 1], 20)
        return got, counts["processed"], node.runtime.input.skipped()
    finally:
        stop.set()
        if thread is not None:
            thread.join(5)
        node.close()
        poses.close()
        frames.close()


def test_a_burst_of_frames_is_tracked_in_order_with_nothing_skipped(tmp_path):
    # [rig] hwm is 2, but the node's queues hold catch_up_frames (16): all 12 wait and are tracked
    got, processed, skipped = _burst_then_track(tmp_path, catch_up=16)
    assert got == list(range(12)) and (processed, skipped) == (12, 0)



def test_the_node_refuses_the_offline_mog2_option_as_a_config_error(tmp_path):
    """Unprimed (no frames sampled across a video), MOG2 found the sim fish in 53 of 300 frames at 640x512:
    the node refuses it at start, and vfish config check / vfish sim say so before anything starts."""
    mog2 = load_config(None, {"rig": {"runtime_dir": str(tmp_path), "nodes": ["capture", "tracker"]},
                              "tracker": {"background": "mog2"}})
    with pytest.raises(ConfigError, match='background: "mog2" is for vfish track only'):
        TrackerNode(mog2, stop=threading.Event(), install_signals=False)
    with pytest.raises(ConfigError, match='"mog2" is for vfish track only'):
        check_nodes(mog2)
    TrackerNode(_config(tmp_path, 4), stop=threading.Event(), install_signals=False).close()
