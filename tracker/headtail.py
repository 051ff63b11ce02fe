"""Step 7 of the Virtual fish pipeline: which vertex is the snout.

Evidence, each signed so that positive says "the first vertex is the head":

- width profile: the head end of a fish is wider than the tail end (compared between 10-40 % and
  60-90 % of the body, away from the fins at the very ends);
- direction of motion: fish swim head first (only when the centroid moves fast enough);
- continuity with the previous frame: the orientation whose ends lie closer to the previous head and tail.

While the fish is tracked, continuity decides, with hysteresis: the width and motion evidence must
contradict it for ``flip_frames`` frames in a row to overturn it, so one bad frame cannot flip the fish.
After the fish was lost, the evidence decides alone.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def width_evidence(u, widths):
    """(w_front - w_back) / (w_front + w_back) from a width profile: > 0 when the first end is wider.

    Parameters
    ----------
    u : ndarray (M,)
        Position along the body, 0 at the first vertex, 1 at the second.
    widths : ndarray (M,)
        Local body width (px).

    Returns
    -------
    float in [-1, 1]; 0 without enough samples.
    """
    u = np.asarray(u, dtype=float)
    w = np.asarray(widths, dtype=float)
    if u.shape != w.shape:
        raise ValueError(f"u and widths must have the same shape, got {u.shape} and {w.shape}")
    front = w[(u >= 0.1) & (u <= 0.4)]
    back = w[(u >= 0.6) & (u <= 0.9)]
    if front.size == 0 or back.size == 0:
        return 0.0
    f, b = float(front.sum()) / front.size, float(back.sum()) / back.size
    return (f - b) / (f + b) if f + b > 0 else 0.0


def _width_evidence_sorted(u, w):
    """:func:`width_evidence` for float ``u`` sorted ascending (the middle curve's): the two ranges are
    slices found by bisection, so the same values are summed in the same order."""
    # a, c: first u >= 0.1, >= 0.6; b, d: first u > 0.4, > 0.9
    a, c = u.searchsorted(_BOUNDS_LEFT, "left").tolist()
    b, d = u.searchsorted(_BOUNDS_RIGHT, "right").tolist()
    if b <= a or d <= c:
        return 0.0
    f, bk = float(np.add.reduce(w[a:b])) / (b - a), float(np.add.reduce(w[c:d])) / (d - c)
    return (f - bk) / (f + bk) if f + bk > 0 else 0.0


_BOUNDS_LEFT = np.array([0.1, 0.6])
_BOUNDS_RIGHT = np.array([0.4, 0.9])


def motion_evidence(velocity, first, second, min_speed):
    """Cosine between the velocity and the body axis second -> first (> 0: moving toward the first vertex).

    Parameters
    ----------
    velocity : array_like (2,)
        Centroid velocity (px per frame).
    first, second : array_like (2,)
        The two vertices (x, y).
    min_speed : float
        Below this speed (px per frame) the evidence is 0.

    Returns
    -------
    float in [-1, 1]
    """
    vx, vy = _xy(velocity)
    ax, ay = _xy(first)
    bx, by = _xy(second)
    ax, ay = ax - bx, ay - by
    speed = math.hypot(vx, vy)
    n = math.hypot(ax, ay)
    if speed < min_speed or n == 0:
        return 0.0
    return (vx * ax + vy * ay) / (speed * n)


def _xy(point):
    """(x, y) of a 2-vector as Python floats."""
    return float(point[0]), float(point[1])


@dataclass
class Orientation:
    """The decision of one frame.

    Attributes
    ----------
    first_is_head : bool
    evidence : float
        Combined width and motion evidence for the chosen orientation (< 0 contradicts it).
    by : str
        What decided: ``continuity``, ``evidence`` or ``flip`` (hysteresis overturned continuity).
    """

    first_is_head: bool
    evidence: float
    by: str


class HeadTail:
    """Head/tail decision with hysteresis; state persists between frames (``reset()`` forgets it).

    Parameters
    ----------
    flip_frames : int
        Frames of contradicting evidence needed to overturn continuity.
    lost_frames : int
        Frames without a pose after which continuity is forgotten.
    width_weight, motion_weight : float
        Weights of the width and motion evidence.
    margin : float
        Evidence below ``-margin`` counts as contradicting.
    """

    def __init__(self, flip_frames=8, lost_frames=5, width_weight=1.0, motion_weight=0.5, margin=0.05):
        if int(flip_frames) < 1:
            raise ValueError(f"flip_frames must be >= 1, got {flip_frames}")
        if int(lost_frames) < 1:
            raise ValueError(f"lost_frames must be >= 1, got {lost_frames}")
        self.flip_frames = int(flip_frames)
        self.lost_frames = int(lost_frames)
        self.width_weight = float(width_weight)
        self.motion_weight = float(motion_weight)
        self.margin = float(margin)
        self.reset()

    def reset(self):
        self._prev = None
        self._missing = 0
        self._doubt = 0
        self._prev_centroid = None
        self._velocity = (0.0, 0.0)

    def lost(self):
        """Call for a frame without a pose."""
        self._missing += 1
        if self._missing >= self.lost_frames:
            self._prev = None
            self._prev_centroid = None
            self._velocity = (0.0, 0.0)
            self._doubt = 0

    def decide(self, first, second, u, widths, centroid, u_sorted=False):
        """Decide whether the first vertex is the head.

        Call :meth:`remember` with the final head and tail afterwards (continuity for the next frame).

        Parameters
        ----------
        first, second : array_like (2,)
            The two ends of the middle curve (x, y).
        u, widths : ndarray (M,)
            Width profile (see :func:`width_evidence`), u from the first vertex.
        centroid : array_like (2,)
            Blob centroid (x, y).
        u_sorted : bool
            ``u`` is a float array sorted ascending (as the middle curve's): the width profile is then
            read by bisection instead of masks (the same result).

        Returns
        -------
        Orientation
        """
        p0 = _xy(first)
        p1 = _xy(second)
        cen = _xy(centroid)
        length = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        if self._prev_centroid is not None:
            vx, vy = self._velocity
            self._velocity = (0.7 * vx + 0.3 * (cen[0] - self._prev_centroid[0]), 0.7 * vy + 0.3 * (cen[1] - self._prev_centroid[1]))
        self._prev_centroid = cen
        ew = _width_evidence_sorted(u, widths) if u_sorted else width_evidence(u, widths)
        em = motion_evidence(self._velocity, p0, p1, min_speed=max(0.5, 0.01 * length))
        evidence = self.width_weight * math.tanh(ew / 0.05) + self.motion_weight * em
        if self._prev is not None:
            (hx, hy), (tx, ty) = self._prev
            d_same = math.hypot(p0[0] - hx, p0[1] - hy) + math.hypot(p1[0] - tx, p1[1] - ty)
            d_flip = math.hypot(p0[0] - tx, p0[1] - ty) + math.hypot(p1[0] - hx, p1[1] - hy)
            is_first = d_same <= d_flip
            signed = evidence if is_first else -evidence
            if signed < -self.margin:
                self._doubt += 1
            else:
                self._doubt = 0
            by = "continuity"
            if self._doubt >= self.flip_frames:
                is_first, signed, by = not is_first, -signed, "flip"
                self._doubt = 0
        else:
            is_first = bool(evidence >= 0)
            signed = abs(evidence)
            by = "evidence"
            self._doubt = 0
        self._missing = 0
        return Orientation(bool(is_first), float(signed), by)

    def remember(self, head, tail):
        """The final head and tail (x, y) of this frame, for continuity in the next."""
        self._prev = (_xy(head), _xy(tail))
