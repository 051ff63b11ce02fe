"""Steps 3 and 4 of the Virtual fish pipeline: the two vertices (snout and tail tip) on the contour.

The contour C (P points, closed, Suzuki-Abe order) is split at its two vertices h < t into the sides
A = C(h..t) and B = C(t..h) (both then run from vertex h to vertex t).

Vertex estimate. The paper fits the fish into a bounding rectangle along its long axis and takes the
extreme points (:func:`estimate_rect`). That breaks when the fish bends into a C (head and tail come
close, the long axis runs across the body), so the default (:func:`estimate_curvature`) takes the two
sharpest convex points of the contour, at least a quarter of the perimeter apart.

Vertex refinement (the paper). Near a vertex the contour is a parabola and, walking away from the vertex
along one side, the closest point of the other side is its first point; where the sides run parallel it
is not. The first index where that happens is r; the same from the other side gives l; the vertex is
moved to (l + r) / 2 (:func:`refine_vertex`).

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np


def _check_points(points):
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (P, 2), got {pts.shape}")
    if pts.shape[0] < 8:
        raise ValueError(f"points needs at least 8 contour points, got {pts.shape[0]}")
    return pts


@dataclass
class VertexPair:
    """Two vertex indices on a closed contour, or why there are none (falsy with ``reason``).

    Attributes
    ----------
    ok : bool
    i, j : int
        Contour indices of the two vertices (unordered).
    reason : str
    """

    ok: bool
    i: int = -1
    j: int = -1
    reason: str = ""

    def __bool__(self):
        return self.ok


def signed_area(points):
    """Signed area of a closed polygon (shoelace; positive for counter-clockwise in x-right/y-up axes)."""
    p = np.asarray(points, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def tip_sharpness(points, k, at=None, orientation=None):
    """k-cosine sharpness of contour points, negative on concave points.

    For point i with a = C[i-k] - C[i] and b = C[i+k] - C[i], the sharpness is cos(angle(a, b)): 1 at
    a needle tip, -1 on a straight side. Concave points (turning against the contour's orientation)
    get -2 - cos (at most -1) so they never win.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    k : int
        Offset along the contour (points), 1 <= k < P / 2.
    at : ndarray of int, optional
        Only these contour indices (taken modulo P); default all.
    orientation : float, optional
        Sign of the contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    ndarray, shape (P,) or at.shape
    """
    pts = _check_points(points)
    p = pts.shape[0]
    k = int(k)
    if not 1 <= k < p / 2:
        raise ValueError(f"k must be in [1, {p // 2}), got {k}")
    i = np.arange(p) if at is None else np.asarray(at, dtype=np.intp) % p
    c = pts[i]
    a = pts[(i - k) % p] - c
    b = pts[(i + k) % p] - c
    na = np.hypot(a[:, 0], a[:, 1])
    nb = np.hypot(b[:, 0], b[:, 1])
    cos = (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) / np.maximum(na * nb, 1e-12)
    turn = a[:, 1] * b[:, 0] - a[:, 0] * b[:, 1]
    if orientation is None:
        orientation = signed_area(pts)
    convex = np.sign(turn) == np.sign(orientation)
    return np.where(convex, cos, -2.0 - cos)


def estimate_curvature(points, k=None, orientation=None):
    """Vertex estimate: the two sharpest convex contour points, at least P/4 apart along the contour.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    k : int, optional
        Offset of :func:`tip_sharpness` (default: 10 % of P, at least 2: longer than a broad caudal-fin
        edge, so the middle of the edge is sharper than its corners).
    orientation : float, optional
        Sign of the contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    VertexPair
    """
    pts = _check_points(points)
    p = pts.shape[0]
    if k is None:
        k = max(2, int(round(0.10 * p)))
    k = min(int(k), (p - 1) // 2)
    s = tip_sharpness(pts, k, orientation=orientation)
    i = int(np.argmax(s))
    idx = np.arange(p)
    d = np.abs(idx - i)
    d = np.minimum(d, p - d)
    s2 = np.where(d > p // 4, s, -np.inf)
    j = int(np.argmax(s2))
    if not np.isfinite(s2[j]):
        return VertexPair(False, reason="contour too short for two vertices")
    return VertexPair(True, i, j)


def centre_between_corners(points, index, window=None, k=None, min_sharpness=-0.35, min_dip=0.2, orientation=None):
    """Move a vertex estimate to the middle of a broad end between two corners (a caudal-fin edge, a blunt snout).

    Around ``index``, the local maxima of a short-range :func:`tip_sharpness` that are sharper than
    ``min_sharpness`` are corners; when one lies on each side of the estimate, the vertex becomes the
    contour point half-way (by index) between the nearest two, provided the contour between them is
    clearly blunter (a dip of ``min_dip`` in sharpness: a broad end, not the noise of a round one).
    Otherwise the estimate is kept.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    index : int or sequence of int
        Vertex estimate(s) (contour index); several are done in one sharpness evaluation.
    window : int, optional
        Points searched on each side (default 8 % of P).
    k : int, optional
        Sharpness offset (default 3 % of P, at least 2).
    min_sharpness : float
        Cosine above which a local maximum counts as a corner (-0.35: sharper than about 110 degrees).
    min_dip : float
        How much blunter than both corners the contour between them must get.
    orientation : float, optional
        Sign of the contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    int or list of int
        The (possibly moved) vertex index, or one per estimate.
    """
    pts = _check_points(points)
    p = pts.shape[0]
    if window is None:
        window = max(3, int(round(0.08 * p)))
    if k is None:
        k = max(2, int(round(0.03 * p)))
    k = min(int(k), (p - 1) // 2)
    w = int(window)
    several = np.ndim(index) > 0
    starts = np.atleast_1d(np.asarray(index, dtype=np.intp)) % p
    offs = np.arange(-w - 1, w + 2)
    ext_all = tip_sharpness(pts, k, at=(starts[:, None] + offs[None, :]).ravel(), orientation=orientation).reshape(starts.size, -1)
    offs = offs[1:-1]
    out = []
    for i0, ext in zip(starts, ext_all):
        vals, left, right = ext[1:-1], ext[:-2], ext[2:]
        peak = (vals >= left) & (vals >= right) & (vals > min_sharpness)
        before = offs[peak & (offs < 0)]
        after = offs[peak & (offs > 0)]
        moved = int(i0)
        if before.size and after.size:
            lo, hi = w + before[-1], w + after[0]
            if vals[lo : hi + 1].min() < min(vals[lo], vals[hi]) - float(min_dip):
                moved = (int(i0) + int(round(0.5 * (before[-1] + after[0])))) % p
        out.append(moved)
    return out if several else out[0]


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
    pts = _check_points(points)
    p = pts.shape[0]
    w = min(int(window), (p - 1) // 2)
    if w < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    near = pts[(int(index) + np.arange(-w, w + 1)) % p]
    proj = near @ np.asarray(direction, dtype=float)
    return near[proj >= proj.max() - float(tol)].mean(axis=0)


def estimate_rect(points):
    """The paper's vertex estimate: extreme contour points along the minimum-area rectangle's long axis.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).

    Returns
    -------
    VertexPair
    """
    pts = _check_points(points)
    (_, _), (rw, rh), angle = cv2.minAreaRect(pts.astype(np.float32))
    theta = np.deg2rad(angle) + (0.0 if rw >= rh else np.pi / 2)
    u = np.array([np.cos(theta), np.sin(theta)])
    proj = pts @ u
    i, j = int(np.argmin(proj)), int(np.argmax(proj))
    if i == j:
        return VertexPair(False, reason="degenerate contour (no long axis)")
    return VertexPair(True, i, j)


@dataclass
class RefinedVertex:
    """A refined vertex: contour index, cap extents l (backward) and r (forward), and whether it refined.

    Attributes
    ----------
    ok : bool
        False when the sides never went parallel within the search span (the estimate is kept).
    index : int
        Contour index of the vertex.
    forward, backward : int
        How many contour points forward (index + 1, ...) and backward the vertex cap reaches (the paper's
        r and l measured from the refined vertex).
    reason : str
    """

    ok: bool
    index: int
    forward: int = 0
    backward: int = 0
    reason: str = ""

    def __bool__(self):
        return self.ok


def _cap_extents(fwd, bwd, tol):
    """The paper's r and l: first index (>= 1) on each side whose nearest point on the other side has index > tol.

    ``fwd`` and ``bwd`` both start at the vertex; one distance matrix serves both directions. -1 where
    it never happens.
    """
    # exact squared differences (not |f|^2 + |b|^2 - 2 f.b, whose rounding breaks the ties of pixel grids at random)
    d2 = (fwd[:, 0, None] - bwd[None, :, 0]) ** 2 + (fwd[:, 1, None] - bwd[None, :, 1]) ** 2
    hit_r = np.nonzero(np.argmin(d2[1:, :], axis=1) > tol)[0]
    hit_l = np.nonzero(np.argmin(d2[:, 1:], axis=0) > tol)[0]
    r = int(hit_r[0]) + 1 if hit_r.size else -1
    lft = int(hit_l[0]) + 1 if hit_l.size else -1
    return r, lft


def refine_vertex(points, index, span=None, tol=1, iterations=3):
    """The paper's vertex refinement: centre the vertex in the parabolic cap of the contour.

    Walking forward from the vertex (side A), r is the first point whose nearest point on the backward
    side (B, starting at the vertex) is not one of B's first ``tol`` + 1 points: there the sides run
    parallel. The same walking backward gives l, and the vertex moves half-way between them, measured
    in arc length along the contour (the paper's (l + r) / 2 in indices is biased on pixel chains).

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    index : int
        Estimated vertex (contour index).
    span : int, optional
        Points searched on each side (default P / 5).
    tol : int
        How many of the other side's first points still count as "the first one" (pixel steps).
    iterations : int
        Repeats while the vertex still moves.

    Returns
    -------
    RefinedVertex
    """
    pts = _check_points(points)
    p = pts.shape[0]
    if span is None:
        span = max(4, p // 5)
    span = int(min(span, (p - 1) // 2))
    if span < 3:
        raise ValueError(f"span must be >= 3, got {span}")
    idx = int(index) % p
    steps = np.arange(span + 1)
    # arc length along the closed contour, s[i] from point 0 to point i (s[p] the perimeter)
    seg_len = np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)
    s = np.concatenate(([0.0], np.cumsum(seg_len)))
    perimeter = s[-1]
    r = lft = -1
    for _ in range(max(1, int(iterations))):
        fwd = pts[(idx + steps) % p]
        bwd = pts[(idx - steps) % p]
        r, lft = _cap_extents(fwd, bwd, tol)
        if r < 0 or lft < 0:
            return RefinedVertex(False, idx, max(r, 0), max(lft, 0), reason="vertex did not refine (sides never parallel)")
        # (l + r) / 2 measured in arc length, not in points: pixel chains are denser along axis-parallel
        # runs than along diagonals, which would bias an index midpoint toward the denser side
        ahead = (s[(idx + steps[: r + 1]) % p] - s[idx]) % perimeter
        behind = (s[idx] - s[(idx - steps[: lft + 1]) % p]) % perimeter
        half_arc = 0.5 * (ahead[-1] - behind[-1])
        if half_arc >= 0:
            shift = int(np.argmin(np.abs(ahead - half_arc)))
        else:
            shift = -int(np.argmin(np.abs(behind + half_arc)))
        if shift == 0:
            break
        idx = (idx + shift) % p
    half = int(round((r + lft) / 2.0))
    return RefinedVertex(True, idx, half, half)


def split_sides(points, h, t):
    """Split a closed contour at vertices h and t into two sides that both run from vertex h to vertex t.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    h, t : int
        Distinct contour indices.

    Returns
    -------
    a : ndarray (Na, 2)
        C(h), C(h+1), ..., C(t) (forward, wrapping).
    b : ndarray (Nb, 2)
        C(h), C(h-1), ..., C(t) (backward, wrapping).
    """
    pts = _check_points(points)
    p = pts.shape[0]
    h, t = int(h) % p, int(t) % p
    if h == t:
        raise ValueError("h and t must be different contour indices")
    na = (t - h) % p
    a = pts[(h + np.arange(na + 1)) % p]
    b = pts[(h - np.arange(p - na + 1)) % p]
    return a, b


# ------------------------------------------------------------------ internal fast paths (unchecked)
#
# The tracker calls these on every frame with a float (P, 2) contour it built itself, so they skip the
# checks of the public functions above and share what both vertices need (the contour extended by a
# wrap-around margin, its arc length), which turns modulo fancy indexing into plain slices.


def _sharpness_all(pts, k, orientation):
    """:func:`tip_sharpness` of every point of a float (P, 2) contour, 1 <= k < P / 2, no checks."""
    return _sharpness_many(pts, (k,), orientation)[0]


@functools.lru_cache(maxsize=4096)
def _sharpness_index(p, ks):
    """(index of C[i - k], index of C[i + k]) for each k of ``ks`` into a P-point contour extended by
    max(ks) points on both sides (cached per size; the arrays are shared, never written)."""
    kmax = max(ks)
    i = np.arange(p)
    return np.concatenate([i + kmax - k for k in ks]), np.concatenate([i + kmax + k for k in ks])


def _sharpness_many(pts, ks, orientation):
    """:func:`tip_sharpness` of every point for several offsets at once, shape (len(ks), P); no checks."""
    p = pts.shape[0]
    ks = tuple(ks)
    kmax = max(ks)
    index = _sharpness_index(p, ks)
    # points as complex numbers: with q = a conj(b), Re q = a.b, Im q = a_y b_x - a_x b_y (the turn) and
    # |q| = |a| |b|
    z = np.ascontiguousarray(pts, dtype=float).view(np.complex128).reshape(-1)
    ext = np.concatenate((z[p - kmax :], z, z[:kmax]))
    c = z if len(ks) == 1 else np.concatenate([z] * len(ks))
    q = (ext[index[0]] - c) * (ext[index[1]] - c).conj()
    cos = q.real / np.maximum(np.abs(q), 1e-12)
    turn = q.imag
    convex = (turn > 0) if orientation > 0 else (turn < 0) if orientation < 0 else (turn == 0)
    return np.where(convex, cos, -2.0 - cos).reshape(len(ks), p)


def _vertex_pair(pts, orientation, centre_broad_ends=True):
    """:func:`estimate_curvature` then, optionally, :func:`centre_between_corners` on both estimates.

    Parameters
    ----------
    pts : ndarray (P, 2) float
        Closed contour (x, y), P >= 8 (not checked).
    orientation : float
        Sign of the contour's signed area.
    centre_broad_ends : bool

    Returns
    -------
    VertexPair
    """
    p = pts.shape[0]
    k = min(max(2, int(round(0.10 * p))), (p - 1) // 2)
    if centre_broad_ends:
        k_corner = min(max(2, int(round(0.03 * p))), (p - 1) // 2)
        s, s_corner = _sharpness_many(pts, (k, k_corner), orientation)
    else:
        s = _sharpness_all(pts, k, orientation)
    i = int(s.argmax())
    # the second vertex: the sharpest point more than P // 4 from the first along the contour
    q = p // 4
    lo, hi = i - q, i + q  # excluded: indices within q of i (circularly), i.e. |d| <= q
    s2 = s.copy()
    if lo < 0:
        s2[: hi + 1] = -np.inf
        s2[p + lo :] = -np.inf
    elif hi >= p:
        s2[lo:] = -np.inf
        s2[: hi - p + 1] = -np.inf
    else:
        s2[lo : hi + 1] = -np.inf
    j = int(s2.argmax())
    if not s2[j] > -np.inf:
        return VertexPair(False, reason="contour too short for two vertices")
    if not centre_broad_ends:
        return VertexPair(True, i, j)
    i, j = _centre_between_corners(s_corner, (i, j))
    return VertexPair(True, i, j)


def _centre_between_corners(s, starts, min_sharpness=-0.35, min_dip=0.2):
    """:func:`centre_between_corners` with the default window on several estimates, from the sharpness
    ``s`` (P,) of every contour point at the default k (3 % of P, at least 2); no checks.

    The windows of all estimates are taken and their local maxima found in one go; the search for the
    nearest corner on each side runs on Python lists (a few dozen values).
    """
    p = s.shape[0]
    w = max(3, int(round(0.08 * p)))
    e = s.take(np.asarray(starts, dtype=np.intp)[:, None] + np.arange(-w - 1, w + 2), mode="wrap")
    vals = e[:, 1:-1]
    peaks = ((vals >= e[:, :-2]) & (vals >= e[:, 2:]) & (vals > min_sharpness)).tolist()
    out = []
    for i0, peak, v in zip(starts, peaks, vals.tolist()):
        moved = int(i0)
        lo = next((j for j in range(w - 1, -1, -1) if peak[j]), None)
        hi = next((j for j in range(w + 1, 2 * w + 1) if peak[j]), None)
        if lo is not None and hi is not None:
            if min(v[lo : hi + 1]) < min(v[lo], v[hi]) - float(min_dip):
                moved = (int(i0) + int(round(0.5 * ((lo - w) + (hi - w))))) % p
        out.append(moved)
    return out


class _Contour:
    """A float (P, 2) contour extended by ``margin`` points of wrap-around on both sides, with its arc length.

    ``ext[margin + i]`` is contour point i for i in [-margin, P + margin); ``arc[margin + i]`` the arc
    length from point -margin to it (unwrapped, so differences along the extension need no modulo).
    """

    def __init__(self, pts, margin):
        p = pts.shape[0]
        m = min(int(margin), p)
        self.pts, self.p, self.margin = pts, p, m
        self.ext = ext = np.concatenate((pts[p - m :], pts, pts[:m]))
        d = ext[1:] - ext[:-1]
        arc = np.empty(ext.shape[0])
        arc[0] = 0.0
        np.cumsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), out=arc[1:])
        self.arc = arc


def _refine(contour, index, span, tol=1, iterations=3):
    """:func:`refine_vertex` on a :class:`_Contour` whose margin is at least ``span`` (3 <= span <= (P - 1) // 2)."""
    p, m, ext, arc = contour.p, contour.margin, contour.ext, contour.arc
    idx = int(index) % p
    r = lft = -1
    for _ in range(max(1, int(iterations))):
        c = idx + m
        fwd = ext[c : c + span + 1]
        bwd = ext[c - span : c + 1][::-1]
        dx = fwd[:, 0, None] - bwd[None, :, 0]
        dy = fwd[:, 1, None] - bwd[None, :, 1]
        dx *= dx
        dy *= dy
        dx += dy
        hit_r = (dx[1:, :].argmin(axis=1) > tol).nonzero()[0]
        hit_l = (dx[:, 1:].argmin(axis=0) > tol).nonzero()[0]
        r = int(hit_r[0]) + 1 if hit_r.size else -1
        lft = int(hit_l[0]) + 1 if hit_l.size else -1
        if r < 0 or lft < 0:
            return RefinedVertex(False, idx, max(r, 0), max(lft, 0), reason="vertex did not refine (sides never parallel)")
        # (l + r) / 2 measured in arc length, as refine_vertex
        s0 = arc[c]
        half_arc = 0.5 * ((arc[c + r] - s0) - (s0 - arc[c - lft]))
        if half_arc >= 0:
            shift = int(np.abs(arc[c : c + r + 1] - (s0 + half_arc)).argmin())
        else:
            shift = -int(np.abs(arc[c - lft : c + 1][::-1] - (s0 + half_arc)).argmin())
        if shift == 0:
            break
        idx = (idx + shift) % p
    half = int(round((r + lft) / 2.0))
    return RefinedVertex(True, idx, half, half)


def _split_sides(pts, h, t):
    """:func:`split_sides` without the checks (h != t, both in [0, P))."""
    if h < t:
        a = pts[h : t + 1]
        b = np.concatenate((pts[h::-1], pts[: t - 1 : -1]))
    else:
        a = np.concatenate((pts[h:], pts[: t + 1]))
        b = pts[t : h + 1][::-1]
    return a, b


def _extreme_point(pts, index, dx, dy, window, tol=0.5):
    """:func:`extreme_point` with the direction as floats, no checks (float (P, 2) contour, window >= 0)."""
    p = pts.shape[0]
    w = min(int(window), (p - 1) // 2)
    i0, i1 = int(index) - w, int(index) + w + 1
    near = pts[i0:i1] if i0 >= 0 and i1 <= p else pts.take(np.arange(i0, i1), axis=0, mode="wrap")
    proj = near[:, 0] * dx + near[:, 1] * dy
    top = near[proj >= np.maximum.reduce(proj) - float(tol)]
    return np.add.reduce(top, axis=0) / top.shape[0]
