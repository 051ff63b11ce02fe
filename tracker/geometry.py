"""The per-contour geometry of the tracker, compiled with numba: sharpness, vertex refinement, nearest pairs,
the snout tip's grid.

These loops run on every frame over a contour of about 160 points (or a grid of a few thousand samples
around the snout); compiled, they cost a few microseconds each where numpy spent most of its time in
call overhead. Each function is the one implementation of its step (no numpy twin); the step modules
(:mod:`tracker.vertices`, :mod:`tracker.refine`, :mod:`tracker.fins`, :mod:`tracker.ends`) check their
inputs and call these. The module is over 400 lines because it holds every compiled kernel, so that
they share one cache setting.

Compiled code is cached on disk (``cache=True``) so a node does not compile at every start, in
:mod:`rig.numba_cache`'s folder (systemd's ``CacheDirectory=vfish`` under the rig's units).

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

from rig.numba_cache import cache_dir, set_cache_dir  # noqa: F401 (cache_dir: where it is, for callers)

set_cache_dir()  # numba reads the folder when it is first imported

import numba  # noqa: E402
import numpy as np  # noqa: E402

_jit = numba.njit(cache=True, nogil=True)


@_jit
def sharpness(points, k, orientation):
    """k-cosine sharpness of every point of a closed contour, negative on concave points.

    For point i with a = C[i-k] - C[i] and b = C[i+k] - C[i] (indices modulo P), the sharpness is
    cos(angle(a, b)): 1 at a needle tip, -1 on a straight side. A point whose turn a x b disagrees with
    the contour's orientation (concave) gets -2 - cos, at most -1, so it never wins.

    Parameters
    ----------
    points : ndarray (P, 2) float64
        Closed contour (x, y).
    k : int
        Offset along the contour, 1 <= k < P / 2.
    orientation : float
        The contour's signed area (or its sign); 0 counts only straight turns as convex.

    Returns
    -------
    ndarray (P,) float64
    """
    p = points.shape[0]
    out = np.empty(p)
    for i in range(p):
        cx, cy = points[i, 0], points[i, 1]
        ia, ib = (i - k) % p, (i + k) % p
        ax, ay = points[ia, 0] - cx, points[ia, 1] - cy
        bx, by = points[ib, 0] - cx, points[ib, 1] - cy
        dot = ax * bx + ay * by
        turn = ay * bx - ax * by
        norm = np.sqrt((ax * ax + ay * ay) * (bx * bx + by * by))
        cos = dot / max(norm, 1e-12)
        if orientation > 0:
            convex = turn > 0
        elif orientation < 0:
            convex = turn < 0
        else:
            convex = turn == 0
        out[i] = cos if convex else -2.0 - cos
    return out


@_jit
def _cap_extents(points, c, span, tol):
    """The paper's r and l at contour index c: the first step (>= 1) forward whose nearest point on the
    backward side lies more than ``tol`` steps from the vertex, and the same backward; -1 where none."""
    p = points.shape[0]
    r = -1
    for i in range(1, span + 1):
        fx, fy = points[(c + i) % p, 0], points[(c + i) % p, 1]
        best, arg = np.inf, 0
        for j in range(span + 1):
            dx, dy = fx - points[(c - j) % p, 0], fy - points[(c - j) % p, 1]
            d = dx * dx + dy * dy
            if d < best:
                best, arg = d, j
        if arg > tol:
            r = i
            break
    lft = -1
    for j in range(1, span + 1):
        bx, by = points[(c - j) % p, 0], points[(c - j) % p, 1]
        best, arg = np.inf, 0
        for i in range(span + 1):
            dx, dy = points[(c + i) % p, 0] - bx, points[(c + i) % p, 1] - by
            d = dx * dx + dy * dy
            if d < best:
                best, arg = d, i
        if arg > tol:
            lft = j
            break
    return r, lft


@_jit
def refine_vertex(points, arc, index, span, tol, iterations):
    """The paper's vertex refinement: move a vertex to the middle of its contour cap.

    Walking forward from the vertex, r is the first point whose nearest point on the backward side is
    not one of that side's first ``tol`` + 1 points (there the sides run parallel); walking backward
    gives l. The vertex moves half-way between them in arc length (an index midpoint is biased on pixel
    chains, denser along axis-parallel runs than along diagonals), repeated while it moves.

    Parameters
    ----------
    points : ndarray (P, 2) float64
        Closed contour (x, y).
    arc : ndarray (P + 1,) float64
        Arc length from point 0 to point i (``arc[P]`` the perimeter).
    index : int
        Estimated vertex.
    span : int
        Points searched on each side, 3 <= span <= (P - 1) // 2.
    tol : int
        How many of the other side's first points still count as the first one.
    iterations : int
        At most this many moves.

    Returns
    -------
    (bool, int, int, int)
        Whether it refined (False: the sides never went parallel within ``span``), the vertex index, and
        the cap's extent forward and backward (points).
    """
    p = points.shape[0]
    perimeter = arc[p]
    idx = index % p
    r, lft = -1, -1
    for _ in range(max(1, iterations)):
        r, lft = _cap_extents(points, idx, span, tol)
        if r < 0 or lft < 0:
            return False, idx, max(r, 0), max(lft, 0)
        s0 = arc[idx]
        ahead = (arc[(idx + r) % p] - s0) % perimeter
        behind = (s0 - arc[(idx - lft) % p]) % perimeter
        half_arc = 0.5 * (ahead - behind)
        shift, best = 0, np.inf
        if half_arc >= 0:
            for t in range(r + 1):
                d = abs((arc[(idx + t) % p] - s0) % perimeter - half_arc)
                if d < best:
                    best, shift = d, t
        else:
            for t in range(lft + 1):
                d = abs((s0 - arc[(idx - t) % p]) % perimeter + half_arc)
                if d < best:
                    best, shift = d, -t
        if shift == 0:
            break
        idx = (idx + shift) % p
    half = int(round((r + lft) / 2.0))
    return True, idx, half, half


@_jit
def nearest_pairs(a, b):
    """Each point's nearest point on the other side (squared distances; ties to the lowest index).

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2) float64
        Two polylines (x, y).

    Returns
    -------
    nearest_in_b : ndarray (Na,) int64
        For every point of ``a``, the index of its closest point of ``b``.
    nearest_in_a : ndarray (Nb,) int64
        For every point of ``b``, the index of its closest point of ``a``.
    """
    na, nb = a.shape[0], b.shape[0]
    in_b = np.zeros(na, np.int64)
    in_a = np.zeros(nb, np.int64)
    best_a = np.full(nb, np.inf)
    for i in range(na):
        ax, ay = a[i, 0], a[i, 1]
        best = np.inf
        for j in range(nb):
            dx, dy = ax - b[j, 0], ay - b[j, 1]
            d = dx * dx + dy * dy
            if d < best:
                best, in_b[i] = d, j
            if d < best_a[j]:
                best_a[j], in_a[j] = d, i
    return in_b, in_a


@_jit
def front_back(u, values):
    """(front - back) / (front + back) of the means of ``values`` over u in [0.1, 0.4] and [0.6, 0.9].

    Parameters
    ----------
    u : ndarray (M,) float64
        Position along the body, 0 at the first vertex, 1 at the second.
    values : ndarray (M,) float64
        A profile along the body (width, darkness).

    Returns
    -------
    float in [-1, 1]; 0 without samples in both ranges or with a zero sum.
    """
    f = b = 0.0
    nf = nb = 0
    for i in range(u.shape[0]):
        if 0.1 <= u[i] <= 0.4:
            f += values[i]
            nf += 1
        elif 0.6 <= u[i] <= 0.9:
            b += values[i]
            nb += 1
    if nf == 0 or nb == 0:
        return 0.0
    f, b = f / nf, b / nb
    return (f - b) / (f + b) if f + b > 0 else 0.0


@_jit
def widest(u, widths):
    """u of the widest point of a width profile smoothed over ~1/8 of its samples (odd, centred window),
    among the points with 0.05 < u < 0.95; -1 with fewer than 5 samples or none inside."""
    m = widths.shape[0]
    if m < 5:
        return -1.0
    half = max(1, m // 8) // 2
    best, at = -np.inf, -1.0
    for i in range(m):
        if not 0.05 < u[i] < 0.95:
            continue
        s = 0.0
        for j in range(i - half, i + half + 1):
            if 0 <= j < m:
                s += widths[j]
        if s > best:
            best, at = s, u[i]
    return at


@_jit
def _tangent(p, i):
    """Tangent (not normalised) of an open polyline at point i: central difference over +-2 points,
    one-sided within 2 points of the ends."""
    n = p.shape[0]
    if n >= 5:
        if i < 2:
            lo, hi = 0, i + 2
        elif i >= n - 2:
            lo, hi = i - 2, n - 1
        else:
            lo, hi = i - 2, i + 2
    else:
        lo, hi = max(i - 2, 0), min(i + 2, n - 1)
    return p[hi, 0] - p[lo, 0], p[hi, 1] - p[lo, 1]


@_jit
def middle_points(a, b, nearest_in_b, nearest_in_a, caps, max_cos, pos_a, pos_b, smooth):
    """The paper's middle curve from the fin-filtered nearest pairs of two sides (see :mod:`tracker.midcurve`).

    The pairs are (i, nearest_in_b[i]) for every A point that is some B point's nearest, then
    (nearest_in_a[j], j) for every B point that is some A point's nearest; kept when both partners lie
    outside the vertex caps and the pair runs across the body (within acos(max_cos) of perpendicular to
    both sides' tangents). Their midpoints, ordered by their place along the body (stable), are
    smoothed by a centred moving average whose window shrinks at the ends, and the curve runs from
    a[0] to a[-1].

    Returns
    -------
    points : ndarray (M + 2, 2)
        The curve, vertices included (M the kept pairs; M < 2: no curve).
    u : ndarray (M,)
        Each pair's place along the body (0-1), sorted.
    widths : ndarray (M,)
        Each pair's length (px).
    """
    na, nb = a.shape[0], b.shape[0]
    hit_a = np.zeros(na, np.bool_)
    hit_b = np.zeros(nb, np.bool_)
    for j in range(nb):
        hit_a[nearest_in_a[j]] = True
    for i in range(na):
        hit_b[nearest_in_b[i]] = True
    ia = np.empty(na + nb, np.int64)
    ib = np.empty(na + nb, np.int64)
    m = 0
    for i in range(na):
        if hit_a[i]:
            ia[m], ib[m] = i, nearest_in_b[i]
            m += 1
    for j in range(nb):
        if hit_b[j]:
            ia[m], ib[m] = nearest_in_a[j], j
            m += 1
    ca0, cb0, ca1, cb1 = caps[0], caps[1], caps[2], caps[3]
    keep = np.empty(m, np.int64)
    k = 0
    for q in range(m):
        i, j = ia[q], ib[q]
        if i < ca0 or j < cb0 or i > na - 1 - ca1 or j > nb - 1 - cb1:
            continue
        vx, vy = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1]
        nv = np.sqrt(vx * vx + vy * vy)
        tx, ty = _tangent(a, i)
        if abs(vx * tx + vy * ty) > max_cos * nv * np.sqrt(tx * tx + ty * ty):
            continue
        tx, ty = _tangent(b, j)
        if abs(vx * tx + vy * ty) > max_cos * nv * np.sqrt(tx * tx + ty * ty):
            continue
        keep[k] = q
        k += 1
    u = np.empty(k)
    for q in range(k):
        u[q] = 0.5 * (pos_a[ia[keep[q]]] + pos_b[ib[keep[q]]])
    order = np.argsort(u, kind="mergesort")
    us = np.empty(k)
    widths = np.empty(k)
    mids = np.empty((k, 2))
    for r in range(k):
        q = keep[order[r]]
        i, j = ia[q], ib[q]
        us[r] = u[order[r]]
        mids[r, 0] = 0.5 * (a[i, 0] + b[j, 0])
        mids[r, 1] = 0.5 * (a[i, 1] + b[j, 1])
        dx, dy = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1]
        widths[r] = np.sqrt(dx * dx + dy * dy)
    points = np.empty((k + 2, 2))
    points[0, 0], points[0, 1] = a[0, 0], a[0, 1]
    points[k + 1, 0], points[k + 1, 1] = a[na - 1, 0], a[na - 1, 1]
    half = min(smooth // 2, (k - 1) // 2) if k > 0 else 0
    for r in range(k):
        rad = min(r, k - 1 - r, half)
        sx = sy = 0.0
        for t in range(r - rad, r + rad + 1):
            sx += mids[t, 0]
            sy += mids[t, 1]
        points[r + 1, 0] = sx / (2 * rad + 1)
        points[r + 1, 1] = sy / (2 * rad + 1)
    return points, us, widths


@_jit
def extreme_point(points, index, dx, dy, window, tol):
    """Mean of the contour points within ``window`` indices of ``index`` (modulo P) whose projection on
    (dx, dy) is within ``tol`` of the largest: the contour's extreme point along a direction, sub-pixel."""
    p = points.shape[0]
    w = min(window, (p - 1) // 2)
    top = -np.inf
    for t in range(index - w, index + w + 1):
        q = t % p
        v = points[q, 0] * dx + points[q, 1] * dy
        if v > top:
            top = v
    sx = sy = 0.0
    n = 0
    for t in range(index - w, index + w + 1):
        q = t % p
        if points[q, 0] * dx + points[q, 1] * dy >= top - tol:
            sx += points[q, 0]
            sy += points[q, 1]
            n += 1
    return sx / n, sy / n


@_jit
def grid_samples(image, px, py, dx, dy, us, vs):
    """Bilinear samples (float64; rows along ``us``, columns along ``vs``) of ``image`` at the points
    (px, py) + u (dx, dy) + v (-dy, dx): a grid turned onto the direction (dx, dy), every point within
    [0, w - 1] x [0, h - 1] (the caller checks the grid's corners); pixel (i, j) at (x, y) = (j, i)."""
    h, w = image.shape
    nx, ny = -dy, dx
    out = np.empty((us.shape[0], vs.shape[0]))
    for i in range(us.shape[0]):
        for j in range(vs.shape[0]):
            x = px + us[i] * dx + vs[j] * nx
            y = py + us[i] * dy + vs[j] * ny
            x0, y0 = min(int(np.floor(x)), w - 1), min(int(np.floor(y)), h - 1)
            x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
            fx, fy = x - x0, y - y0
            top = (1.0 - fx) * image[y0, x0] + fx * image[y0, x1]
            bottom = (1.0 - fx) * image[y1, x0] + fx * image[y1, x1]
            out[i, j] = (1.0 - fy) * top + fy * bottom
    return out


@_jit
def tip_from_mass(d, us, vs, n_ahead, cut_px, step):
    """The snout tip on a grid of the background difference in the head's frame (:func:`tracker.ends.snout_tip`).

    ``d`` is sampled at (u, v) = (``us[i]``, ``vs[j]``), u along the head's axis, and its last ``n_ahead``
    rows (ahead of the tip) give the zero level. The tip lies 1.5 A / W beyond the row at -``cut_px``
    (A the mass beyond that row, W the row's mass); across, on the line fitted (weighted least squares,
    twice) through the rows' centroids, each row's within its width + 1.5 px of the line. Returns (ok, u, v,
    slope): ok False where the mass is not a tip's.
    """
    rows, cols = d.shape[0] - n_ahead, d.shape[1]
    zero = 0.0
    for i in range(rows, d.shape[0]):
        for j in range(cols):
            zero += d[i, j]
    zero /= n_ahead * cols
    diff = np.empty((rows, cols))
    mass = np.empty(rows)
    peak = -np.inf
    for i in range(rows):
        s = 0.0
        for j in range(cols):
            x = d[i, j] - zero
            diff[i, j] = x
            s += x
            peak = max(peak, x)
        mass[i] = s * step  # width x contrast, row by row
    i0 = 0
    while i0 < rows and us[i0] < -cut_px - 1e-9:
        i0 += 1
    if i0 >= rows or mass[i0] <= 0.0:
        return False, 0.0, 0.0, 0.0
    area = 0.5 * mass[i0]
    for i in range(i0 + 1, rows):
        area += mass[i]
    area *= step
    if area <= 0.0:
        return False, 0.0, 0.0, 0.0
    k = 1.5 * area / mass[i0]
    if not 0.0 < k < 2.0 * cut_px + 3.0:
        return False, 0.0, 0.0, 0.0
    u = us[i0] + k
    peak = max(peak, 1e-9)
    slope = offset = 0.0
    total = np.empty(rows)
    centroid = np.empty(rows)
    for it in range(2):
        n_good = 0
        sw = swx = swy = 0.0
        for i in range(rows):
            line = offset + slope * us[i]
            reach = 0.5 * max(mass[i] / peak, 0.0) + 1.5
            t = c = 0.0
            for j in range(cols):
                if abs(vs[j] - line) <= reach:
                    t += diff[i, j]
                    c += diff[i, j] * vs[j]
            total[i] = t
            if t > 0.2 * peak:
                centroid[i] = c / t
                n_good += 1
                sw += t
                swx += t * us[i]
                swy += t * centroid[i]
        if n_good < 4:
            return False, 0.0, 0.0, 0.0
        xm, ym = swx / sw, swy / sw
        sxx = sxy = 0.0
        for i in range(rows):
            if total[i] > 0.2 * peak:
                sxx += total[i] * (us[i] - xm) * (us[i] - xm)
                sxy += total[i] * (us[i] - xm) * (centroid[i] - ym)
        slope = sxy / sxx
        offset = ym - slope * xm
    v = offset + slope * u
    if abs(v) > cut_px or abs(slope) > 0.5:
        return False, 0.0, 0.0, 0.0
    return True, u, v, slope


@_jit
def closed_arc(points):
    """Arc length from point 0 to point i of a closed contour, shape (P + 1,) (the last: the perimeter)."""
    p = points.shape[0]
    arc = np.empty(p + 1)
    arc[0] = 0.0
    s = 0.0
    for i in range(p):
        q = (i + 1) % p
        dx = points[q, 0] - points[i, 0]
        dy = points[q, 1] - points[i, 1]
        s += np.sqrt(dx * dx + dy * dy)
        arc[i + 1] = s
    return arc
