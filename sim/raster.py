"""Exact anti-aliased polygon rasterising: the area of each pixel that polygons cover, vectorised.

Each polygon edge is cut wherever it crosses a pixel boundary; each piece adds its signed area to
the pixel it lies in and to everything right of it (an accumulation buffer, summed along rows), the
scheme of signed-area font rasterisers. The result is the exact box-filtered coverage — what a
camera pixel integrates — so moving a polygon by a fraction of a pixel moves the coverage's
centroid by exactly that fraction (OpenCV's ``LINE_AA`` fill is off by up to ~0.2 px).

Polygons are weighted; overlapping polygons add (absorbance adds, see :mod:`sim.fish`), whatever
their orientation.

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel, so pixel
(i, j) covers x in [j - 0.5, j + 0.5] and y in [i - 0.5, i + 0.5].
"""

from __future__ import annotations

import cv2
import numpy as np


def coverage(polys, weights, window) -> np.ndarray:
    """Weighted area coverage of closed polygons in a pixel window.

    Parameters
    ----------
    polys : list of ndarray, shape (M_k, 2)
        Closed polygons (x, y) in image px, either orientation, M_k >= 3. They may reach beyond the
        window; only the window's pixels are returned.
    weights : sequence of float
        One weight per polygon.
    window : tuple of int
        (x0, y0, x1, y1) image pixels, end-exclusive.

    Returns
    -------
    ndarray, shape (y1 - y0, x1 - x0), float64
        Sum over polygons of weight x covered fraction of each pixel; pixel (i, j) is image pixel
        (y0 + i, x0 + j).
    """
    x0, y0, x1, y1 = (int(v) for v in window)
    w, h = x1 - x0, y1 - y0
    if w <= 0 or h <= 0:
        raise ValueError(f"window must be non-empty, got {window}")
    if len(polys) != len(weights):
        raise ValueError(f"weights must have one value per polygon ({len(polys)}), got {len(weights)}")
    if not polys:
        return np.zeros((h, w))
    sizes = np.fromiter((len(p) for p in polys), np.int64, len(polys))
    if sizes.min() < 3:
        raise ValueError("every polygon needs at least 3 vertices")
    # shift so that pixel (i, j) is the unit cell [j, j+1] x [i, i+1]
    p0 = np.concatenate(polys).astype(float) - (x0 - 0.5, y0 - 0.5)
    n_e = p0.shape[0]
    starts = np.cumsum(sizes) - sizes
    nxt = np.arange(1, n_e + 1)
    nxt[starts + sizes - 1] = starts
    p1 = p0[nxt]
    area2 = np.add.reduceat(p0[:, 0] * p1[:, 1] - p1[:, 0] * p0[:, 1], starts)
    wt = np.repeat(np.where(area2 > 0, -1.0, 1.0) * np.asarray(weights, float), sizes)
    d = p1 - p0
    # parameters t along each edge where it crosses x = integer or y = integer
    lo = np.floor(np.minimum(p0, p1)) + 1.0
    cnt = np.maximum(np.ceil(np.maximum(p0, p1)) - lo, 0.0).astype(np.int64).ravel()
    rep = np.repeat(np.arange(2 * n_e), cnt)
    first = np.cumsum(cnt) - cnt
    k = lo.ravel()[rep] + (np.arange(rep.size) - first[rep])
    t_cross = (k - p0.ravel()[rep]) / d.ravel()[rep]
    edges = np.arange(n_e)
    t = np.concatenate([np.zeros(n_e), np.ones(n_e), t_cross])
    e = np.concatenate([edges, edges, rep >> 1])
    order = np.argsort(e * 2.0 + t)
    t, e = t[order], e[order]
    same = e[1:] == e[:-1]
    ee = e[1:][same]
    tm = 0.5 * (t[1:] + t[:-1])[same]
    dt = (t[1:] - t[:-1])[same]
    # each piece lies in one cell: its signed height times the cell's share right of its middle
    px, py, dx, dy_e = p0[:, 0][ee], p0[:, 1][ee], d[:, 0][ee], d[:, 1][ee]
    mx = px + tm * dx
    my = py + tm * dy_e
    j = np.floor(mx).astype(np.int64)
    i = np.floor(my).astype(np.int64)
    dy = dt * dy_e * wt[ee]
    frac = mx - j
    # pieces left of the window cover all of its row to their right: they count in column 0
    left = j < 0
    j[left] = 0
    frac[left] = 0.0
    stride = w + 2
    keep = (i >= 0) & (i < h) & (j < w)
    idx = (i * stride + j)[keep]
    dy, frac = dy[keep], frac[keep]
    acc = np.bincount(np.concatenate([idx, idx + 1]), np.concatenate([dy * (1.0 - frac), dy * frac]),
                      minlength=h * stride).astype(np.float64, copy=False)
    # running sums along each row (cv2.integral is the fastest cumulative sum at hand)
    run = cv2.integral(acc[: h * stride].reshape(h, stride), sdepth=cv2.CV_64F)
    return run[1:, 1 : w + 1] - run[:-1, 1 : w + 1]


def polygon_area(poly) -> float:
    """Area of a simple polygon (px^2), shoelace formula, either orientation."""
    p = np.asarray(poly, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))
