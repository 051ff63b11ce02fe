"""The node runtime and the capture node, run in threads of this process."""

import gc
import threading
import time

import numpy as np
import pytest

from capture.node import CaptureNode
from capture.source import CapturedFrame, EndOfStream, FrameSource, SourceError
from rig import ring, wire
from rig.config import load_config
from rig.config import ConfigError
from rig.node import EXIT_CONFIG, NodeFailure, NodeRuntime, run_node, sd_notify
from tests.rig.support import wait_for


def cfg(tmp_path, **rig):
    return load_config(None, {"rig": {"runtime_dir": str(tmp_path), "ready_timeout_s": 5.0, "stats_interval_s": 0.1, **rig}})


class CountingSource(FrameSource):
    name = "counting"

    def __init__(self, n=50, fail_at=None):
        self.n, self.fail_at, self.i = n, fail_at, 0
        self.shape = (16, 20)

    def open(self):
        pass

    def read(self):
        if self.fail_at is not None and self.i == self.fail_at:
            raise SourceError("/dev/video9 stopped delivering frames")
        if self.i >= self.n:
            raise EndOfStream("done")
        px = np.full(self.shape, self.i % 256, np.uint8)
        t = time.monotonic_ns()
        f = CapturedFrame(px, self.i, t, t)
        self.i += 1
        time.sleep(0.002)
        return f


def test_capture_node_waits_for_its_subscriber_then_publishes_every_frame(tmp_path):
    config = cfg(tmp_path, nodes=["capture", "tracker"])
    stop = threading.Event()
    node = CaptureNode(config, stop=stop, install_signals=False, source=CountingSource(50))
    # the record channel, as the launcher reads it: the live endpoint drops at its high-water mark on a busy machine
    sub = wire.Collector([wire.record_endpoint(config.rig.endpoint("capture"))], ["frame", "stats."])
    got = []
    t = threading.Thread(target=node.run)
    t.start()
    try:
        assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "frame" and m.frame == 49 for m in got))
        frames = [m for m in got if m.kind == "frame"]
        # the node waited for us: the run starts at frame 0 and nothing was lost
        assert [m.frame for m in frames] == list(range(50))
        # the pixels are in the frame ring: the newest frame's slot holds them still
        reader = ring.RingReader(ring.ring_name(tmp_path))
        assert frames[7].pixels is None and reader.read(frames[49].header)[0, 0] == 49
        assert len({m.epoch for m in frames}) == 1 and frames[0].epoch > 0
        assert all("exposure" in m.t and "captured" in m.t for m in frames)
        assert wait_for(lambda: not t.is_alive())  # end of stream stops the node
        node.close()  # publishes the last stats
        assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or any(m.kind == "stats" and m.header["counts"]["published"] >= 50 for m in got))
        stats = [m for m in got if m.kind == "stats"]
        assert stats and stats[-1].header["name"] == "capture" and stats[-1].header["counts"]["published"] >= 50
    finally:
        stop.set()
        t.join(5)
        node.close()
        sub.close()


def test_a_tcp_capture_endpoint_carries_the_pixels_inline(tmp_path):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    config = cfg(tmp_path, nodes=["capture", "tracker"], capture_endpoint=f"tcp://127.0.0.1:{port}")
    node = CaptureNode(config, install_signals=False, source=CountingSource(5))
    sub = wire.Collector([config.rig.endpoint("capture")], ["frame"])
    got = []
    t = threading.Thread(target=node.run)
    t.start()
    try:
        assert wait_for(lambda: got.extend(sub.receive_waiting(20)) or len(got) == 5)
        assert [int(m.pixels[0, 0]) for m in got] == [0, 1, 2, 3, 4] and "slot" not in got[0].header
        assert node.ring is None and not ring.exists(ring.ring_name(tmp_path))
    finally:
        t.join(5)
        node.close()
        sub.close()


def test_the_capture_node_unlinks_its_ring_when_it_closes(tmp_path):
    config = cfg(tmp_path, nodes=["capture"])
    node = CaptureNode(config, install_signals=False, source=CountingSource(3))
    try:
        node.run()  # no downstream in this run: it publishes its 3 frames and ends
        assert ring.exists(ring.ring_name(tmp_path))
    finally:
        node.close()
    assert not ring.exists(ring.ring_name(tmp_path))


def test_frame_queues_are_the_rig_hwm_on_both_sides(tmp_path):
    import zmq

    from tracker.node import TrackerNode

    config = cfg(tmp_path, nodes=["capture", "tracker"], hwm=2)
    capture = CaptureNode(config, install_signals=False, source=CountingSource(5))
    tracker = TrackerNode(config, install_signals=False)
    try:
        assert capture.runtime.publisher._sock.getsockopt(zmq.SNDHWM) == 2
        assert tracker.runtime.input._sock.getsockopt(zmq.RCVHWM) == 2
        assert tracker.runtime.publisher._sock.getsockopt(zmq.SNDHWM) == 2
    finally:
        tracker.close()
        capture.close()


