"""Steps 5 and 6 of the Virtual fish pipeline: fin filtering and the middle curve.

Fin filtering (the paper). Of side A keep only the points that are the closest point of A to some
point of B (minA), and of B those closest to some point of A (minB). A side fin or a reflection bulges
out of one side: no point of the other side has its bulge as nearest, so it drops out.

Middle curve (the paper). The midpoints (A_m + B_k) / 2 of the minimum-distance pairs, ordered along
the body, smoothed, extended to both vertices. Pairs inside the vertex caps (where every point's
nearest partner is the vertex itself) are left out, since their midpoints leave the body axis.

Vertices on the axis (an improvement on the paper for real and rendered pixels). A contour vertex is a
boundary pixel: on a broad, straight caudal-fin edge it lands on a corner, and a low threshold puts it
a pixel or so outside the fish. So the middle curve's end is extended along its own direction until it
leaves the contour (:func:`ray_exit`), and that point is moved to the half-contrast level of the
background difference along the same ray (:func:`half_level_crossing`), a sub-pixel edge.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
Both sides run from the first vertex to the second.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np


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


def nearest_pairs(a, b):
    """Each point's nearest point on the other side, from one squared-distance matrix.

    For the ~50-300 points of a side one (Na, Nb) matrix is a handful of vectorised numpy calls, far
    cheaper than building k-d trees. Ties go to the lowest index.

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2) float
        The two sides (x, y); not checked (internal hot path).

    Returns
    -------
    nearest_in_b : ndarray (Na,) int
        For every A point, the index of its closest B point.
    nearest_in_a : ndarray (Nb,) int
        For every B point, the index of its closest A point.
    """
    dx = a[:, 0, None] - b[None, :, 0]
    dy = a[:, 1, None] - b[None, :, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return dx.argmin(axis=1), dx.argmin(axis=0)


def fin_filter(a, b):
    """Fin filtering: keep the points of each side that are the nearest of some point of the other.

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
    return _fin_filter(a, b)


def _fin_filter(a, b):
    """:func:`fin_filter` without the input checks (float (N, 2) sides)."""
    nearest_in_b, nearest_in_a = nearest_pairs(a, b)
    hit_a = np.zeros(a.shape[0], bool)
    hit_a[nearest_in_a] = True
    hit_b = np.zeros(b.shape[0], bool)
    hit_b[nearest_in_b] = True
    return FinFilter(hit_a.nonzero()[0], hit_b.nonzero()[0], nearest_in_b, nearest_in_a)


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


def _tangents(p, k=2):
    """Unit tangents of an open polyline by central differences over +-k points (one-sided at the ends)."""
    n = p.shape[0]
    i = np.arange(n)
    d = p[np.minimum(i + k, n - 1)] - p[np.maximum(i - k, 0)]
    return d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]


