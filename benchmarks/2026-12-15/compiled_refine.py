"""One geometry step compiled with numba against the tracker's numpy code, after a floor pass: what option 2 buys.

    .venv/bin/pip install --no-deps --target /tmp/numba numba llvmlite   # a scratch folder: numba is not a dependency of vfish
    PYTHONPATH=/tmp/numba .venv/bin/python benchmarks/2026-12-15/compiled_refine.py [--frames 400] [--rounds 3]

Renders sim frames at 1280x1024 (as ``vfish bench track``), tracks them and keeps, for every frame, the
inputs the tracker gave its vertex refinement (step 4): the thinned, smoothed contour with its
wrap-around margin and arc length, the span and both vertex estimates. Then, after a floor pass on each
frame (the bench's interleaved pass: the caches as the node sees them), it times the refinement of both
vertices two ways, taking turns frame by frame:

- ``tracker.vertices._refine``, the tracker's numpy code;
- the same rule written as loops and compiled by numba (``refine_compiled`` below).

It first checks that both give the same vertex index and cap extents on every frame, and prints the
floor's own time too, so the step's cost can be read as a share of it. The compiled function is built
(and cached in ``NUMBA_CACHE_DIR`` or ``__pycache__``) before timing starts. Not a benchmark of the rig
(it is not ``vfish bench``) and not used by it.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _compile():
    try:
        import numba
    except ImportError:
        sys.exit("compiled_refine.py: numba is not importable (.venv/bin/pip install --no-deps --target /tmp/numba numba llvmlite, then PYTHONPATH=/tmp/numba)")

    @numba.njit(cache=True)
    def first_parallel(ext, c, step, span, tol):
        """Walking from the vertex ext[c] along ``step`` (+1 ahead, -1 behind), the first point (>= 1)
        whose nearest point on the other side is not among that side's first ``tol`` + 1; -1 if none."""
        for i in range(1, span + 1):
            best, nearest = np.inf, 0
            for j in range(span + 1):
                dx = ext[c + step * i, 0] - ext[c - step * j, 0]
                dy = ext[c + step * i, 1] - ext[c - step * j, 1]
                d = dx * dx + dy * dy
                if d < best:
                    best, nearest = d, j
            if nearest > tol:
                return i
        return -1

    @numba.njit(cache=True)
    def refine_compiled(ext, arc, p, m, index, span, tol, iterations):
        """tracker.vertices._refine on a _Contour's arrays: (ok, index, forward, backward)."""
        idx = index % p
        r = -1
        lft = -1
        for _ in range(max(1, iterations)):
            c = idx + m
            r = first_parallel(ext, c, 1, span, tol)
            lft = first_parallel(ext, c, -1, span, tol)
            if r < 0 or lft < 0:
                return False, idx, max(r, 0), max(lft, 0)
            s0 = arc[c]
            half_arc = 0.5 * ((arc[c + r] - s0) - (s0 - arc[c - lft]))
            shift, best = 0, np.inf
            if half_arc >= 0:
                for k in range(r + 1):
                    d = abs(arc[c + k] - (s0 + half_arc))
                    if d < best:
                        best, shift = d, k
            else:
                for k in range(lft + 1):
                    d = abs(arc[c - k] - (s0 + half_arc))
                    if d < best:
                        best, shift = d, -k
            if shift == 0:
                break
            idx = (idx + shift) % p
        half = int(round((r + lft) / 2.0))
        return True, idx, half, half

    return refine_compiled


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="The tracker's vertex refinement, numpy against numba, after a floor pass.")
    parser.add_argument("--frames", type=int, default=400, help="frames rendered and timed per round (default 400)")
    parser.add_argument("--rounds", type=int, default=3, help="passes over the frames (default 3)")
    args = parser.parse_args(argv)
    if args.frames < 50 or args.rounds < 1:
        parser.error("--frames must be >= 50 and --rounds >= 1")
    refine_compiled = _compile()

    import cv2

    from rig.config import FishConfig
    from tracker.bench import floor_pipeline, synthetic_frames
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker, smooth_closed
    from tracker.vertices import _Contour, _refine, _vertex_pair

    cv2.setNumThreads(1)
    config = TrackerConfig()
    frames, _ = synthetic_frames(args.frames, 1280, 1024)
    tracker = Tracker(config, FishConfig(), frames[0].shape)
    tracker.learn_background([frames[i] for i in np.linspace(0, len(frames) - 1, 30).astype(int)])
    background = tracker.background.model.copy()
    cases = []  # (frame, ring, span, i, j): the refinement's inputs, as Tracker._pose builds them
    for frame in frames:
        tracker.track(frame)
        blob = tracker.last_blob
        if not blob or blob.contour.shape[0] < 12:
            continue
        pts = blob.contour
        step = max(1, pts.shape[0] // config.contour_points)
        dec = (pts[::step] if step > 1 else pts).astype(float)
        if config.contour_smooth > 1:
            dec = smooth_closed(dec, config.contour_smooth)
        pair = _vertex_pair(dec, blob.oriented_area, config.centre_broad_ends)
        if pair:
            span = max(4, min(dec.shape[0] // 6, 30))
            cases.append((frame, _Contour(dec, span), span, pair.i, pair.j))

    def compiled(ring, span, index):
        return refine_compiled(ring.ext, ring.arc, ring.p, ring.margin, index, span, 1, 3)

    same = sum(
        (v.ok, v.index, v.forward, v.backward) == tuple(compiled(ring, span, index))
        for _, ring, span, i, j in cases
        for index in (i, j)
        for v in (_refine(ring, index, span),)
    )
    print(f"same vertex and cap extents: {same} of {2 * len(cases)} refinements")
    times = {"numpy": [], "numba": [], "floor": []}
    clock = time.perf_counter
    for _ in range(args.rounds):
        for n, (frame, ring, span, i, j) in enumerate(cases):
            for name in ("numpy", "numba") if n % 2 == 0 else ("numba", "numpy"):
                a = clock()
                floor_pipeline(background, frame, 25)
                b = clock()
                if name == "numpy":
                    _refine(ring, i, span)
                    _refine(ring, j, span)
                else:
                    compiled(ring, span, i)
                    compiled(ring, span, j)
                c = clock()
                times["floor"].append(b - a)
                times[name].append(c - b)
    floor = float(np.median(times["floor"]))
    print(f"{'floor':6s} p50 {floor * 1e3:.3f} ms")
    for name in ("numpy", "numba"):
        p50 = float(np.median(times[name]))
        print(f"{name:6s} p50 {p50 * 1e6:.1f} us for both vertices  {p50 / floor:.3f} of the floor")
    print(f"numpy/numba: {np.median(times['numpy']) / np.median(times['numba']):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
