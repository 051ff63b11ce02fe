"""Step 6 of the Virtual fish pipeline: the middle curve.

The midpoints (A_m + B_k) / 2 of the minimum-distance pairs that survived fin filtering
(:mod:`tracker.fins`), ordered along the body, smoothed, extended to both vertices (the paper). Pairs
inside the vertex caps (where every point's nearest partner is the vertex itself) are left out, since
their midpoints leave the body axis, and so are pairs that do not run across the body.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
Both sides run from the first vertex to the second.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from tracker import geometry


def moving_average(points, window):
    """Moving average along a polyline with a window that shrinks at the ends (ends kept in place).

    Parameters
    ----------
    points : ndarray (M, 2)
    window : int
        Odd window length (points); 1 returns a copy.

    Returns
    -------
    ndarray (M, 2)
    """
    p = np.asarray(points, dtype=float)
    w = int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    return _moving_average(p, w)


@functools.lru_cache(maxsize=4096)
def _average_index(m, half):
    """Cumulative-sum indices and weights of a centred moving average over m points (cached per size):
    (upper index, lower index, 1 / count); the arrays are shared, never written."""
    i = np.arange(m)
    rad = np.minimum(np.minimum(i, m - 1 - i), half)
    return i + rad + 1, i - rad, 1.0 / (2 * rad + 1)


def _moving_average(p, w):
    """:func:`moving_average` without the input checks: a float (M, 2) or a 1-D (e.g. complex) array
    of M points, an int window >= 1; the ends average over the window that fits."""
    m = p.shape[0]
    half = min(w // 2, (m - 1) // 2)
    if half < 1:
        return p.copy()
    upper, lower, weight = _average_index(m, half)
    c = np.empty((m + 1,) + p.shape[1:], p.dtype)
    c[0] = 0.0
    np.add.accumulate(p, axis=0, out=c[1:])
    return (c[upper] - c[lower]) * (weight if p.ndim == 1 else weight[:, None])


@dataclass
class MiddleCurve:
    """The middle curve, or why there is none (falsy with ``reason``).

    Attributes
    ----------
    ok : bool
    points : ndarray (M, 2)
        From the first vertex to the second (x, y), smoothed, vertices included.
    u : ndarray (M - 2,)
        Position of each inner point along the body, 0 at the first vertex, 1 at the second.
    widths : ndarray (M - 2,)
        Distance between the two partners of each inner point (local body width, px).
    pairs : int
        Minimum-distance pairs used.
    reason : str
    """

    ok: bool
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    widths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pairs: int = 0
    reason: str = ""

    def __bool__(self):
        return self.ok


def middle_curve(a, b, fins, caps=(0, 0, 0, 0), smooth=7, max_cos=0.5, positions=None):
    """Midpoints of the minimum-distance pairs, ordered along the body, smoothed, vertex to vertex.

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2)
        The sides, both from the first vertex (a[0] == b[0]) to the second (a[-1] == b[-1]).
    fins : tracker.fins.FinFilter
        From :func:`tracker.fins.filter_fins` on the same sides.
    caps : tuple of 4 int
        Points of A and of B within the first vertex's cap, then of A and of B within the second's.
    smooth : int
        Moving-average window (points).
    max_cos : float
        A pair is kept only when the segment between its points is within acos(max_cos) of
        perpendicular to both sides there (a pair across the body; pairs along a fin edge or a cap are
        not).
    positions : tuple of 2 ndarray (Na,), (Nb,) float, optional
        Each side point's fraction (0-1) along its side, for ordering the pairs along the body when the
        sides were thinned unevenly; default ``i / (N - 1)``.

    Returns
    -------
    MiddleCurve
    """
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    na, nb = a.shape[0], b.shape[0]
    if positions is None:
        positions = (np.arange(na) / max(na - 1, 1), np.arange(nb) / max(nb - 1, 1))
    caps = np.array([int(c) for c in caps], np.int64)
    points, u, widths = geometry.middle_points(a, b, np.asarray(fins.nearest_in_b, np.int64), np.asarray(fins.nearest_in_a, np.int64),
                                               caps, float(max_cos), np.asarray(positions[0], float), np.asarray(positions[1], float),
                                               int(smooth))
    if u.size < 2:
        return MiddleCurve(False, reason="sides do not match (fewer than 2 pairs between the vertex caps)")
    return MiddleCurve(True, points=points, u=u, widths=widths, pairs=int(u.size))
