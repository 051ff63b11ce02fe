"""Where the two ends of an oriented middle curve lie: the snout tip and the sub-pixel edges.

A contour vertex is a boundary pixel: on a blunt snout it lands beside the tip, and a low threshold puts
it a pixel or so outside the fish. So the head end goes to the contour's extreme point along the head's
axis (the snout tip, :func:`extreme_point`), and each end then to the half-contrast level of the
background difference along the axis (:func:`half_level_crossing`), a sub-pixel edge.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from tracker import geometry


def extreme_point(points, index, direction, window, tol=0.5):
    """The contour's extreme point along ``direction`` near a vertex: a snout tip, sub-pixel.

    Among the contour points within ``window`` indices of ``index``, those whose projection on
    ``direction`` is within ``tol`` px of the largest are averaged.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    index : int
        Vertex index.
    direction : array_like (2,)
        Unit vector pointing out of the fish along its axis.
    window : int
        Points searched on each side (>= 0).
    tol : float
        Projection tolerance (px).

    Returns
    -------
    ndarray (2,)
    """
    pts = np.ascontiguousarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise ValueError(f"points must have shape (P >= 3, 2), got {pts.shape}")
    if int(window) < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    return np.array(geometry.extreme_point(pts, int(index), float(direction[0]), float(direction[1]), int(window), float(tol)))


@functools.lru_cache(maxsize=64)
def _ray(inside_px, outside_px, step):
    """The ray offsets s of :func:`half_level_crossing` as floats, and how many of them are <= -1."""
    s = np.arange(-float(inside_px), float(outside_px) + 1e-9, float(step))
    return s.tolist(), int(np.count_nonzero(s <= -1.0))


def half_level_crossing(image, point, direction, background=0.0, inside_px=4.0, outside_px=3.0, step=0.5):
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
    background : float
        The image's level outside the fish.

    Returns
    -------
    (float, float) or None
        The edge point, None when the samples leave the image or show no crossing.
    """
    s, n_inner = _ray(inside_px, outside_px, step)
    h, w = image.shape
    px, py = float(point[0]), float(point[1])
    dx, dy = float(direction[0]), float(direction[1])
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


def place_ends(poly, contour, head_index, diff=None, origin=(0, 0), level=0.0):
    """Place both ends of an oriented middle curve: the snout tip, then the sub-pixel edge of each end.

    Each end's direction is taken along the curve without that end's own vertex, from the point about
    max(4, 0.1 L) px of arc before it (L the curve's arc length); the snout goes to the contour's extreme
    point along it, then each end to the half-contrast edge of the background difference along the same
    direction (within 3 px). An end moves only when it stays within 0.1 L + 3 px of where it was.

    Parameters
    ----------
    poly : ndarray (M, 2) float
        Middle curve, snout (index 0) to tail tip, vertices included.
    contour : ndarray (P, 2) int or float
        The blob's full contour (x, y).
    head_index : int
        Contour index of the head vertex.
    diff : ndarray (h, w) uint8, optional
        Background difference around the fish (no sub-pixel edges without it).
    origin : (x0, y0)
        Frame position of ``diff``'s pixel (0, 0).
    level : float
        Background level of ``diff``.

    Returns
    -------
    ndarray (M, 2)
        The curve with its ends placed (a copy).
    """
    poly = np.array(poly, dtype=float)
    full = np.ascontiguousarray(contour, dtype=float)
    m = poly.shape[0]
    if m < 4:  # each end's run (the curve without that end) needs 3 points
        return poly
    d = poly[1:] - poly[:-1]
    arc = np.empty(m)
    arc[0] = 0.0
    np.add.accumulate(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), out=arc[1:])
    length = float(arc[-1])
    back_px = max(4.0, 0.1 * length)
    reach = 0.1 * length + 3.0
    # head: the run poly[1:] walked back from poly[1]; tail: poly[:-1] walked back from poly[-2]
    j_head = min(int((arc[2:] - arc[1]).searchsorted(back_px)), m - 3)
    j_tail = min(int((arc[m - 2] - arc[m - 3 :: -1]).searchsorted(back_px)), m - 3)
    ox, oy = float(origin[0]), float(origin[1])
    for end, frm, to in ((0, 1, 2 + j_head), (-1, m - 2, m - 3 - j_tail)):
        x0, y0 = poly[frm].tolist()
        x1, y1 = poly[to].tolist()
        dx, dy = x0 - x1, y0 - y1
        n = math.hypot(dx, dy)
        if n <= 0:
            continue
        dx, dy = dx / n, dy / n
        ex, ey = poly[end].tolist()
        px, py = ex, ey
        if end == 0:
            px, py = geometry.extreme_point(full, int(head_index), dx, dy, max(3, int(0.06 * full.shape[0])), 0.5)
        if diff is not None:
            edge = half_level_crossing(diff, (px - ox, py - oy), (dx, dy), level)
            if edge is not None and math.hypot(edge[0] + ox - px, edge[1] + oy - py) < 3.0:
                px, py = edge[0] + ox, edge[1] + oy
        if math.hypot(px - ex, py - ey) <= reach:
            poly[end] = (px, py)
    return poly
