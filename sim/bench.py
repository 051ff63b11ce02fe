"""How much a synthetic frame costs: the live camera's budget is <= 1 ms at 1280x1024 (ARCHITECTURE.md).

``python -m sim.bench [--frames N] [--size WxH] [--fps F] [--threads T] [-o report.json]`` renders N
consecutive frames into one reused buffer (as the live camera does) and reports the milliseconds per
frame of ``render`` (figure ``render``, wall clock; ``render_cpu``, the thread's CPU time) and of
``truth`` (figure ``truth``) in the BenchReport JSON of ARCHITECTURE.md. OpenCV runs single-threaded unless ``--threads`` says otherwise, so the figure is
what one core pays.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def measure_render(cam, frames: int = 400, start: int = 0, out=None, clock=time.perf_counter) -> np.ndarray:
    """Cost of ``cam.render`` for consecutive frames.

    Parameters
    ----------
    cam : sim.camera.SimCamera
    frames : int
        How many frames to time (after 20 untimed warm-up frames).
    start : int
        First frame index.
    out : ndarray, optional
        Buffer to render into (default: one allocated here, reused).
    clock : callable
        ``time.perf_counter`` (wall clock, default) or ``time.thread_time`` (this thread's CPU time,
        which a machine shared with other jobs inflates less).

    Returns
    -------
    ndarray, shape (frames,), float
        Milliseconds per frame.
    """
    if int(frames) < 1:
        raise ValueError(f"frames must be >= 1, got {frames!r}")
    buf = np.empty(cam.shape, np.uint8) if out is None else out
    for i in range(start, start + 20):
        cam.render(i, buf)
    ms = np.empty(int(frames))
    for k in range(int(frames)):
        t0 = clock()
        cam.render(start + 20 + k, buf)
        ms[k] = (clock() - t0) * 1e3
    return ms


def main(argv=None) -> int:
    import cv2

    from rig.benchreport import BenchReport
    from sim.camera import SimCamera
    from rig.cli import frame_size, positive

    p = argparse.ArgumentParser(prog="vfish bench sim", description="Cost of a synthetic camera frame.")
    p.add_argument("--frames", type=positive(int), default=400, help="frames to time (default 400)")
    p.add_argument("--size", type=frame_size, default=(1280, 1024), metavar="WxH", help="frame size (default 1280x1024)")
    p.add_argument("--fps", type=positive(float), default=200.0, help="frame rate (default 200)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--threads", type=positive(int), default=1, help="OpenCV threads (default 1)")
    p.add_argument("-o", "--output", help="write the JSON report here")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    cv2.setNumThreads(args.threads)
    w, h = args.size
    cam = SimCamera(w, h, args.fps, seed=args.seed)
    report = BenchReport("sim", dict(width=w, height=h, fps=args.fps, seed=args.seed, frames=args.frames,
                                     cv2_threads=args.threads))
    report.add_figure("render", measure_render(cam, args.frames))
    report.add_figure("render_cpu", measure_render(cam, args.frames, start=args.frames + 20, clock=time.thread_time))
    truth_ms = []
    for i in range(min(args.frames, 200)):
        t0 = time.perf_counter()
        cam.truth(i)
        truth_ms.append((time.perf_counter() - t0) * 1e3)
    report.add_figure("truth", truth_ms)
    try:
        import os

        report.counts["load_average_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    report.emit(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
