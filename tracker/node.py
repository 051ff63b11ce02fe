"""The tracker node: finds the fish in each camera frame and publishes its pose.

Subscribes: ``frame``. Latency first: whenever more than one frame waits, the node takes the newest;
the ones it skipped are counted from ``seq`` gaps (a fresh pose matters more than a complete one:
``vfish track`` on the recording gives every frame).
Publishes: ``pose`` (found, confidence, head, tail, heading, midline, bones, length, area, with the
frame's ``t`` chain plus ``t.tracked``) and ``stats.tracker``.
Config: ``[tracker]``, ``[fish]`` (the bone chain), ``[rig]``.
"""

from __future__ import annotations

import cv2

from rig.config import ConfigError
from rig.node import NodeRuntime, run_node
from rig.wire import now_ns
from tracker.pipeline import Tracker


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
        self.config = config
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        self.tracker = Tracker(config.tracker, config.fish)
        self.lost = 0

    def step(self) -> None:
        msg = self.runtime.receive(timeout_ms=50)
        if msg is not None:
            self.track(msg)

    def track(self, msg) -> None:
        pose = self.tracker.track(msg.pixels)
        t = {**msg.t, "tracked": now_ns()}
        self.runtime.publish("pose", pose.to_fields(), frame=msg.frame, t=t, epoch=msg.epoch)
        self.runtime.counts["processed"] += 1
        if not pose.found:
            self.lost += 1
        self.runtime.figures["lost"] = self.lost
        if "captured" in msg.t:
            self.runtime.latency.add((t["tracked"] - msg.t["captured"]) / 1e6)

    def run(self) -> None:
        self.runtime.serve(self.step)

    def close(self) -> None:
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(TrackerNode, argv)
