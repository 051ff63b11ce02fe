"""Step 3 of the Virtual fish pipeline: the vertex estimate, two contour points near the snout and the tail tip.

The paper fits the fish into a bounding rectangle along its long axis and takes the extreme points
(:func:`estimate_rect`). That breaks when the fish bends into a C (head and tail come close, the long
axis runs across the body), so the default (:func:`estimate_curvature`) takes the two sharpest convex
points of the contour, at least a quarter of the perimeter apart. A broad end (a caudal-fin edge, a blunt
snout) has two corners sharper than its middle; :func:`centre_between_corners` puts the vertex between
them. :func:`estimate_vertices` is the step as the tracker runs it.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker import geometry


def check_points(points, name="points"):
    """A closed contour as a float64 (P, 2) array with P >= 8; ValueError naming ``name`` otherwise."""
    pts = np.ascontiguousarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (P, 2), got {pts.shape}")
    if pts.shape[0] < 8:
        raise ValueError(f"{name} needs at least 8 contour points, got {pts.shape[0]}")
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


def tip_sharpness(points, k, orientation=None):
    """k-cosine sharpness of every contour point, negative on concave points (:func:`tracker.geometry.sharpness`).

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    k : int
        Offset along the contour (points), 1 <= k < P / 2.
    orientation : float, optional
        The contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    ndarray (P,)
        1 at a needle tip, -1 on a straight side, at most -1 on a concave point.
    """
    pts = check_points(points)
    k = int(k)
    if not 1 <= k < pts.shape[0] / 2:
        raise ValueError(f"k must be in [1, {pts.shape[0] // 2}), got {k}")
    if orientation is None:
        orientation = signed_area(pts)
    return geometry.sharpness(pts, k, float(orientation))


def _offset(p, share):
    """A sharpness offset of ``share`` of P points, at least 2 and below P / 2."""
    return min(max(2, int(round(share * p))), (p - 1) // 2)


def estimate_curvature(points, k=None, orientation=None):
    """Vertex estimate: the two sharpest convex contour points, more than P/4 apart along the contour.

    Parameters
    ----------
    points : ndarray (P, 2)
        Closed contour (x, y).
    k : int, optional
        Offset of :func:`tip_sharpness` (default: 10 % of P, at least 2: longer than a broad caudal-fin
        edge, so the middle of the edge is sharper than its corners).
    orientation : float, optional
        The contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    VertexPair
    """
    pts = check_points(points)
    p = pts.shape[0]
    k = _offset(p, 0.10) if k is None else min(int(k), (p - 1) // 2)
    s = tip_sharpness(pts, k, orientation)
    i = int(s.argmax())
    d = np.abs(np.arange(p) - i)
    s = np.where(np.minimum(d, p - d) > p // 4, s, -np.inf)
    j = int(s.argmax())
    if not s[j] > -np.inf:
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
        Vertex estimate(s) (contour index).
    window : int, optional
        Points searched on each side (default 8 % of P, at least 3).
    k : int, optional
        Sharpness offset (default 3 % of P, at least 2).
    min_sharpness : float
        Cosine above which a local maximum counts as a corner (-0.35: sharper than about 110 degrees).
    min_dip : float
        How much blunter than both corners the contour between them must get.
    orientation : float, optional
        The contour's :func:`signed_area` (computed when not given).

    Returns
    -------
    int or list of int
        The (possibly moved) vertex index, or one per estimate.
    """
    pts = check_points(points)
    p = pts.shape[0]
    w = max(3, int(round(0.08 * p))) if window is None else int(window)
    s = tip_sharpness(pts, _offset(p, 0.03) if k is None else min(int(k), (p - 1) // 2), orientation)
    several = np.ndim(index) > 0
    starts = np.atleast_1d(np.asarray(index, dtype=np.intp)) % p
    e = s.take(starts[:, None] + np.arange(-w - 1, w + 2), mode="wrap")
    vals = e[:, 1:-1]
    peaks = ((vals >= e[:, :-2]) & (vals >= e[:, 2:]) & (vals > min_sharpness)).tolist()
    out = []
    for i0, peak, v in zip(starts.tolist(), peaks, vals.tolist()):
        moved = i0
        lo = next((j for j in range(w - 1, -1, -1) if peak[j]), None)
        hi = next((j for j in range(w + 1, 2 * w + 1) if peak[j]), None)
        if lo is not None and hi is not None and min(v[lo : hi + 1]) < min(v[lo], v[hi]) - float(min_dip):
            moved = (i0 + int(round(0.5 * ((lo - w) + (hi - w))))) % p
        out.append(moved)
    return out if several else out[0]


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
    pts = check_points(points)
    (_, _), (rw, rh), angle = cv2.minAreaRect(pts.astype(np.float32))
    theta = np.deg2rad(angle) + (0.0 if rw >= rh else np.pi / 2)
    proj = pts @ np.array([np.cos(theta), np.sin(theta)])
    i, j = int(np.argmin(proj)), int(np.argmax(proj))
    if i == j:
        return VertexPair(False, reason="degenerate contour (no long axis)")
    return VertexPair(True, i, j)


def estimate_vertices(points, orientation=None, method="curvature", centre_broad_ends=True):
    """The vertex estimate as the tracker runs it: ``method``'s pair, broad ends centred.

    Parameters
    ----------
    points : ndarray (P, 2)
        The thinned, smoothed contour (x, y) of :func:`tracker.contour.prepare_contour`.
    orientation : float, optional
        Its :func:`signed_area` (computed when not given).
    method : {"curvature", "rect"}
    centre_broad_ends : bool
        Apply :func:`centre_between_corners` to both estimates.

    Returns
    -------
    VertexPair
    """
    pts = check_points(points)
    if orientation is None:
        orientation = signed_area(pts)
    if method == "curvature":
        pair = estimate_curvature(pts, orientation=orientation)
    elif method == "rect":
        pair = estimate_rect(pts)
    else:
        raise ValueError(f"method must be 'curvature' or 'rect', got {method!r}")
    if not pair or not centre_broad_ends:
        return pair
    i, j = centre_between_corners(pts, (pair.i, pair.j), orientation=orientation)
    return VertexPair(True, i, j)
