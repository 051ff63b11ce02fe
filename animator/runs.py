"""Straight runs: stretches of frames where the fish swims mainly in one direction (the Virtual fish
paper's first step).

Consecutive head positions must lie nearly on one line (a total-least-squares line fit whose RMS
perpendicular residual stays under a threshold), the fish's heading must stay near the run's mean, and
the run must be long enough (frames) and, optionally, cover a minimum distance along its line.

Points are in image coordinates (pixels, x right, y down, (0, 0) the centre of the top-left pixel);
angles in radians, atan2(dy, dx) in image axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Run:
    """One straight run: frames ``start`` to ``stop - 1`` of the pose table.

    Attributes
    ----------
    start, stop : int
        Frame-row range [start, stop).
    residual : float
        RMS perpendicular distance of the head positions from their line (same unit as the heads).
    distance : float
        Distance between the first and last head positions along the line.
    """

    start: int
    stop: int
    residual: float
    distance: float

    def __len__(self):
        return self.stop - self.start


def _window_stats(p):
    """Running line-fit statistics of points p[0..j] for every j: RMS residual and principal axis."""
    n = np.arange(1, p.shape[0] + 1, dtype=float)
    sx = np.cumsum(p[:, 0])
    sy = np.cumsum(p[:, 1])
    mx, my = sx / n, sy / n
    cxx = np.cumsum(p[:, 0] ** 2) / n - mx**2
    cyy = np.cumsum(p[:, 1] ** 2) / n - my**2
    cxy = np.cumsum(p[:, 0] * p[:, 1]) / n - mx * my
    tr = cxx + cyy
    disc = np.sqrt(np.maximum((cxx - cyy) ** 2 / 4 + cxy**2, 0.0))
    lam_min = np.maximum(tr / 2 - disc, 0.0)
    return np.sqrt(lam_min)


def _smoothed_heading(heading, window):
    """Circular moving mean of headings (rad) over ``window`` frames (edges use what is there)."""
    w = max(1, int(window))
    c = np.convolve(np.cos(heading), np.ones(w), mode="same")
    s = np.convolve(np.sin(heading), np.ones(w), mode="same")
    return np.arctan2(s, c)


def find_straight_runs(head, valid, heading, max_residual, min_frames, min_distance=0.0, max_turn=0.35, smooth_frames=1):
    """Straight runs of a head track.

    Runs are grown greedily from each start: a frame joins while the RMS perpendicular residual of the
    run's head positions from their best line stays within ``max_residual`` and its (smoothed)
    heading is within ``max_turn`` of the run's mean heading. Invalid frames end a run.

    Parameters
    ----------
    head : ndarray (F, 2)
        Head positions (x, y), image pixels (or any length unit; thresholds use the same unit).
    valid : ndarray (F,) bool
        Frames with a usable pose.
    heading : ndarray (F,)
        Heading (rad) per frame.
    max_residual : float
        Residual threshold (length unit of ``head``), >= 0.
    min_frames : int
        Shortest run kept (>= 2).
    min_distance : float
        Shortest distance along the line for a run to be kept.
    max_turn : float
        Largest deviation (rad) of the smoothed heading from the run's running mean.
    smooth_frames : int
        Moving-mean window for the heading (about one tail beat removes the head's yaw).

    Returns
    -------
    list of Run
    """
    head = np.asarray(head, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    heading = np.asarray(heading, dtype=float)
    if head.ndim != 2 or head.shape[1] != 2:
        raise ValueError(f"head must have shape (F, 2), got {head.shape}")
    if valid.shape != (head.shape[0],) or heading.shape != (head.shape[0],):
        raise ValueError("valid and heading must have one value per frame")
    if max_residual < 0:
        raise ValueError(f"max_residual must be >= 0, got {max_residual}")
    if int(min_frames) < 2:
        raise ValueError(f"min_frames must be >= 2, got {min_frames}")
    ok = valid & np.all(np.isfinite(head), axis=1) & np.isfinite(heading)
    runs = []
    # contiguous valid segments
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(int), [0]))))
    for seg_start, seg_stop in zip(edges[::2], edges[1::2]):
        hs = _smoothed_heading(heading[seg_start:seg_stop], smooth_frames)
        i = seg_start
        while seg_stop - i >= min_frames:
            # look ahead in growing windows, so a long recording costs O(F log F), not O(F^2)
            ahead = 4 * int(min_frames)
            while True:
                stop = min(seg_stop, i + ahead)
                p = head[i:stop]
                res = _window_stats(p)
                h = hs[i - seg_start : stop - seg_start]
                n = np.arange(1, h.size + 1)
                mean_h = np.arctan2(np.cumsum(np.sin(h)) / n, np.cumsum(np.cos(h)) / n)
                dev = np.abs(np.angle(np.exp(1j * (h - mean_h))))
                bad = np.flatnonzero((res > max_residual) | (dev > max_turn))
                if bad.size or stop == seg_stop:
                    break
                ahead *= 2
            length = int(bad[0]) if bad.size else p.shape[0]
            if length >= min_frames:
                q = p[:length]
                d = q - q.mean(axis=0)
                axis = np.linalg.svd(d, full_matrices=False)[2][0] if length > 1 else np.array([1.0, 0.0])
                dist = float(abs((q[-1] - q[0]) @ axis))
                if dist >= min_distance:
                    runs.append(Run(int(i), int(i + length), float(res[length - 1]), dist))
                    i += length
                    continue
            i += max(1, length // 2)
    return runs
