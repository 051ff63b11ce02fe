"""The tracker node: finds the fish in each camera frame and publishes its pose.

Subscribes: ``frame``. Latency first: whenever more than one frame waits, the node takes the newest;
the ones it skipped are counted from ``seq`` gaps (a fresh pose matters more than a complete one:
``vfish track`` on the recording gives every frame). The frame is tracked in place in its ring slot
(no copy: the tracker keeps nothing of the pixels past a frame, its background model copies the rows it
updates), and the slot's generation is checked again after tracking: a frame whose slot was rewritten
before or while it was tracked is *dropped*, counted, its pose never published, and the next pose lists
it in ``dropped_frames``.
Publishes: ``pose`` (found, confidence, head, tail, heading, midline, bones, length, area, and the fish's
``contour`` for views: at most :data:`CONTOUR_POINTS` of its boundary pixels; with the frame's ``t``
chain plus ``t.tracked``) and ``stats.tracker``.
Config: ``[tracker]``, ``[fish]`` (the bone chain), ``[rig]``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from rig.config import ConfigError
from rig.node import NodeRuntime, run_node
from rig.poses import Pose
from rig.wire import now_ns
from tracker.pipeline import Tracker
from tracker.pipeline import warm_up as pipeline_warm_up

#: most points of the ``contour`` a pose carries (for the console's view; ``vfish track`` keeps none)
CONTOUR_POINTS = 64


def outline(contour, max_points: int = CONTOUR_POINTS) -> list:
    """The fish's outline for a pose: at most ``max_points`` of the blob's contour points (x, y frame
    pixels, Suzuki-Abe order), evenly spread along it by index, as [x, y] int lists."""
    points = np.asarray(contour).reshape(-1, 2)
    n = points.shape[0]
    if n > max_points:
        points = points[(np.arange(max_points) * n) // max_points]
    return points.astype(int).tolist()


def well_formed(pose) -> bool:
    """Whether a pose passes the wire's check of a ``pose`` header (:mod:`rig.message`): a confidence in
    [0, 1] and, when found, finite geometry."""
    if not 0.0 <= pose.confidence <= 1.0:
        return False
    if not pose.found:
        return True
    return (all(math.isfinite(v) for v in (pose.heading, pose.length, pose.area)) and bool(np.isfinite(pose.midline).all())
            and bool(np.isfinite(pose.bones).all()) and bool(np.isfinite(pose.head).all()) and bool(np.isfinite(pose.tail).all()))


def warm_up(config) -> None:
    """The tracker's compiled code loaded before the node subscribes (:func:`tracker.pipeline.warm_up`),
    so the camera starts only after it, and the run's first frames are not skipped while it compiles."""
    pipeline_warm_up(config.tracker, config.fish)


def check(config) -> None:
    """Raise ConfigError where the tracker node cannot work with ``config``: MOG2, the offline option.

    ``vfish track`` primes MOG2 from frames sampled across the whole video, with the fish taken out;
    a live camera has no such frames, and unprimed MOG2 finds the fish in about one frame in six (and
    costs two MOG2 passes, about 40 ms, a frame at 1280x1024)."""
    if config.tracker.background == "mog2":
        raise ConfigError('[tracker] background: "mog2" is for vfish track only (it is primed from frames sampled '
                          'across the whole video, which a live camera has not got); the tracker node needs "running"')


class TrackerNode:
    """Tracker node: ``frame`` messages to ``pose`` messages."""

    name = "tracker"

    def __init__(self, config, stop=None, install_signals=True):
        check(config)  # before any socket is opened
        cv2.setNumThreads(1)
        warm_up(config)  # before the node subscribes: the camera waits for it
        self.config = config
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        self.tracker = Tracker(config.tracker, config.fish)
        self.lost = 0
        self.dropped_frames: list[int] = []  # frames of this epoch dropped since the last pose (at most 64)
        self._dropped_epoch = None

    def step(self) -> None:
        msg = self.runtime.receive(timeout_ms=50)
        if msg is None:
            return
        pixels = self.runtime.pixels(msg, in_place=True)
        if pixels is None:
            self.drop(msg)
            return
        self.track(msg, pixels)

    def drop(self, msg) -> None:
        """Count a frame whose ring slot was rewritten before it was tracked: the next pose names it."""
        if self._dropped_epoch != msg.epoch:
            self.dropped_frames = []  # the camera restarted
        self._dropped_epoch = msg.epoch
        if len(self.dropped_frames) < 64:
            self.dropped_frames.append(msg.frame)

    def track(self, msg, pixels) -> None:
        pose = self.tracker.track(pixels, msg.header.get("bits"))  # uint16: scaled by the camera's declared bits
        t_tracked = now_ns()
        if not self.runtime.pixels_intact(msg):  # rewritten while tracked: the pose may be of torn pixels
            self.drop(msg)
            return
        t = {**msg.t, "tracked": t_tracked}
        if not well_formed(pose):  # never seen; a NaN would make every subscriber refuse the message
            pose = Pose.lost("not finite")
        fields = pose.to_fields()
        blob = self.tracker.last_blob
        fields["contour"] = outline(blob.contour) if pose.found and blob else None
        if self.dropped_frames:
            if self._dropped_epoch == msg.epoch:  # a pose names frames of its own epoch
                fields["dropped_frames"] = self.dropped_frames
            self.dropped_frames = []
        # well-formed (above): the header's check is left to the subscribers' decode, which always makes it
        self.runtime.publish("pose", fields, frame=msg.frame, t=t, epoch=msg.epoch, check=False)
        self.runtime.counts["processed"] += 1
        if not pose.found:
            self.lost += 1
        self.runtime.figures["lost"] = self.lost
        if self.runtime.counts["processed"] % 50 == 1:
            # frames whose head/tail vfish track's backward revision would turn round (the node cannot)
            self.runtime.figures["headtail_corrected"] = self.tracker.headtail.corrections()
        if "captured" in msg.t:
            self.runtime.latency.add((t["tracked"] - msg.t["captured"]) / 1e6)

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(TrackerNode, argv)
