"""Step 7 of the Virtual fish pipeline: which end of the middle curve is the snout.

Cues, each signed so that positive says "the first vertex is the head":

- width: the head end of a fish is wider than the tail end (compared between 10-40 % and 60-90 % of the
  body, away from the fins at the very ends), and the widest part lies in the front half;
- darkness: the head and trunk are opaque, a caudal fin is thinner and lighter (the background
  difference along the middle curve, front against back);
- motion: fish swim head first (only when the centroid moves faster than 1 % of a body length a frame).

Continuity links the ends from frame to frame (the orientation whose ends lie closer to the previous
frame's ends), so along a track segment there are just two hypotheses, "end A is the head" or "end B is".
Their costs follow a Viterbi recursion: each frame adds the cues against a hypothesis, switching costs
``flip_cost`` (less where the ends are ambiguous, as in a tight C-bend). The live decision of each frame
is the cheaper hypothesis so far (one bad frame cannot flip the fish; a fish whose first frames fooled the
cues is turned once the evidence outweighs the flip cost). Where the whole clip is known
(:meth:`HeadTail.revisions`), the best path is traced back, so the first frames are decided by the
motion that came later: ``vfish track`` does that, and the live node counts the frames that it would
have revised.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker import geometry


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
    float in [-1, 1]; 0 without samples in both ranges (10-40 % and 60-90 % of the body).
    """
    u, w = _profile(u, widths, "widths")
    return float(geometry.front_back(u, w))


def widest_evidence(u, widths):
    """1 - 2 u* for u* where the smoothed width profile peaks: > 0 when the widest part lies in the front half.

    Parameters
    ----------
    u, widths : ndarray (M,)
        As :func:`width_evidence`.

    Returns
    -------
    float in [-1, 1]; 0 with fewer than 5 samples.
    """
    u, w = _profile(u, widths, "widths")
    at = geometry.widest(u, w)
    return 0.0 if at < 0 else float(min(1.0, max(-1.0, 1.0 - 2.0 * at)))


def _profile(u, values, name):
    u = np.ascontiguousarray(u, dtype=float)
    v = np.ascontiguousarray(values, dtype=float)
    if u.shape != v.shape or u.ndim != 1:
        raise ValueError(f"u and {name} must be 1-D of the same shape, got {u.shape} and {v.shape}")
    return u, v


