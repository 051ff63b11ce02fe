"""The preset battery: every ``vfish synth`` preset tracked in memory, offline and live, against its truth.

Offline is what ``vfish track`` does (background learned from frames sampled across the clip, head/tail
revised backwards over each track segment, :mod:`tracker.revise`); live is what the tracker node does
(the background built from the first frame on, no backward revision). The sim renders the frames in
memory (no encoded video), as the accuracy tests do.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rig.config import FishConfig
from sim import presets
from sim.camera import SimCamera
from sim.config import SimConfig
from tracker.config import TrackerConfig
from tracker.evaluate import evaluate, table_from_poses
from tracker.pipeline import Tracker
from tracker.revise import RevisedPoses

#: the frame sizes of the battery and their fish lengths (px)
SIZES = {"1280x1024": (1280, 1024, 220.0), "640x480": (640, 480, 70.0)}


def tracker_config(preset):
    """The [tracker] section a lab would set for a preset's scene: its polarity."""
    sim = presets.apply(preset, SimConfig())
    return dataclasses.replace(TrackerConfig(), polarity=sim.polarity)


def run(preset, size, frames, step=1, seed=1, offline=True):
    """Track ``frames`` frames (every ``step``-th) of a preset at a size; returns vfish eval's report."""
    w, h, length = SIZES[size]
    cam = SimCamera(w, h, 200.0, seed, FishConfig(), presets.apply(preset, SimConfig(fish_length_px=length)))
    idx = list(range(0, frames * step, step))
    tracker = Tracker(tracker_config(preset), FishConfig(), (h, w))
    if offline:
        tracker.learn_background([cam.render(i) for i in np.linspace(0, idx[-1], 30).astype(int)])
    revised = RevisedPoses(tracker) if offline else None
    poses = []
    for i in idx:
        pose = tracker.track(cam.render(i))
        if revised is None:
            poses.append(pose)
        else:
            poses += [p for p, in revised.add(pose)]
    if revised is not None:
        poses += [p for p, in revised.flush()]
    n = FishConfig().n_bones
    side = dict(cam.sidecar(), preset=preset)
    report = evaluate(table_from_poses(poses, n, frames=idx), table_from_poses([cam.truth(i) for i in idx], n, side, frames=idx))
    report["corrected"] = tracker.headtail.corrected if offline else tracker.headtail.corrections()
    return report


def row(report):
    """The battery's figures of one report: detection, flip frames, midline mean, head p95."""
    return {"detection": report["detection_rate"], "flips": report["flip_frames"], "midline_px": report["midline_px"]["mean"],
            "head_p95_px": report["head_px"]["p95"], "corrected": report["corrected"]}
