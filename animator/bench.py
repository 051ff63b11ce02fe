"""Cost of the animator per pose: ``on_pose`` + ``stimulus`` (what the node does for each new pose) and
``stimulus`` alone (each display refresh), per behaviour, on scripted poses.

``python -m animator.bench [-n N] [-o report.json]`` prints a table and writes the one benchmark JSON
shape (:class:`rig.benchreport.BenchReport`). Figures in ms.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from animator.behaviour import Animator
from animator.config import AnimatorConfig
from rig.benchreport import BenchReport
from rig.cli import positive
from rig.config import FishConfig
from rig.poses import Pose


def _pose(i):
    x = 200.0 + 150.0 * math.sin(i / 300.0)
    head = np.array([x, 120.0])
    return Pose(found=True, confidence=1.0, head=head, tail=head + [0.0, 40.0], heading=-math.pi / 2,
                midline=np.zeros((21, 2)), bones=np.zeros(8), length=40.0, area=200.0)


def measure(n=2000, behaviours=("cruise", "approach", "follow", "court", "avoid", "hover"), rate_hz=120.0):
    """Per-call times (ms) of on_pose + stimulus and of stimulus alone, per behaviour.

    Returns
    -------
    dict
        ``{figure name: ndarray of ms}``.
    """
    out = {}
    fish = FishConfig()
    for b in behaviours:
        a = Animator(AnimatorConfig(behaviour=b), fish)
        poses = [_pose(i) for i in range(n)]
        both, alone = [], []
        t = 10**12
        step = int(1e9 / rate_hz)
        for i in range(n):
            t += step
            t0 = time.perf_counter_ns()
            a.on_pose(poses[i], t)
            a.stimulus(t)
            t1 = time.perf_counter_ns()
            a.stimulus(t + step // 2)
            t2 = time.perf_counter_ns()
            both.append((t1 - t0) * 1e-6)
            alone.append((t2 - t1) * 1e-6)
        out[f"pose_to_stimulus_{b}"] = np.array(both)
        out[f"stimulus_{b}"] = np.array(alone)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m animator.bench", description="Cost of on_pose + stimulus per behaviour.")
    p.add_argument("-n", type=positive(int), default=2000, help="poses per behaviour (default 2000)")
    p.add_argument("-o", "--output", help="report JSON to write")
    args = p.parse_args(argv)
    rep = BenchReport("animator", {"n": args.n, "rate_hz": 120.0, "n_bones": FishConfig().n_bones})
    for name, samples in measure(args.n).items():
        rep.add_figure(name, samples)
    rep.emit(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