def darkness_profile(diff, origin, points):
    """The background difference along a polyline (bilinear): how dark the fish is along its middle curve.

    Parameters
    ----------
    diff : ndarray (h, w) uint8
        Background difference (fish positive) of a region of the frame.
    origin : (x0, y0)
        Frame position of ``diff``'s pixel (0, 0).
    points : ndarray (M, 2)
        Frame points (x, y).

    Returns
    -------
    ndarray (M,) float
    """
    xy = (np.asarray(points, dtype=np.float32) - np.asarray(origin, dtype=np.float32)).reshape(1, -1, 2)
    return cv2.remap(diff, xy[..., 0], xy[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel().astype(float)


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
    vx, vy = float(velocity[0]), float(velocity[1])
    ax, ay = float(first[0]) - float(second[0]), float(first[1]) - float(second[1])
    speed, n = math.hypot(vx, vy), math.hypot(ax, ay)
    if speed < min_speed or n == 0:
        return 0.0
    return (vx * ax + vy * ay) / (speed * n)


@dataclass
class Orientation:
    """The live decision of one frame.

    Attributes
    ----------
    first_is_head : bool
    evidence : float
        The frame's combined cues for the chosen orientation (< 0 contradicts it).
    by : str
        ``evidence`` (a segment's first frame), ``continuity``, or ``flip`` (the cues overturned the
        orientation that continuity carried).
    """

    first_is_head: bool
    evidence: float
    by: str


class HeadTail:
    """The head/tail decision along track segments; state persists between frames (``reset()`` forgets it).

    Parameters
    ----------
    flip_frames : float
        The flip cost, in frames of clear contrary evidence (a cue sum of 1 a frame).
    lost_frames : int
        Frames without a pose after which a track segment ends (continuity is forgotten).
    weights : dict, optional
        Weights of the cues ``width``, ``widest``, ``darkness``, ``motion``.
    """

    WEIGHTS = {"width": 1.0, "widest": 0.5, "darkness": 1.0, "motion": 1.0}
    #: frames of a segment kept for the trace back; beyond it the older half is settled
    MAX_LOG = 20000

    def __init__(self, flip_frames=8, lost_frames=5, weights=None):
        if float(flip_frames) < 1:
            raise ValueError(f"flip_frames must be >= 1, got {flip_frames}")
        if int(lost_frames) < 1:
            raise ValueError(f"lost_frames must be >= 1, got {lost_frames}")
        self.flip_cost = float(flip_frames)
        self.lost_frames = int(lost_frames)
        self.weights = dict(self.WEIGHTS, **(weights or {}))
        self.corrected = 0
        self.reset()

    def reset(self):
        """Forget the track segment (not the count of corrected frames)."""
        self._ends = None  # (end A, end B) of the previous frame, end A the chained label
        self._missing = 0
        self._cost = None  # Viterbi costs of (A is the head, B is the head)
        self._state = 0
        self._prev_centroid = None
        self._velocity = (0.0, 0.0)
        self._log = []  # per frame of the segment: (key, a_is_first, live state, back pointers)
        self._pending = []  # keys of settled frames to turn round, not yet returned by revisions()
        self._count = 0

    def lost(self):
        """Call for a frame without a pose; after ``lost_frames`` of them the segment ends."""
        self._missing += 1
        if self._missing >= self.lost_frames and self._ends is not None:
            self._ends = None
            self._prev_centroid = None
            self._velocity = (0.0, 0.0)

    def cues(self, first, second, u, widths, darkness=None):
        """The frame's cues (width, widest, darkness, motion), each > 0 for "the first vertex is the head".

        Parameters
        ----------
        first, second : array_like (2,)
            The two ends of the middle curve (x, y).
        u, widths : ndarray (M,)
            The middle curve's width profile (u sorted ascending, from the first vertex).
        darkness : ndarray (M,), optional
            The background difference at the same points (:func:`darkness_profile`).

        Returns
        -------
        dict
        """
        length = math.hypot(float(second[0]) - float(first[0]), float(second[1]) - float(first[1]))
        u, w = _profile(u, widths, "widths")
        out = {
            "width": math.tanh(geometry.front_back(u, w) / 0.05),
            "widest": widest_evidence(u, w),
            "darkness": 0.0,
            "motion": motion_evidence(self._velocity, first, second, max(0.5, 0.01 * length)),
        }
        if darkness is not None and len(darkness) == len(u):
            out["darkness"] = math.tanh(geometry.front_back(u, np.ascontiguousarray(darkness, dtype=float)) / 0.1)
        return out

    def decide(self, first, second, u, widths, centroid, darkness=None, key=None, cues=True):
        """Decide whether the first vertex is the head (the live decision).

        Parameters
        ----------
        first, second : array_like (2,)
            The two ends of the middle curve (x, y).
        u, widths : ndarray (M,)
            Width profile (see :func:`width_evidence`), u from the first vertex, sorted.
        centroid : array_like (2,)
            Blob centroid (x, y).
        darkness : ndarray (M,), optional
            :func:`darkness_profile` at the middle curve's inner points.
        key : hashable, optional
            The frame's name in :meth:`revisions` (default: a running count).
        cues : bool
            False: the frame adds no evidence (its outline is not the fish's alone, as in a merge with
            another body); the orientation follows from continuity.

        Returns
        -------
        Orientation
        """
        p0 = (float(first[0]), float(first[1]))
        p1 = (float(second[0]), float(second[1]))
        cen = (float(centroid[0]), float(centroid[1]))
        if self._prev_centroid is not None:
            vx, vy = self._velocity
            self._velocity = (0.7 * vx + 0.3 * (cen[0] - self._prev_centroid[0]), 0.7 * vy + 0.3 * (cen[1] - self._prev_centroid[1]))
        self._prev_centroid = cen
        self._missing = 0
        evidence = sum(self.weights[k] * v for k, v in self.cues(p0, p1, u, widths, darkness).items()) if cues else 0.0
        length = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        flip = self.flip_cost
        new_segment = self._ends is None
        if new_segment:
            self._settle(len(self._log))
            a_is_first = True
        else:
            (ax, ay), (bx, by) = self._ends
            d_same = math.hypot(p0[0] - ax, p0[1] - ay) + math.hypot(p1[0] - bx, p1[1] - by)
            d_swap = math.hypot(p0[0] - bx, p0[1] - by) + math.hypot(p1[0] - ax, p1[1] - ay)
            a_is_first = d_same <= d_swap
            # ends that jumped by a good part of the body could be either: switching is then cheaper
            flip *= min(1.0, abs(d_swap - d_same) / max(0.5 * length, 1e-9))
        self._ends = (p0, p1) if a_is_first else (p1, p0)
        # half the evidence that end A is the head against each hypothesis: their difference moves by the
        # evidence, and is held within the flip cost (plus a frame's evidence) by the switch
        e_a = 0.5 * (evidence if a_is_first else -evidence)
        if self._cost is None or new_segment:
            cost, back, by = [-e_a, e_a], (0, 1), "evidence"
        else:
            c0, c1 = self._cost
            s0, b0 = (c0, 0) if c0 <= c1 + flip else (c1 + flip, 1)
            s1, b1 = (c1, 1) if c1 <= c0 + flip else (c0 + flip, 0)
            cost, back, by = [s0 - e_a, s1 + e_a], (b0, b1), "continuity"
        # keep the costs small: only their difference matters
        m = min(cost)
        self._cost = [cost[0] - m, cost[1] - m]
        state = 0 if self._cost[0] <= self._cost[1] else 1
        if by == "continuity" and state != self._state:
            by = "flip"
        self._state = state
        first_is_head = (state == 0) == a_is_first
        self._count += 1
        self._log.append((self._count if key is None else key, a_is_first, state, back))
        if len(self._log) > self.MAX_LOG:
            self._settle(len(self._log) // 2)
        return Orientation(bool(first_is_head), float(evidence if first_is_head else -evidence), by)

    def _settle(self, n):
        """Trace the best path back over the segment from its cheaper end state and settle its oldest
        ``n`` frames: those whose live decision it reverses go to the pending revisions."""
        if not self._log or n <= 0:
            return
        state = 0 if self._cost[0] <= self._cost[1] else 1
        states = [0] * len(self._log)
        for i in range(len(self._log) - 1, -1, -1):
            states[i] = state
            state = self._log[i][3][state]
        turned = [key for (key, _, live, _), s in zip(self._log[:n], states[:n]) if live != s]
        self._pending += turned
        self.corrected += len(turned)
        del self._log[:n]

    def revisions(self):
        """The frames whose live decision the best path over their track segment reverses, oldest first.

        The path is traced back from the cheaper end state of the present segment (and of the segments
        that ended before it); call it at the end of a clip, or whenever a segment has ended. Frames are
        settled once: each is returned once, and their number is added to :attr:`corrected`. Segments
        longer than :data:`MAX_LOG` frames are settled half at a time as they go.

        Returns
        -------
        list
            The ``key`` of each frame to turn round (head and tail swapped).
        """
        self._settle(len(self._log))
        out, self._pending = self._pending, []
        return out

    def take_settled(self):
        """The frames settled so far that the trace back turned round, and the oldest frame still open.

        Frames before the present segment's first logged frame are settled (their segment ended, or it
        grew past :data:`MAX_LOG`); the present segment stays open. Each turned frame is returned once.

        Returns
        -------
        turned : list
            Keys of the settled frames to turn round (head and tail swapped).
        open_from : key or None
            Key of the oldest frame not yet settled (None: every frame is).
        """
        out, self._pending = self._pending, []
        return out, (self._log[0][0] if self._log else None)

    def corrections(self):
        """:attr:`corrected` plus the frames of the open segment whose live decision the best path so far
        reverses (nothing is settled: a live count of the backward revisions)."""
        if not self._log:
            return self.corrected
        state = 0 if self._cost[0] <= self._cost[1] else 1
        n = 0
        for _, _, live, back in reversed(self._log):
            n += live != state
            state = back[state]
        return self.corrected + n

