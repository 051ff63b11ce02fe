"""What the tracker costs per frame without its geometry steps: the most that compiled geometry could save.

    python benchmarks/2026-12-15/geometry_floor.py [--frames 600] [--rounds 3]

Renders sim frames at 1280x1024 as ``vfish bench track`` does and times, after a floor pass on each
frame (the interleaved pass of the bench), two trackers taking turns frame by frame:

- the tracker as it is;
- the same tracker with every step after the fish's blob (vertices, refinement, fins, middle curve,
  head and tail, bones, confidence) taken out. It still finds the blob in its region of interest, keeps
  the blob, its velocity and its running area for the next frame's region, and updates the background.

The second figure is a lower bound for option 2 of the closing note (the geometry steps in compiled
code): such code would add its own run time, tens of microseconds, to it. Not a benchmark of the rig
(it is not ``vfish bench``), and its reduced tracker publishes nothing.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Tracker per frame with and without its geometry steps, after a floor pass.")
    parser.add_argument("--frames", type=int, default=600, help="frames rendered and timed per round (default 600)")
    parser.add_argument("--rounds", type=int, default=3, help="passes over the frames (default 3)")
    args = parser.parse_args(argv)
    if args.frames < 50 or args.rounds < 1:
        parser.error("--frames must be >= 50 and --rounds >= 1")

    import cv2

    from rig.config import FishConfig
    from rig.poses import Pose
    from tracker.bench import floor_pipeline, synthetic_frames
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker

    cv2.setNumThreads(1)
    frames, _ = synthetic_frames(args.frames, 1280, 1024)

    def tracker():
        t = Tracker(TrackerConfig(), FishConfig(), frames[0].shape)
        t.learn_background([frames[i] for i in np.linspace(0, len(frames) - 1, 30).astype(int)])
        for f in frames[:10]:
            t.track(f)
        return t

    full, reduced = tracker(), tracker()

    def blob_only(blob, t_start):
        # what the next frame's region of interest needs, as Tracker._pose keeps it
        if not blob:
            return reduced._lost(blob.reason)
        if reduced._prev_blob is not None and reduced._missing == 0:
            (vx, vy), (cx, cy), (px, py) = reduced._velocity.tolist(), blob.centroid.tolist(), reduced._prev_blob.centroid.tolist()
            reduced._velocity = np.array((0.5 * vx + 0.5 * (cx - px), 0.5 * vy + 0.5 * (cy - py)))
        reduced._prev_blob, reduced._missing = blob, 0
        reduced.area_median.add(blob.area)
        return Pose.lost("geometry left out")

    reduced._pose = blob_only
    background = full.background.model.copy()
    times = {"tracker": [], "without geometry": [], "floor": []}
    clock = time.perf_counter
    for _ in range(args.rounds):
        for i, frame in enumerate(frames):
            pair = ((full, "tracker"), (reduced, "without geometry"))
            for t, name in pair if i % 2 == 0 else pair[::-1]:
                a = clock()
                floor_pipeline(background, frame, 25)
                b = clock()
                t.track(frame)
                c = clock()
                times["floor"].append(b - a)
                times[name].append(c - b)
    floor = float(np.median(times["floor"]))
    for name, samples in times.items():
        p50 = float(np.median(samples))
        print(f"{name:18s} p50 {p50 * 1e3:.3f} ms  {p50 / floor:.3f} of the floor")
    print(f"region-of-interest fallbacks: tracker {full.fallbacks}, without geometry {reduced.fallbacks}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
