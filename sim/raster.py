"""Exact anti-aliased polygon rasterising: the area of each pixel that polygons cover, compiled.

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

import math

import numpy as np

from sim.compiled import jit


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

    Raises
    ------
    ValueError
        An empty window, a weight count that is not the polygon count, a polygon of fewer than 3
        vertices, or a vertex that is not finite.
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
    if not np.isfinite(p0).all():
        raise ValueError("polygon vertices must be finite")
    return _coverage(p0, sizes, np.asarray(weights, dtype=float), h, w)


@jit
def _coverage(p0, sizes, weights, h, w):
    """The coverage of edges ``p0`` (shifted: pixel (i, j) is the cell [j, j+1] x [i, i+1]) in an h x w
    window. Pieces go into the accumulation buffer in edge order, then along each edge, the parts of a
    piece's own cell before those of the cell to its right, as the numpy version's bincount did."""
    n_e = p0.shape[0]
    # each edge's weight, signed so that every polygon adds its weight inside whatever its orientation
    wt = np.empty(n_e)
    nxt = np.empty(n_e, np.int64)
    s = 0
    for k in range(sizes.size):
        m = sizes[k]
        area2 = 0.0
        for q in range(s, s + m):
            r = q + 1 if q + 1 < s + m else s
            nxt[q] = r
            area2 += p0[q, 0] * p0[r, 1] - p0[r, 0] * p0[q, 1]
        v = (-1.0 if area2 > 0 else 1.0) * weights[k]
        for q in range(s, s + m):
            wt[q] = v
        s += m
    stride = w + 2
    cap = 64
    idx = np.empty(cap, np.int64)
    own = np.empty(cap)
    right = np.empty(cap)
    n = 0
    ts = np.empty(64)
    for q in range(n_e):
        r = nxt[q]
        ax, ay = p0[q, 0], p0[q, 1]
        bx, by = p0[r, 0], p0[r, 1]
        dx, dy_e = bx - ax, by - ay
        # the integers strictly between the ends, in x and in y
        lox = math.floor(min(ax, bx)) + 1.0
        nx = int(max(math.ceil(max(ax, bx)) - lox, 0.0))
        loy = math.floor(min(ay, by)) + 1.0
        ny = int(max(math.ceil(max(ay, by)) - loy, 0.0))
        if nx + ny + 2 > ts.size:
            ts = np.empty(2 * (nx + ny + 2))
        # t along the edge at its start, wherever it crosses x = integer or y = integer (both runs in
        # increasing t, merged by the numpy version's sort key, edge * 2 + t) and at its end
        base = q * 2.0
        ts[0] = 0.0
        c = 1
        ux = 0
        uy = 0
        while ux < nx or uy < ny:
            tx = 0.0
            ty = 0.0
            if ux < nx:
                tx = ((lox + (ux if dx > 0 else nx - 1 - ux)) - ax) / dx
            if uy < ny:
                ty = ((loy + (uy if dy_e > 0 else ny - 1 - uy)) - ay) / dy_e
            if uy >= ny or (ux < nx and base + tx <= base + ty):
                ts[c] = tx
                ux += 1
            else:
                ts[c] = ty
                uy += 1
            c += 1
        ts[c] = 1.0
        c += 1
        wq = wt[q]
        for u in range(c - 1):
            t0, t1 = ts[u], ts[u + 1]
            tm = 0.5 * (t1 + t0)
            dt = t1 - t0
            # each piece lies in one cell: its signed height times the cell's share right of its middle
            mx = ax + tm * dx
            my = ay + tm * dy_e
            jf = math.floor(mx)
            i = int(math.floor(my))
            dy = dt * dy_e * wq
            frac = mx - jf
            j = int(jf)
            # pieces left of the window cover all of its row to their right: they count in column 0
            if j < 0:
                j = 0
                frac = 0.0
            if i < 0 or i >= h or j >= w:
                continue
            if n == cap:
                cap *= 2
                idx = _grow_int(idx, cap)
                own = _grow(own, cap)
                right = _grow(right, cap)
            idx[n] = i * stride + j
            own[n] = dy * (1.0 - frac)
            right[n] = dy * frac
            n += 1
    acc = np.zeros(h * stride)
    for u in range(n):
        acc[idx[u]] += own[u]
    for u in range(n):
        acc[idx[u] + 1] += right[u]
    # running sums along each row, through the column totals of an integral image (as cv2.integral)
    out = np.empty((h, w))
    above = np.zeros(w)
    for i in range(h):
        run = 0.0
        row = i * stride
        for j in range(w):
            run += acc[row + j]
            total = above[j] + run
            out[i, j] = total - above[j]
            above[j] = total
    return out


@jit
def _grow(a, cap):
    b = np.empty(cap)
    b[: a.size] = a
    return b


@jit
def _grow_int(a, cap):
    b = np.empty(cap, np.int64)
    b[: a.size] = a
    return b


def polygon_area(poly) -> float:
    """Area of a simple polygon (px^2), shoelace formula, either orientation."""
    p = np.asarray(poly, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))
