"""Accuracy on synthetic frames (sim -> tracker in memory, no encoded video) and on the real videos.

The sim runs at its default difficulty (noise, semi-transparent fins, a distractor, reflections, turns,
pauses). The targets of issue 3: detection >= 99.5 %, midline mean error <= 1.0 px, head error p95
<= 2 px, no head/tail flips, bone angle mean error <= 2 degrees at 1280x1024.
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from rig.config import FishConfig
from tracker.background import learn_background
from tracker.config import TrackerConfig
from tracker.evaluate import evaluate, table_from_poses
from tracker.pipeline import Tracker

sim_camera = pytest.importorskip("sim.camera", reason="the sim package is not installed")
from sim.config import SimConfig  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def track_sim(width, height, length_px, frames, step, seed=1):
    cam = sim_camera.SimCamera(width, height, 200.0, seed, FishConfig(), SimConfig(fish_length_px=length_px))
    idx = list(range(0, frames * step, step))
    tracker = Tracker(TrackerConfig(), FishConfig(), (height, width))
    tracker.learn_background([cam.render(i) for i in np.linspace(0, idx[-1], 30).astype(int)])
    poses = [tracker.track(cam.render(i)) for i in idx]
    truth = [cam.truth(i) for i in idx]
    n = FishConfig().n_bones
    return evaluate(table_from_poses(poses, n, frames=idx), table_from_poses(truth, n, cam.sidecar(), frames=idx))


def test_sim_1280x1024_meets_the_targets():
    # 200 frames 2 apart: 2 s of swimming at 200 fps (a turn, the start of a pause)
    r = track_sim(1280, 1024, 200.0, 200, 2)
    assert r["detection_rate"] >= 0.995
    assert r["midline_px"]["mean"] <= 1.0
    assert r["head_px"]["p95"] <= 2.0
    assert r["flip_frames"] == 0
    assert r["bone_deg"]["mean"] <= 2.0
    assert r["difficulty"]["noise_sigma"] == SimConfig().noise_sigma


@pytest.mark.slow
def test_sim_1280x1024_long_clip_with_the_rest():
    # 10 s sampled every 5th frame, through the long rest at 6-9 s
    r = track_sim(1280, 1024, 200.0, 400, 5, seed=2)
    assert r["detection_rate"] >= 0.995
    assert r["midline_px"]["mean"] <= 1.0
    assert r["head_px"]["p95"] <= 2.0
    assert r["flip_frames"] == 0
    assert r["bone_deg"]["mean"] <= 2.0


@pytest.mark.slow
def test_sim_640x480_small_fish():
    r = track_sim(640, 480, 60.0, 300, 3)
    assert r["detection_rate"] >= 0.99
    assert r["flip_frames"] == 0
    assert r["midline_pct"]["mean"] <= 2.0  # of a 60 px body


# ------------------------------------------------------------------------------------- real videos


def read_all(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img[:, :, 0].copy())
    return frames


def flips(heads, tails):
    """Frames where head and tail swapped places since the previous frame."""
    same = np.hypot(*(heads[1:] - heads[:-1]).T) + np.hypot(*(tails[1:] - tails[:-1]).T)
    swap = np.hypot(*(heads[1:] - tails[:-1]).T) + np.hypot(*(tails[1:] - heads[:-1]).T)
    return np.nonzero(swap < same)[0] + 1


@pytest.mark.parametrize(
    "name, first_visible, min_length",
    # body lengths by eye: ~85 px (free swim), ~105 px (C-start, whose distal tail is faint in grainy light)
    [("larva_free_swim_210x80_500fps.mkv", 4, 80.0), ("larva_cstart_384x384_1000fps.mkv", 0, 90.0)],
)
def test_real_single_larva_clips(name, first_visible, min_length):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} is absent (real videos live in ../shared/data/)")
    frames = read_all(path)
    bg = learn_background(frames[:: max(1, len(frames) // 30)])
    tracker = Tracker(TrackerConfig(), FishConfig(), frames[0].shape)
    tracker.learn_background(frames[:: max(1, len(frames) // 30)])
    poses = [tracker.track(f) for f in frames]
    found = np.array([p.found for p in poses])
    # the free-swim clip opens on 4 empty frames (the fish is not in the picture yet)
    assert not found[:first_visible].any()
    assert found[first_visible:].all()
    heads = np.array([p.head for p in poses[first_visible:]])
    tails = np.array([p.tail for p in poses[first_visible:]])
    assert flips(heads, tails).size == 0
    # the midline stays on fish pixels: darker than the background at every point
    for f, p in zip(frames[first_visible:], poses[first_visible:]):
        diff = cv2.subtract(bg, f)
        q = np.round(p.midline).astype(int)
        assert np.all(diff[q[1:-1, 1], q[1:-1, 0]] > 0)
        near = cv2.dilate(diff, np.ones((3, 3), np.uint8))  # the tips: within a pixel of fish pixels
        assert near[q[0, 1], q[0, 0]] > 0 and near[q[-1, 1], q[-1, 0]] > 0
    on = np.concatenate([cv2.subtract(bg, f)[np.round(p.midline[:, 1]).astype(int), np.round(p.midline[:, 0]).astype(int)]
                         for f, p in zip(frames[first_visible:], poses[first_visible:])])
    assert np.mean(on >= 8) >= 0.97
    assert np.median([p.length for p in poses[first_visible:]]) >= min_length  # the faint tail is included
