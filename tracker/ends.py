"""Where the two ends of an oriented middle curve lie: the snout tip and the sub-pixel edges.

A contour vertex is a boundary pixel: on a blunt snout it lands beside the tip, and a low threshold puts
it a pixel or so outside the fish. So the head end goes to the contour's extreme point along the head's
axis (the snout tip, :func:`extreme_point`), and each end then to the half-contrast level of the
background difference along the axis (:func:`half_level_crossing`), a sub-pixel edge. A half-level edge
lies inside a sharply rounded snout, so the head end then goes to the tip the difference's mass puts it
at (:func:`snout_tip`), sub-pixel along and across.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from tracker import geometry

#: :func:`snout_tip` gives up where its second look still finds the head turned from its grid by more than
#: SETTLED_SLOPE (a head that is no parabola: two dark eyes in grainy light), or moves the tip across the
#: given axis by more than MAX_ACROSS_PX
SETTLED_SLOPE, MAX_ACROSS_PX = 0.1, 1.0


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


def snout_tip(image, point, direction, cut_px=2.5, back_px=5.6, half_px=7.6, step=0.5):
    """The snout tip from the mass of the background difference around it: sub-pixel along and across.

    A half-level edge lies inside a sharply rounded tip: the blur and the pixel footprint spread its few
    pixels outwards, so the difference on the axis falls below half before the tip (0.65 px inside on a
    70 px fish). Blur keeps mass: on a grid in the head's frame (u along ``direction`` from ``point``, v
    across) each row's sum is the fish's width there times its contrast. With the snout a parabola near
    its tip, the area beyond a cut k px behind the tip is 2/3 k times the width at the cut, so the tip lies
    1.5 A / W beyond the cut ``cut_px`` behind ``point`` (the contrast cancels). Across, the tip lies on the
    line fitted through the rows' centroids from ``back_px`` behind ``point`` (each row weighed by its mass,
    within its own width of the line). Those centroids run parallel to the head's axis through the point
    furthest along ``direction``, which is the tip only when ``direction`` is the axis: so the grid is
    turned onto the line's direction and the tip measured again. The zero level is the mean of the rows
    2.5 to 4 px ahead.

    Parameters
    ----------
    image : ndarray (h, w)
        Difference image (fish positive), pixel (i, j) at (x, y) = (j, i) in its own coordinates.
    point : array_like (2,)
        A point near the tip on the head's axis (x, y), in the image's coordinates (the half-level edge).
    direction : array_like (2,)
        Unit vector pointing out of the fish along its axis.
    cut_px : float
        How far behind ``point`` the cut lies (px): beyond twice the blur, within the snout's rounded part.
    back_px : float
        How far behind ``point`` the rows for the line across reach (px; at least ``cut_px``).
    half_px : float
        Half-width of the grid across (px): more than the head's half-width plus the blur.
    step : float
        Grid spacing (px).

    Returns
    -------
    (float, float) or None
        The tip, None when the grid leaves the image or the mass is not a tip's (see
        :data:`SETTLED_SLOPE`).
    """
    px, py = float(point[0]), float(point[1])
    dx, dy = float(direction[0]), float(direction[1])
    grid = _grid(float(cut_px), float(back_px), float(half_px), float(step))
    img = np.asarray(image)
    first = _tip_once(img, px, py, dx, dy, grid, float(cut_px), float(step))
    if first is None:
        return None
    # the rows' centroids run parallel to the head's axis: turn the grid onto it and measure again
    tx, ty, slope = first
    n = math.hypot(1.0, slope)
    dx, dy = (dx - slope * dy) / n, (dy + slope * dx) / n
    second = _tip_once(img, tx, ty, dx, dy, grid, float(cut_px), float(step))
    if second is None or abs(second[2]) > SETTLED_SLOPE:
        return None
    across = abs((second[0] - px) * -float(direction[1]) + (second[1] - py) * float(direction[0]))
    return None if across > MAX_ACROSS_PX else second[:2]


def _tip_once(image, px, py, dx, dy, grid, cut_px, step):
    """One measurement of :func:`snout_tip` on a grid along (dx, dy) from (px, py): (x, y, slope) or
    None, the slope that of the rows' centroids across against u."""
    us, vs, n_ahead = grid
    h, w = image.shape
    nx, ny = -dy, dx
    corners_x = [px + u * dx + v * nx for u in (us[0], us[-1]) for v in (vs[0], vs[-1])]
    corners_y = [py + u * dy + v * ny for u in (us[0], us[-1]) for v in (vs[0], vs[-1])]
    if min(corners_x) < 0 or min(corners_y) < 0 or max(corners_x) > w - 1 or max(corners_y) > h - 1:
        return None
    d = geometry.grid_samples(image, px, py, dx, dy, us, vs)
    ok, u, v, slope = geometry.tip_from_mass(d, us, vs, n_ahead, cut_px, step)
    if not ok:
        return None
    return px + u * dx + v * nx, py + u * dy + v * ny, slope