def test_source_failure_ends_the_node_with_one_line(tmp_path):
    config = cfg(tmp_path, nodes=["capture"])
    node = CaptureNode(config, install_signals=False, source=CountingSource(50, fail_at=3))
    try:
        with pytest.raises(NodeFailure, match="camera: /dev/video9 stopped delivering frames"):
            node.run()
    finally:
        node.close()


@pytest.mark.parametrize("error, status", [
    (ConfigError("sim camera: fish_length_px 4000 is too long for a tank of 1152x922 px"), EXIT_CONFIG),
    (NodeFailure("camera: /dev/video9 not found"), 1),
])
@pytest.mark.parametrize("where", ["init", "run"])
def test_run_node_exits_78_for_a_wrong_config_and_1_otherwise(tmp_path, capsys, error, status, where):
    """The launcher and systemd restart a node that exits 1 (a camera may come back), not one that exits 78."""
    config_file = tmp_path / "rig.toml"
    config_file.write_text(f'[rig]\nruntime_dir = "{tmp_path}"\n')

    class Failing:
        """A node that fails."""

        name = "capture"

        def __init__(self, config):
            self.runtime = NodeRuntime(self.name, config, install_signals=False)
            if where == "init":
                self.runtime.close()
                raise error

        def run(self):
            raise error

        def close(self):
            self.runtime.close()

    assert run_node(Failing, ["--config", str(config_file)]) == status
    assert f"capture: error: {error}" in capsys.readouterr().err


def test_run_node_leaves_what_the_node_built_at_its_start_out_of_the_collector(tmp_path):
    """Before its loop runs, what the node built as it started (its runtime, its modules) is frozen out of
    the garbage collector: the interpreter's teardown does not walk it all again after close (a loaded
    tracker spent over 2 s there, and the launcher killed it)."""
    config_file = tmp_path / "rig.toml"
    config_file.write_text(f'[rig]\nruntime_dir = "{tmp_path}"\n')
    seen = {}

    class Node:
        """A node that looks at the collector from its loop."""

        name = "capture"

        def __init__(self, config):
            self.runtime = NodeRuntime(self.name, config, install_signals=False)
            self.state = ["built at start"]  # a list: always tracked by the collector

        def run(self):
            tracked = {id(o) for o in gc.get_objects()}
            seen["runtime"], seen["state"] = id(self.runtime) in tracked, id(self.state) in tracked
            late = ["built in the loop"]
            seen["late"] = any(o is late for o in gc.get_objects())

        def close(self):
            self.runtime.close()

    try:
        assert run_node(Node, ["--config", str(config_file)]) == 0
    finally:
        gc.unfreeze()  # the test process's own objects go back to the collector
    assert seen == {"runtime": False, "state": False, "late": True}


@pytest.mark.parametrize("node, section", [
    ("animator.node:AnimatorNode", '[animator]\nmotion_file = "/nonexistent/motion.json"\n'),
    ("display.node:DisplayNode", '[display]\nmode = "headless"\ntexture = "/nonexistent/molly.png"\n'),
    ("tracker.node:TrackerNode", '[tracker]\nbackground = "mog2"\n'),
    ("capture.node:CaptureNode", '[capture]\nsource = "sim"\n[sim]\nfish_length_px = 4000\n'),
])
def test_the_real_nodes_exit_78_on_a_config_they_cannot_work_with(tmp_path, capsys, node, section):
    import importlib

    module, _, cls = node.partition(":")
    config_file = tmp_path / "rig.toml"
    config_file.write_text(f'[rig]\nruntime_dir = "{tmp_path}"\nready_timeout_s = 2.0\n' + section)
    assert run_node(getattr(importlib.import_module(module), cls), ["--config", str(config_file)]) == EXIT_CONFIG
    # the capture node finds it when it opens its camera, after waiting for its subscriber (a warning)
    err = capsys.readouterr().err.strip().splitlines()
    assert err and (": error: [" in err[-1] or ": error: sim camera:" in err[-1]), err
    assert len(err) == (2 if cls == "CaptureNode" else 1) and not any("error" in line for line in err[:-1]), err


def test_node_stops_within_a_second_of_stop(tmp_path):
    config = cfg(tmp_path, nodes=["capture"])
    stop = threading.Event()
    node = CaptureNode(config, stop=stop, install_signals=False, source=CountingSource(10**9))
    t = threading.Thread(target=node.run)
    t.start()
    try:
        assert wait_for(lambda: node.runtime.counts["published"] > 5)
        t0 = time.monotonic()
        stop.set()
        t.join(5)
        assert not t.is_alive() and time.monotonic() - t0 < 1.0
    finally:
        node.close()


