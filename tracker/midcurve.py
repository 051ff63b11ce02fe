"""Steps 5 and 6 of the Virtual fish pipeline: fin filtering and the middle curve.

Fin filtering (the paper). Of side A keep only the points that are the closest point of A to some
point of B (minA), and of B those closest to some point of A (minB). A side fin or a reflection bulges
out of one side: no point of the other side has its bulge as nearest, so it drops out.

Middle curve (the paper). The midpoints (A_m + B_k) / 2 of the minimum-distance pairs, ordered along
the body, smoothed, extended to both vertices. Pairs inside the vertex caps (where every point's
nearest partner is the vertex itself) are left out, since their midpoints leave the body axis.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
Both sides run from the first vertex to the second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class FinFilter:
    """Which side points survive fin filtering, and every point's nearest partner on the other side.

    Attributes
    ----------
    keep_a, keep_b : ndarray (int)
        Sorted indices into A (minA) and into B (minB).
    nearest_in_b : ndarray (Na,) int
        For every A point, the index of its closest B point.
    nearest_in_a : ndarray (Nb,) int
        For every B point, the index of its closest A point.
    """

    keep_a: np.ndarray
    keep_b: np.ndarray
    nearest_in_b: np.ndarray
    nearest_in_a: np.ndarray

    @property
    def kept_fraction_a(self) -> float:
        return self.keep_a.size / max(1, self.nearest_in_b.size)

    @property
    def kept_fraction_b(self) -> float:
        return self.keep_b.size / max(1, self.nearest_in_a.size)


def fin_filter(a, b):
    """Fin filtering with two k-d trees (scipy ``cKDTree``).

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2)
        The two sides (x, y), each running from vertex to vertex.

    Returns
    -------
    FinFilter
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
        raise ValueError(f"a must have shape (Na >= 2, 2), got {a.shape}")
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 2:
        raise ValueError(f"b must have shape (Nb >= 2, 2), got {b.shape}")
    _, nearest_in_a = cKDTree(a).query(b)
    _, nearest_in_b = cKDTree(b).query(a)
    return FinFilter(np.unique(nearest_in_a), np.unique(nearest_in_b), nearest_in_b, nearest_in_a)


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
    m = p.shape[0]
    half = min(w // 2, (m - 1) // 2)
    if half < 1:
        return p.copy()
    c = np.concatenate([np.zeros((1, 2)), np.cumsum(p, axis=0)])
    i = np.arange(m)
    rad = np.minimum(np.minimum(i, m - 1 - i), half)
    return (c[i + rad + 1] - c[i - rad]) / (2 * rad + 1)[:, None]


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


def middle_curve(a, b, fins, caps=(0, 0, 0, 0), smooth=7):
    """Midpoints of the minimum-distance pairs, ordered along the body, smoothed, vertex to vertex.

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2)
        The sides, both from the first vertex (a[0] == b[0]) to the second (a[-1] == b[-1]).
    fins : FinFilter
        From :func:`fin_filter` on the same sides.
    caps : tuple of 4 int
        Points of A and of B within the first vertex's cap, then of A and of B within the second's.
    smooth : int
        Moving-average window (points).

    Returns
    -------
    MiddleCurve
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    na, nb = a.shape[0], b.shape[0]
    ia = np.concatenate([fins.keep_a, fins.nearest_in_a[fins.keep_b]])
    ib = np.concatenate([fins.nearest_in_b[fins.keep_a], fins.keep_b])
    ca0, cb0, ca1, cb1 = (int(c) for c in caps)
    inside = (ia >= ca0) & (ib >= cb0) & (ia <= na - 1 - ca1) & (ib <= nb - 1 - cb1)
    ia, ib = ia[inside], ib[inside]
    if ia.size < 2:
        return MiddleCurve(False, reason="sides do not match (fewer than 2 pairs between the vertex caps)")
    u = 0.5 * (ia / (na - 1) + ib / (nb - 1))
    key = ia * (nb + 1) + ib
    key, first = np.unique(key, return_index=True)
    ia, ib, u = ia[first], ib[first], u[first]
    order = np.argsort(u, kind="stable")
    ia, ib, u = ia[order], ib[order], u[order]
    mids = 0.5 * (a[ia] + b[ib])
    widths = np.hypot(*(a[ia] - b[ib]).T)
    inner = moving_average(np.concatenate([a[:1], mids, a[-1:]]), smooth)[1:-1]
    pts = np.concatenate([a[:1], inner, a[-1:]])
    return MiddleCurve(True, points=pts, u=u, widths=widths, pairs=int(ia.size))
