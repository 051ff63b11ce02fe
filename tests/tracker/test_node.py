"""The tracker node, run in a thread of this process, fed by a test publisher."""

import threading

import numpy as np
import pytest

from rig import wire
from rig.config import ConfigError, load_config
from rig.nodes import check_nodes
from tests.rig.support import wait_for
from tracker.node import TrackerNode


def _config(tmp_path, **rig):
    return load_config(None, {"rig": {"runtime_dir": str(tmp_path), "ready_timeout_s": 5.0, "hwm": 4, "nodes": ["capture", "tracker"],
                                      **rig}})


def test_frames_that_wait_together_the_node_takes_the_newest_and_counts_the_rest(tmp_path):
    """A burst of frames waiting (the node was held up): it tracks the newest, not a backlog, and counts
    the frames it skipped; the frames that come after are tracked as they come."""
    config = _config(tmp_path)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    poses = wire.Collector([config.rig.endpoint("tracker")], ["pose"])
    probe = wire.Collector([config.rig.endpoint("capture")], ["frame"])
    thread = None
    try:
        assert frames.wait_for_subscribers("frame", 2, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        pixels = np.full((48, 64), 200, np.uint8)
        fields = {"shape": [48, 64], "dtype": "uint8", "trigger": -1, "source": "test"}
        for i in range(3):  # at most hwm wait in the node's queue; ZeroMQ drops what is beyond, counted too
            frames.publish("frame", fields, frame=i, t={"captured": wire.now_ns()}, pixels=pixels, epoch=7)
        # all three have reached the node's socket once a probe subscribed before it has them (one publisher, in order)
        probe_got = []
        assert wait_for(lambda: probe_got.extend(probe.receive_waiting(20)) or len(probe_got) == 3)
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        got = []
        assert wait_for(lambda: got.extend((m.epoch, m.frame) for m in poses.receive_waiting(20)) is None and got, 20)
        assert got == [(7, 2)]
        for i in range(3, 6):  # one at a time, each tracked before the next comes
            frames.publish("frame", fields, frame=i, t={"captured": wire.now_ns()}, pixels=pixels, epoch=7)
            assert wait_for(lambda: got.extend((m.epoch, m.frame) for m in poses.receive_waiting(20)) is None and got[-1] == (7, i), 20)
        assert got == [(7, 2), (7, 3), (7, 4), (7, 5)]
        assert wait_for(lambda: node.runtime.counts["processed"] == 4)  # counted just after the pose went out
        assert node.runtime.input.skipped() == 2
    finally:
        stop.set()
        if thread is not None:
            thread.join(5)
        node.close()
        poses.close()
        probe.close()
        frames.close()


def test_a_frame_whose_ring_slot_was_rewritten_is_dropped_never_tracked_and_the_next_pose_names_it(tmp_path):
    from rig import ring

    config = _config(tmp_path)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    slots = ring.FrameRing(ring.ring_name(tmp_path), 2, (48, 64), np.uint8, epoch=7)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    poses = wire.Collector([config.rig.endpoint("tracker")], ["pose"])
    thread = threading.Thread(target=node.run, daemon=True)
    try:
        assert frames.wait_for_subscribers("frame", 1, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        thread.start()
        fields = {"shape": [48, 64], "dtype": "uint8", "trigger": -1, "source": "test"}
        written = [slots.write(np.full((48, 64), 200, np.uint8)) for _ in range(3)]  # frame 2 took frame 0's slot
        for frame in (0, 2):
            slot, gen = written[frame]
            frames.publish("frame", {**fields, "slot": slot, "gen": gen}, frame=frame, t={"captured": wire.now_ns()}, epoch=7)
            assert wait_for(lambda: node.runtime.counts.get("dropped", 0) + node.runtime.counts["processed"] > frame // 2, 20)
        got = []
        assert wait_for(lambda: got.extend(poses.receive_waiting(20)) or got, 20)
        assert [(m.frame, m.header.get("dropped_frames")) for m in got] == [(2, [0])]
        assert (node.runtime.counts["dropped"], node.runtime.counts["processed"]) == (1, 1)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(5)
        node.close()
        poses.close()
        frames.close()
        slots.close()


def test_a_slot_rewritten_while_its_frame_is_tracked_in_place_is_dropped_and_its_pose_never_published(tmp_path):
    """The node tracks the frame in its ring slot, without a copy; capture laps the ring while frame 1 is
    being tracked: that pose may be of torn pixels, so it is not published; the frame is counted as
    dropped and the next pose names it."""
    from rig import ring

    config = _config(tmp_path)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    slots = ring.FrameRing(ring.ring_name(tmp_path), 2, (48, 64), np.uint8, epoch=7)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    poses = wire.Collector([config.rig.endpoint("tracker")], ["pose"])
    thread = threading.Thread(target=node.run, daemon=True)
    real_track = node.tracker.track
    seen = []

    def track(pixels, bits=None):
        seen.append(pixels)
        pose = real_track(pixels, bits)
        if len(seen) == 2:  # frame 1: capture writes two frames, the second into its slot
            slots.write(np.full((48, 64), 90, np.uint8))
            slots.write(np.full((48, 64), 90, np.uint8))
        return pose

    node.tracker.track = track
    try:
        assert frames.wait_for_subscribers("frame", 1, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        thread.start()
        fields = {"shape": [48, 64], "dtype": "uint8", "trigger": -1, "source": "test"}
        got = []
        for frame in range(3):
            slot, gen = slots.write(np.full((48, 64), 200, np.uint8))
            frames.publish("frame", {**fields, "slot": slot, "gen": gen}, frame=frame, t={"captured": wire.now_ns()}, epoch=7)
            assert wait_for(lambda: len(seen) == frame + 1 and node.runtime.counts.get("dropped", 0) + node.runtime.counts["processed"] > frame, 20)
        assert wait_for(lambda: got.extend(poses.receive_waiting(20)) or len(got) == 2, 20)
        assert [(m.frame, m.header.get("dropped_frames")) for m in got] == [(0, None), (2, [1])]
        assert (node.runtime.counts["dropped"], node.runtime.counts["processed"]) == (1, 2)
        # in place: what the tracker was given is the slot itself, read-only, not a copy of it
        assert all(not px.flags.writeable and not px.flags.owndata for px in seen)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(5)
        node.close()
        poses.close()
        frames.close()
        slots.close()


def test_a_pose_with_numbers_the_wire_refuses_goes_out_as_not_found_not_finite(tmp_path):
    """The node publishes its poses without checking each number again (every subscriber's decode does):
    a pose the check would refuse (a NaN, a confidence past 1) goes out as not found, reason
    ``not finite``, and the subscriber decodes it."""
    from rig.poses import Pose
    from tracker.node import well_formed

    midline = np.stack([np.linspace(0, 100, 21), np.zeros(21)], axis=1)
    good = Pose(found=True, confidence=0.9, reason="", head=midline[0].copy(), tail=midline[-1].copy(), heading=3.1,
                midline=midline, bones=np.zeros(8), length=100.0, area=900.0)
    bad_midline = midline.copy()
    bad_midline[4, 1] = np.nan
    assert well_formed(good) and well_formed(Pose.lost("no fish"))
    assert not well_formed(Pose(**{**vars(good), "midline": bad_midline}))
    assert not well_formed(Pose(**{**vars(good), "confidence": 1.5})) and not well_formed(Pose(**{**vars(good), "length": np.inf}))

    config = _config(tmp_path)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    node.tracker.track = lambda pixels, bits=None: Pose(**{**vars(good), "midline": bad_midline}) if pixels[0, 0] == 1 else good
    poses = wire.Collector([config.rig.endpoint("tracker")], ["pose"])
    thread = threading.Thread(target=node.run, daemon=True)
    try:
        assert frames.wait_for_subscribers("frame", 1, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        thread.start()
        fields = {"shape": [48, 64], "dtype": "uint8", "trigger": -1, "source": "test"}
        got = []
        for i, value in enumerate((1, 2)):
            frames.publish("frame", fields, frame=i, t={"captured": wire.now_ns()}, pixels=np.full((48, 64), value, np.uint8), epoch=3)
            assert wait_for(lambda: got.extend(poses.receive_waiting(20)) or len(got) == i + 1, 20)
        assert [(m.header["found"], m.header["reason"]) for m in got] == [(False, "not finite"), (True, "")]
        assert got[1].header["midline"][20] == [100.0, 0.0] and poses.errors == 0
    finally:
        stop.set()
        thread.join(5)
        node.close()
        poses.close()
        frames.close()


def _arrays_in(obj, depth=6, seen=None):
    """Every numpy array reachable from ``obj`` through attributes, dicts, lists and tuples."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth < 0:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        yield obj
        return
    if isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple, set)):
        children = list(obj)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith(("tracker", "rig")):
        children = list(vars(obj).values())
    else:
        return
    for child in children:
        yield from _arrays_in(child, depth - 1, seen)


def test_the_tracker_keeps_nothing_of_a_frame_it_tracked_in_place(tmp_path):
    """Tracking in the ring slot is safe only while the tracker holds no view of the pixels after a frame:
    its background model, region of interest and blob are its own arrays. Frames with a drawn fish, read in
    place from a ring, then every array the tracker holds is checked against the ring's memory."""
    import cv2

    from rig import ring
    from tracker.pipeline import Tracker

    config = _config(tmp_path)
    name = ring.ring_name(tmp_path)
    writer = ring.FrameRing(name, 4, (256, 320), np.uint8, epoch=3)
    reader = ring.RingReader(name)
    tracker = Tracker(config.tracker, config.fish)
    views = []
    try:
        for i in range(12):
            px = np.full((256, 320), 200, np.uint8)
            if i >= 3:
                cv2.ellipse(px, (120 + 4 * i, 128), (60, 9), 10, 0, 360, 40, -1)
                cv2.ellipse(px, (62 + 4 * i, 118), (14, 5), 10, 0, 360, 40, -1)
            slot, gen = writer.write(px)
            view = reader.view({"slot": slot, "gen": gen, "epoch": 3, "shape": [256, 320], "dtype": "uint8"})
            assert view is not None and not view.flags.owndata
            views.append(view)
            pose = tracker.track(view)
            assert reader.held({"slot": slot, "gen": gen, "epoch": 3})
        assert pose.found
        held = list(_arrays_in(tracker))
        assert held and tracker.background.model is not None
        assert not [a.shape for a in held if any(np.may_share_memory(a, v) for v in views)]
    finally:
        views.clear()
        reader.close()
        writer.close()


def test_catch_up_frames_is_a_config_error_that_says_what_replaced_it(tmp_path):
    with pytest.raises(ConfigError, match=r"\[rig\] catch_up_frames: removed: the tracker always takes the newest frame"):
        _config(tmp_path, catch_up_frames=16)


def test_the_node_refuses_the_offline_mog2_option_as_a_config_error(tmp_path):
    """Unprimed (no frames sampled across a video), MOG2 found the sim fish in 53 of 300 frames at 640x512:
    the node refuses it at start, and vfish config check / vfish sim say so before anything starts."""
    mog2 = load_config(None, {"rig": {"runtime_dir": str(tmp_path), "nodes": ["capture", "tracker"]},
                              "tracker": {"background": "mog2"}})
    with pytest.raises(ConfigError, match='background: "mog2" is for vfish track only'):
        TrackerNode(mog2, stop=threading.Event(), install_signals=False)
    with pytest.raises(ConfigError, match='"mog2" is for vfish track only'):
        check_nodes(mog2)
    TrackerNode(_config(tmp_path), stop=threading.Event(), install_signals=False).close()


def test_outline_keeps_at_most_64_contour_points_evenly_spread_in_order():
    from tracker.node import outline

    contour = np.stack([np.arange(200), 1000 + np.arange(200)], axis=1).reshape(-1, 1, 2).astype(np.int32)  # OpenCV's shape
    got = outline(contour)
    assert len(got) == 64
    assert got[:3] == [[0, 1000], [3, 1003], [6, 1006]] and got[-1] == [196, 1196]  # index i * 200 // 64
    assert outline(contour[:40]) == [[i, 1000 + i] for i in range(40)]  # a short one whole


def test_the_pose_carries_the_fish_outline_in_frame_pixels_at_most_64_points(tmp_path):
    """Three empty frames for the background, then a drawn fish: the found pose's contour has at most 64
    points, every one on the drawn fish's outline (within 2.5 px), going round it; a frame without the fish gives a pose whose contour is null."""
    import cv2

    config = _config(tmp_path)
    frames = wire.Publisher(config.rig.endpoint("capture"), hwm=100)
    stop = threading.Event()
    node = TrackerNode(config, stop=stop, install_signals=False)
    poses = wire.Collector([config.rig.endpoint("tracker")], ["pose"])
    thread = threading.Thread(target=node.run, daemon=True)
    try:
        assert frames.wait_for_subscribers("frame", 1, timeout_s=10)
        assert node.runtime.publisher.wait_for_subscribers("pose", 1, timeout_s=10)
        thread.start()
        fields = {"shape": [256, 320], "dtype": "uint8", "trigger": -1, "source": "test"}
        fish = np.zeros((256, 320), np.uint8)
        cv2.ellipse(fish, (170, 128), (60, 9), 10, 0, 360, 255, -1)
        cv2.ellipse(fish, (112, 118), (14, 5), 10, 0, 360, 255, -1)
        outline_px, _ = cv2.findContours(fish, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        got = []
        for i in range(8):
            pixels = np.where(fish > 0, 40, 200).astype(np.uint8) if i >= 3 else np.full((256, 320), 200, np.uint8)
            frames.publish("frame", fields, frame=i, t={"captured": wire.now_ns()}, pixels=pixels, epoch=1)
            assert wait_for(lambda: got.extend(poses.receive_waiting(20)) or len(got) == i + 1, 20)
        assert [m.header["found"] for m in got] == [False] * 3 + [True] * 5
        assert all(m.header["contour"] is None for m in got[:3])
        contour = np.asarray(got[-1].header["contour"], float)
        assert 32 <= len(contour) <= 64 and contour.shape[1] == 2
        # signed distance to the drawn outline, negative outside: the blurred difference's threshold puts
        # the boundary pixels 1-2 px outside the drawn fish, none inside it
        distance = np.array([cv2.pointPolygonTest(outline_px[0], (float(x), float(y)), True) for x, y in contour])
        assert distance.min() >= -2.5 and distance.max() <= 0.5
        # it goes round the fish: from the snout's end to the tail's and back
        assert contour[:, 0].min() <= 112 - 12 and contour[:, 0].max() >= 170 + 57
    finally:
        stop.set()
        thread.join(5)
        node.close()
        poses.close()
        frames.close()