def test_runtime_stats_count_skips_and_handle_control(tmp_path):
    config = cfg(tmp_path, nodes=["capture", "tracker"])
    upstream = wire.Publisher(config.rig.endpoint("capture"), hwm=1000)
    rt = NodeRuntime("tracker", config, install_signals=False)
    calls = []
    rt.control_handlers["behaviour"] = lambda name: calls.append(name)
    try:
        assert upstream.wait_for_subscribers("frame", 1, 5)
        px = np.zeros((4, 4), np.uint8)
        fields = {"shape": [4, 4], "dtype": "uint8", "trigger": -1, "source": "t"}
        for i in range(20):
            upstream.publish("frame", fields, i, {}, px)
        assert wait_for(lambda: (m := rt.receive(20)) is not None and m.frame == 19)
        rt.publish_stats()
        assert rt.counts["received"] + rt.counts["skipped"] == 20
        upstream.send_parts([b"frame", b"\x93garbage"])  # a malformed message on the node's socket
        assert wait_for(lambda: rt.receive(20) is None and rt.input.errors == 1)
        upstream.publish("frame", fields, 20, {}, px)  # and the node carries on
        assert wait_for(lambda: (m := rt.receive(20)) is not None and m.frame == 20)
        rt.publish_stats()
        assert rt.counts["errors_wire"] == 1
        assert wire.send_control(config.rig.endpoint("control"), "behaviour", {"name": "court"}, wait_s=5, settle_s=0.05) == 1
        assert wait_for(lambda: rt.housekeeping() or calls == ["court"])
    finally:
        rt.close()
        upstream.close()


def test_sd_notify_reaches_a_listening_socket(tmp_path, monkeypatch):
    import socket

    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    assert sd_notify("READY=1")
    assert s.recv(100) == b"READY=1"
    s.close()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert not sd_notify("READY=1")


def test_disk_full_while_recording_stops_the_recording_loudly_and_the_loop_goes_on(tmp_path, monkeypatch, caplog):
    import capture.recorder as recorder_mod

    free = {"mb": 10_000.0}
    monkeypatch.setattr(recorder_mod, "_disk_free_mb", lambda path: free["mb"])
    config = cfg(tmp_path, nodes=["capture"])
    config = config.replace("record", enabled=True, dir=str(tmp_path / "rec"), codec="raw", min_free_mb=100)
    stop = threading.Event()
    node = CaptureNode(config, stop=stop, install_signals=False, source=CountingSource(10**9))
    node_thread = threading.Thread(target=node.run)
    node_thread.start()
    try:
        assert wait_for(lambda: node.recorder is not None and node.recorder.stats()["written"] > 20)
        free["mb"] = 50.0  # the disk fills up
        assert wait_for(lambda: node.recorder.stats()["error"] != "", timeout=10)
        published = node.runtime.counts["published"]
        assert wait_for(lambda: node.runtime.counts["published"] > published + 20)  # the loop goes on
        assert wait_for(lambda: "RECORDING STOPPED" in caplog.text and "disk nearly full" in caplog.text)
        written = node.recorder.stats()["written"]
    finally:
        stop.set()
        node_thread.join(5)
        node.close()
    from capture.recorder import read_raw

    segments = sorted((tmp_path / "rec").glob("*.raw"))
    assert sum(len(read_raw(s)) for s in segments) == written  # what it had is complete and readable


def test_malformed_control_messages_are_counted_in_stats(tmp_path):
    config = cfg(tmp_path, nodes=["capture", "tracker"])
    rt = NodeRuntime("capture", config, install_signals=False)  # a node with no upstream: only control
    control = wire.Publisher(config.rig.endpoint("control"), hwm=100)
    try:
        assert control.wait_for_subscribers("control.behaviour", 1, 5)
        control.send_parts([b"control.behaviour", b"\xc1garbage"])  # 0xc1: never valid msgpack
        assert wait_for(lambda: rt.housekeeping() or rt.control.errors == 1)
        rt.publish_stats()
        assert rt.counts["errors_wire"] == 1
    finally:
        rt.close()
        control.close()


#: a capture node that fills the queue of a subscriber that never reads with zero-copy frames, closes
#: and exits (ZeroMQ's I/O thread was still writing the frames while the interpreter freed them)
FLOOD_THEN_EXIT = """
import sys
import numpy as np
from rig.config import load_config
from rig.node import NodeRuntime
config = load_config(None, {"rig": {"runtime_dir": sys.argv[1], "nodes": ["capture", "tracker"]}})
rt = NodeRuntime("capture", config, install_signals=False)
assert rt.publisher.wait_for_subscribers("frame", 1, 20)
px = np.zeros((1024, 1280), np.uint8)
fields = {"shape": [1024, 1280], "dtype": "uint8", "trigger": -1, "source": "test"}
for i in range(200):
    rt.publish("frame", fields, i, {}, px)
rt.close()
"""


def test_a_node_exits_cleanly_with_frames_queued_for_a_subscriber_that_stopped_reading(tmp_path):
    import subprocess
    import sys

    config = cfg(tmp_path, nodes=["capture", "tracker"])
    results = []
    for _ in range(4):  # the crash was a race: without the fix most of these runs died of SIGABRT/SIGSEGV
        stalled = wire.NewestSubscriber([config.rig.endpoint("capture")], ["frame"], hwm=16)  # never reads
        try:
            run = subprocess.run([sys.executable, "-c", FLOOD_THEN_EXIT, str(tmp_path)], capture_output=True, text=True, timeout=60)
        finally:
            stalled.close()
        results.append((run.returncode, run.stderr.strip()[-200:]))
    assert results == [(0, "")] * 4
