"""The tracker node: finds the fish in each camera frame and publishes its pose.

Subscribes: ``frame``. Frames that wait together (a burst after a hold-up) are tracked oldest first,
up to ``[rig] catch_up_frames`` of the newest (its frame and pose queues hold that many, at least
``[rig] hwm``, and so does the capture node's frame queue); older ones are skipped, counted from
``seq`` gaps.
Publishes: ``pose`` (found, confidence, head, tail, heading, midline, bones, length, area, with the
frame's ``t`` chain plus ``t.tracked``) and ``stats.tracker``.
Config: ``[tracker]``, ``[fish]`` (the bone chain), ``[rig]``.
"""

from __future__ import annotations

import cv2

from rig.node import NodeRuntime, run_node
from rig.wire import now_ns
from tracker.pipeline import Tracker


class TrackerNode:
    """Tracker node: ``frame`` messages to ``pose`` messages."""

    name = "tracker"

    def __init__(self, config, stop=None, install_signals=True):
        cv2.setNumThreads(1)
        self.config = config
        # the frame queue holds the burst the node catches up on after a hold-up, the pose queue the
        # poses it then publishes at once (the session's pose log must get them all)
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals,
                                   burst=config.rig.catch_up_frames)
        self.tracker = Tracker(config.tracker, config.fish)
        self.lost = 0
        if config.tracker.background == "mog2":
            self.runtime.log.warning('[tracker] background = "mog2" is the offline option (two MOG2 passes a frame, '
                                     "about 40 ms at 1280x1024): at the camera's rate this node will skip frames")

    def step(self) -> None:
        for msg in self.runtime.receive_latest(self.config.rig.catch_up_frames, timeout_ms=50):
            self.track(msg)

    def track(self, msg) -> None:
        pose = self.tracker.track(msg.pixels)
        t = {**msg.t, "tracked": now_ns()}
        self.runtime.publish("pose", pose.to_fields(), frame=msg.frame, t=t)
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
