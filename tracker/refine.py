"""Step 4 of the Virtual fish pipeline: vertex refinement, and the two sides of the fish between the vertices.

Vertex refinement (the paper). Near a vertex the contour is a parabola and, walking away from the vertex
along one side, the closest point of the other side is its first point; where the sides run parallel it
is not. The first index where that happens is r; the same from the other side gives l; the vertex is
moved to (l + r) / 2, measured in arc length (:func:`refine_vertex`, compiled in
:func:`tracker.geometry.refine_vertex`).

The contour C is then split at the refined vertices h and t into the sides A = C(h..t) and
B = C(h..t backward), both running from vertex h to vertex t (:func:`split_sides`). Fin filtering and
the middle curve see every third point of each side's middle; the points within each vertex cap and a
few more keep the full resolution, so the ends of the middle curve are as precise as the vertices.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from tracker import geometry
from tracker.vertices import check_points

#: sides keep every THIN-th point between the vertex caps, and PAD points more than each cap at full resolution
THIN, PAD = 3, 4


@dataclass
class RefinedVertex:
    """A refined vertex: contour index, cap extents, and whether it refined.

    Attributes
    ----------
    ok : bool
        False when the sides never went parallel within the search span (the estimate is kept).
    index : int
        Contour index of the vertex.
    forward, backward : int
        How many contour points forward (index + 1, ...) and backward the vertex cap reaches (the paper's
        r and l, measured from the refined vertex).
    reason : str
    """

    ok: bool
    index: int
    forward: int = 0
    backward: int = 0
    reason: str = ""

    def __bool__(self):
        return self.ok


def _arc(pts):
    """Arc length from point 0 to point i of a closed contour, shape (P + 1,) (the last: the perimeter)."""
    return geometry.closed_arc(pts)


def _refined(pts, arc, index, span, tol, iterations):
    ok, idx, fwd, bwd = geometry.refine_vertex(pts, arc, int(index), int(span), int(tol), int(iterations))
    if not ok:
        return RefinedVertex(False, int(idx), int(fwd), int(bwd), reason="vertex did not refine (sides never parallel)")
    return RefinedVertex(True, int(idx), int(fwd), int(bwd))


def refine_vertex(points, index, span=None, tol=1, iterations=3):
    """The paper's vertex refinement: centre the vertex in the parabolic cap of the contour.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    index : int
        Estimated vertex (contour index).
    span : int, optional
        Points searched on each side (default P / 5, at most (P - 1) // 2, at least 3).
    tol : int
        How many of the other side's first points still count as "the first one" (pixel steps).
    iterations : int
        Repeats while the vertex still moves.

    Returns
    -------
    RefinedVertex
        Falsy with a reason when the sides never go parallel within ``span`` (the estimate is kept).
    """
    pts = check_points(points)
    p = pts.shape[0]
    span = int(min(max(4, p // 5) if span is None else span, (p - 1) // 2))
    if span < 3:
        raise ValueError(f"span must be >= 3, got {span}")
    return _refined(pts, _arc(pts), index, span, tol, iterations)


def split_sides(points, h, t):
    """Split a closed contour at vertices h and t into two sides that both run from vertex h to vertex t.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    h, t : int
        Distinct contour indices (taken modulo P).

    Returns
    -------
    a : ndarray (Na, 2)
        C(h), C(h+1), ..., C(t) (forward, wrapping).
    b : ndarray (Nb, 2)
        C(h), C(h-1), ..., C(t) (backward, wrapping).
    """
    pts = np.asarray(points)
    p = pts.shape[0]
    h, t = int(h) % p, int(t) % p
    if h == t:
        raise ValueError("h and t must be different contour indices")
    if h < t:
        return pts[h : t + 1], np.concatenate((pts[h::-1], pts[: t - 1 : -1]))
    return np.concatenate((pts[h:], pts[: t + 1])), pts[t : h + 1][::-1]


@functools.lru_cache(maxsize=4096)
def _thin_index(m, k1, k2, step):
    """Indices of a side of ``m`` points that keep its first ``k1`` and last ``k2`` points and every
    ``step``-th point between, and their fractions along the side, i / (m - 1) (cached per size; the
    arrays are shared, never written)."""
    if m - k1 - k2 <= 2 * step:
        idx = np.arange(m)
    else:
        idx = np.concatenate((np.arange(k1), np.arange(k1, m - k2, step), np.arange(m - k2, m)))
    return idx, idx / max(m - 1, 1)


@dataclass
class Sides:
    """The two refined vertices and the sides between them, or why there are none (falsy with ``reason``).

    Attributes
    ----------
    ok : bool
    first, second : RefinedVertex
        The vertices; both sides run from ``first`` to ``second``.
    a, b : ndarray (Na, 2), (Nb, 2) float
        The sides (x, y), thinned between the caps; ``a[0] == b[0]`` is the first vertex, ``a[-1] ==
        b[-1]`` the second.
    positions : tuple of 2 ndarray (Na,), (Nb,)
        Each side point's fraction along its unthinned side (0 at the first vertex, 1 at the second).
    reason : str
    """

    ok: bool
    first: RefinedVertex | None = None
    second: RefinedVertex | None = None
    a: np.ndarray | None = None
    b: np.ndarray | None = None
    positions: tuple | None = None
    reason: str = ""

    def __bool__(self):
        return self.ok


def refine_vertices(points, i, j, thin=THIN):
    """The refinement step as the tracker runs it: both vertices refined, the contour split into sides.

    Parameters
    ----------
    points : ndarray (P, 2) float
        The thinned, smoothed contour (:class:`tracker.contour.Contour` ``points``).
    i, j : int
        The vertex estimate (:func:`tracker.vertices.estimate_vertices`).
    thin : int
        Keep every ``thin``-th side point between the caps (1: all).

    Returns
    -------
    Sides
    """
    pts = check_points(points)
    p = pts.shape[0]
    span = max(4, min(p // 6, 30))
    arc = _arc(pts)
    v1 = _refined(pts, arc, i, span, 1, 3)
    v2 = _refined(pts, arc, j, span, 1, 3)
    if v1.index == v2.index:
        return Sides(False, v1, v2, reason="vertices collapsed into one")
    a, b = split_sides(pts, v1.index, v2.index)
    k1 = max(v1.forward, v1.backward) + PAD
    k2 = max(v2.forward, v2.backward) + PAD
    ia, pa = _thin_index(a.shape[0], k1, k2, max(1, int(thin)))
    ib, pb = _thin_index(b.shape[0], k1, k2, max(1, int(thin)))
    return Sides(True, v1, v2, a[ia], b[ib], (pa, pb))