@functools.lru_cache(maxsize=64)
def _grid(cut_px, back_px, half_px, step):
    """The grid of :func:`snout_tip`: u from -max(cut_px, back_px) to 4 px, v across +-half_px, and how
    many rows lie at u >= 2.5 (the zero level's)."""
    us = np.arange(-max(cut_px, back_px), 4.0 + 1e-9, step)
    vs = np.arange(-half_px, half_px + 1e-9, step)
    return us, vs, int(np.count_nonzero(us >= 2.5 - 1e-9))

def place_ends(poly, contour, head_index, diff=None, origin=(0, 0), level=0.0, snout=True):
    """Place both ends of an oriented middle curve: the snout tip, then the sub-pixel edge of each end.

    Each end's direction is taken along the curve without that end's own vertex, from the point about
    max(4, 0.1 L) px of arc before it (L the curve's arc length); the snout goes to the contour's extreme
    point along it, then each end to the half-contrast edge of the background difference along the same
    direction (within 3 px), and the snout from there to :func:`snout_tip` (within 3 px; cut at 0.04 L,
    2.5 to 6 px, rows across from 0.08 L back). An end moves only when it stays within 0.1 L + 3 px of
    where it was.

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
    snout : bool
        Whether the snout goes on to :func:`snout_tip` (not on a foreground mask such as MOG2's, whose
        extent is the mask's, not the fish's).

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
                if end == 0 and snout:
                    tip = snout_tip(diff, (px - ox, py - oy), (dx, dy), min(6.0, max(2.5, 0.04 * length)),
                                    0.08 * length, max(7.0, 0.08 * length + 2.0))
                    if tip is not None and math.hypot(tip[0] + ox - px, tip[1] + oy - py) < 3.0:
                        px, py = tip[0] + ox, tip[1] + oy
        if math.hypot(px - ex, py - ey) <= reach:
            poly[end] = (px, py)
    return poly


def extend_tail(poly, length, cut_at, reach):
    """A head-to-tail middle curve whose tail ends at another body, run on straight to the fish's length.

    Where debris lies over the tail tip, the blob is cut where the debris begins (:func:`tracker.segment.
    without_foreign_cores`) and the curve stops short: its last tenth's direction carries it on by the
    missing length, when the tail end (not the head) is the end nearest a body that was cut away.

    Parameters
    ----------
    poly : ndarray (M, 2)
        Snout to tail tip (x, y), M >= 2.
    length : float
        The fish's running length (px).
    cut_at : ndarray (k, 2)
        Centres of the bodies cut from the blob (x, y).
    reach : float
        How near the tail end a cut body's centre must be (px).

    Returns
    -------
    ndarray (M or M + 1, 2)
        ``poly`` itself where it is not shorter than ``length`` or its tail is not by a cut body.
    """
    pts = np.asarray(poly, dtype=float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    arc = float(seg.sum())
    cut = np.asarray(cut_at, dtype=float).reshape(-1, 2)
    if not length > arc or cut.shape[0] == 0 or arc <= 0:
        return pts
    d_tail = np.hypot(*(cut - pts[-1]).T).min()
    d_head = np.hypot(*(cut - pts[0]).T).min()
    if d_tail > reach or d_tail >= d_head:
        return pts
    back = np.concatenate([[0.0], np.cumsum(seg[::-1])])
    k = min(int(np.searchsorted(back, 0.1 * arc)), pts.shape[0] - 1)
    direction = pts[-1] - pts[-1 - k]
    norm = math.hypot(*direction)
    if norm <= 0:
        return pts
    return np.vstack([pts, pts[-1] + direction * ((length - arc) / norm)])
