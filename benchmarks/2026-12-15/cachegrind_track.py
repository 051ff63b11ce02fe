"""Noise-free counts of the tracker against the floor pipeline, under valgrind's cachegrind.

    python benchmarks/2026-12-15/cachegrind_track.py [--frames 30]

Renders sim frames at 1280x1024 (as ``vfish bench track``; at least 80, the background is learned from
every 8th), then runs this script again under
``valgrind --tool=cachegrind --cache-sim=yes --LL=2097152,16,64`` (the last level as one core's 2 MB L2
here) in four modes: set-up only, the floor alone, ``floor, track`` frame after frame, and the tracker
alone. Differences of the runs, divided by the frames, give per frame: instructions (Ir), code lines
missed from the last level (ILmr), data lines missed on reads and writes (DLmr, DLmw), for the floor, the
tracker right after a floor pass (its node's cold caches) and the tracker on warm caches. It needs
valgrind (``apt install valgrind``) and takes about two minutes on 2 cores.

The figures quoted in the closing note of 2026-12-15 came from these runs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

EVENTS = ("Ir", "ILmr", "DLmr", "DLmw")


def _child(mode, frames_path, n):
    import cv2

    from rig.config import FishConfig
    from tracker.bench import floor_pipeline
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker

    cv2.setNumThreads(1)
    frames = np.load(frames_path)
    tracker = Tracker(TrackerConfig(), FishConfig(), frames[0].shape)
    tracker.learn_background(list(frames[::8]))
    background = tracker.background.model.copy()
    for f in frames[:10]:
        tracker.track(f)
    for f in frames[10 : 10 + n]:
        if mode in ("both", "floor"):
            floor_pipeline(background, f, 25)
        if mode in ("both", "track"):
            tracker.track(f)


def _summary(path):
    with open(path) as fh:
        for line in fh:
            if line.startswith("events:"):
                names = line.split()[1:]
            elif line.startswith("summary:"):
                return dict(zip(names, (int(v) for v in line.split()[1:])))
    raise RuntimeError(f"{path}: no summary line")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Tracker and floor per frame under cachegrind (instructions, cache misses).")
    parser.add_argument("--frames", type=int, default=30, help="frames counted per run (default 30)")
    parser.add_argument("--child", nargs=3, metavar=("MODE", "FRAMES_NPY", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child[0], args.child[1], int(args.child[2]))
        return 0
    from tracker.bench import synthetic_frames

    with tempfile.TemporaryDirectory(prefix="vfish-cachegrind-") as tmp:
        # at least 80 frames: the background is learned from every 8th, as over a clip of the fish swimming
        frames, _ = synthetic_frames(max(80, args.frames + 10), 1280, 1024)
        frames_path = os.path.join(tmp, "frames.npy")
        np.save(frames_path, np.stack(frames))
        runs = {"setup": ("none", 0), "floor": ("floor", args.frames), "both": ("both", args.frames), "track": ("track", args.frames)}
        procs = {}
        for name, (mode, n) in runs.items():
            out = os.path.join(tmp, f"cg.{name}")
            cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=yes", "--LL=2097152,16,64", f"--cachegrind-out-file={out}",
                   sys.executable, os.path.abspath(__file__), "--child", mode, frames_path, str(n)]
            # one hash seed for every run: the set-up is then the same instructions in each, and the
            # differences are the frames' alone
            env = {**os.environ, "PYTHONHASHSEED": "0"}
            procs[name] = (subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env), out)
        counts = {}
        for name, (proc, out) in procs.items():
            if proc.wait() != 0:
                raise SystemExit(f"valgrind run {name} failed (status {proc.returncode})")
            counts[name] = _summary(out)
    n = args.frames

    def per_frame(a, b):
        return {e: (counts[a][e] - counts[b][e]) / n for e in EVENTS}

    rows = {"floor": per_frame("floor", "setup"), "tracker after the floor": per_frame("both", "floor"),
            "tracker warm": per_frame("track", "setup")}
    print(f"per frame, {n} frames, last level 2 MB: " + "  ".join(EVENTS))
    for name, row in rows.items():
        print(f"{name:24s} " + "  ".join(f"{row[e]:>10.0f}" for e in EVENTS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