def middle_curve(a, b, fins, caps=(0, 0, 0, 0), smooth=7, max_cos=0.5, positions=None):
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
    # points as complex numbers x + iy (a free view of contiguous (N, 2) floats): one ufunc call per
    # vector operation instead of one per coordinate
    za = np.ascontiguousarray(a, dtype=float).view(np.complex128).reshape(-1)
    zb = np.ascontiguousarray(b, dtype=float).view(np.complex128).reshape(-1)
    na, nb = za.shape[0], zb.shape[0]
    ia = np.concatenate((fins.keep_a, fins.nearest_in_a[fins.keep_b]))
    ib = np.concatenate((fins.nearest_in_b[fins.keep_a], fins.keep_b))
    ca0, cb0, ca1, cb1 = (int(c) for c in caps)
    inside = (ia >= ca0) & (ib >= cb0) & (ia <= na - 1 - ca1) & (ib <= nb - 1 - cb1)
    ia, ib = ia[inside], ib[inside]
    pa, pb = za[ia], zb[ib]
    v = pa - pb
    # |cos| between the pair and each side's tangent (central difference over +-2 points, one-sided at
    # the ends): with q = v conj(t), Re q = v.t and |q| = |v| |t|, so nothing is normalised
    c = float(max_cos)
    q = v * _side_tangents(za)[ia].conj()
    across = np.abs(q.real) <= c * np.abs(q)
    q = v * _side_tangents(zb)[ib].conj()
    across &= np.abs(q.real) <= c * np.abs(q)
    if np.count_nonzero(across) < 2:
        return MiddleCurve(False, reason="sides do not match (fewer than 2 pairs between the vertex caps)")
    ia, ib, pa, pb, v = ia[across], ib[across], pa[across], pb[across], v[across]
    # mutual nearest pairs come twice (from A and from B): they count double in the smoothing, which
    # suits them, being the most reliable
    if positions is None:
        u = 0.5 * (ia / (na - 1) + ib / (nb - 1))
    else:
        u = 0.5 * (positions[0][ia] + positions[1][ib])
    order = u.argsort(kind="stable")
    u = u[order]
    mids = (pa[order] + pb[order]) * 0.5
    widths = np.abs(v[order])
    inner = _moving_average(mids, smooth)
    z = np.empty(inner.size + 2, np.complex128)
    z[0], z[-1] = za[0], za[-1]
    z[1:-1] = inner
    pts = z.view(float).reshape(-1, 2)
    return MiddleCurve(True, points=pts, u=u, widths=widths, pairs=int(ia.size))


def _side_tangents(z):
    """Tangents (not normalised) of a complex polyline by central differences over +-2 points, one-sided
    within 2 points of the ends (the same as :func:`_tangents`, before normalising), shape (N,)."""
    n = z.shape[0]
    t = np.empty_like(z)
    if n >= 5:
        t[2:-2] = z[4:] - z[:-4]
        t[:2] = z[2:4] - z[0]
        t[-2:] = z[-1] - z[-4:-2]
    else:
        i = np.arange(n)
        t[:] = z[np.minimum(i + 2, n - 1)] - z[np.maximum(i - 2, 0)]
    return t


def ray_exit(origin, direction, contour):
    """Where a ray from inside a closed contour first crosses it (the body axis leaving the fish).

    Parameters
    ----------
    origin : array_like (2,)
        Start (x, y), inside the contour.
    direction : array_like (2,)
        Ray direction (need not be unit length, must be non-zero).
    contour : ndarray (P, 2)
        Closed contour (x, y); its polygon is the chain of segments between consecutive points.

    Returns
    -------
    ndarray (2,) or None
        The nearest crossing at a positive distance, None when the ray crosses no segment.
    """
    o = np.asarray(origin, dtype=float)
    d = np.asarray(direction, dtype=float)
    c = np.asarray(contour, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 3:
        raise ValueError(f"contour must have shape (P >= 3, 2), got {c.shape}")
    if not np.any(d):
        raise ValueError("direction must be non-zero")
    e = np.roll(c, -1, axis=0) - c
    w = c - o
    denom = d[0] * e[:, 1] - d[1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
        u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / denom
    ok = (denom != 0) & (s > 1e-9) & (u >= 0.0) & (u <= 1.0)
    if not ok.any():
        return None
    return o + d * float(s[ok].min())


def end_direction(points, back_px):
    """Unit direction of a polyline at its last point, from the point about ``back_px`` of arc before it.

    Parameters
    ----------
    points : ndarray (M, 2)
        Polyline (x, y), M >= 2.
    back_px : float
        Arc length over which the direction is taken (px, > 0).

    Returns
    -------
    ndarray (2,) or None
        None when the polyline has no length.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
        raise ValueError(f"points must have shape (M >= 2, 2), got {p.shape}")
    seg = np.hypot(*np.diff(p, axis=0).T)
    back = np.cumsum(seg[::-1])
    j = int(np.searchsorted(back, float(back_px)))
    j = min(j, back.size - 1)
    d = p[-1] - p[-2 - j]
    n = float(np.hypot(*d))
    return d / n if n > 0 else None


def half_level_crossing(image, point, direction, inside_px=4.0, outside_px=3.0, step=0.5, background=0.0):
    """Sub-pixel edge along a ray: where the image falls to half-way between its inside level and ``background``.

    Samples ``image`` (bilinear) along ``point + s * direction`` for s in [-inside_px, outside_px]; the
    inside level is the largest sample with s <= -1. Returns the last downward crossing of the half level.

    Parameters
    ----------
    image : ndarray (h, w)
        Difference image (fish positive), pixel (i, j) at (x, y) = (j, i) in its own coordinates.
    point : array_like (2,)
        A point near the edge (x, y), in the image's coordinates.
    direction : array_like (2,)
        Unit vector pointing out of the fish.

    Returns
    -------
    ndarray (2,) or None
        The edge point, None when the samples leave the image or show no crossing.
    """
    img = np.asarray(image)
    h, w = img.shape
    s = np.arange(-float(inside_px), float(outside_px) + 1e-9, float(step))
    pts = np.asarray(point, dtype=float)[None, :] + s[:, None] * np.asarray(direction, dtype=float)[None, :]
    xy = pts.astype(np.float32)
    if xy.min() < 0 or xy[:, 0].max() > w - 1 or xy[:, 1].max() > h - 1:
        return None
    v = cv2.remap(img, xy[None, :, 0], xy[None, :, 1], cv2.INTER_LINEAR).ravel().astype(float)
    inside = v[s <= -1.0]
    level = 0.5 * (float(inside.max()) + float(background))
    above = v >= level
    down = np.nonzero(above[:-1] & ~above[1:])[0]
    if down.size == 0:
        return None
    i = int(down[-1])
    t = (v[i] - level) / max(v[i] - v[i + 1], 1e-9)
    return pts[i] + t * (pts[i + 1] - pts[i])


@functools.lru_cache(maxsize=64)
def _ray(inside_px, outside_px, step):
    """The ray offsets s of :func:`_half_level_crossing` as floats, and how many of them are <= -1."""
    s = np.arange(-float(inside_px), float(outside_px) + 1e-9, float(step))
    return s.tolist(), int(np.count_nonzero(s <= -1.0))


def _half_level_crossing(image, px, py, dx, dy, background=0.0, inside_px=4.0, outside_px=3.0, step=0.5):
    """:func:`half_level_crossing` with the point and direction as floats, no checks (hot path).

    The ~15 samples are few enough that plain Python floats beat numpy calls; the positions, the
    interpolated values and the crossing are the same numbers.

    Returns
    -------
    (float, float) or None
        The edge (x, y) in the image's coordinates.
    """
    s, n_inner = _ray(inside_px, outside_px, step)
    h, w = image.shape
    xs = [px + si * dx for si in s]
    ys = [py + si * dy for si in s]
    # the samples lie on a segment: its two ends bound them
    if min(xs[0], xs[-1]) < 0 or min(ys[0], ys[-1]) < 0 or max(xs[0], xs[-1]) > w - 1 or max(ys[0], ys[-1]) > h - 1:
        return None
    maps = np.array((xs, ys), np.float32)
    v = cv2.remap(image, maps[0:1], maps[1:2], cv2.INTER_LINEAR).ravel().tolist()
    level = 0.5 * (float(max(v[:n_inner])) + float(background))
    # the last downward crossing: a sample at or above the level followed by one below it
    for i in range(len(v) - 2, -1, -1):
        if v[i] >= level > v[i + 1]:
            break
    else:
        return None
    vi, vj = float(v[i]), float(v[i + 1])
    t = (vi - level) / max(vi - vj, 1e-9)
    return xs[i] + t * (xs[i + 1] - xs[i]), ys[i] + t * (ys[i + 1] - ys[i])
