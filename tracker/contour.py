"""Step 2 of the Virtual fish pipeline: the fish's contour, ready for the vertex steps.

The blob's outer contour comes from Suzuki & Abe's border following (Suzuki & Abe 1985,
``cv2.findContours``, :mod:`tracker.segment`): every boundary pixel. The vertex and side steps need far
fewer points, and a pixel staircase makes false corners, so the contour is thinned to about
``max_points`` points and smoothed by a short circular moving average (:func:`prepare_contour`).

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def smooth_closed(points, window):
    """Circular moving average of a closed contour (x, y), shape kept; takes the edge off pixel staircases.

    Point i becomes the mean of points i - w // 2 to i - w // 2 + w - 1 (centred for an odd window w).

    Parameters
    ----------
    points : ndarray (P, 2) float
    window : int
        Points averaged (>= 1; 1, or a contour shorter than the window, returns the points).

    Returns
    -------
    ndarray (P, 2) float
    """
    w = int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    half = w // 2
    if half < 1 or points.shape[0] < w:
        return points
    # window sums from one cumulative sum of the contour extended by `half` points of wrap-around
    c = np.add.accumulate(np.concatenate((points[-half:], points, points[:half])), axis=0)
    p = points.shape[0]
    out = c[w - 1 : w - 1 + p].copy()  # an even window sums one point fewer than the extension holds
    out[1:] -= c[: p - 1]
    out *= 1.0 / w
    return out


@dataclass
class Contour:
    """The fish's contour for the vertex steps.

    Attributes
    ----------
    points : ndarray (P, 2) float
        Every ``step``-th boundary pixel, smoothed: point i lies near boundary pixel i * step.
    step : int
        Thinning step (>= 1).
    full : ndarray (P0, 2) int32
        Every boundary pixel (x, y), Suzuki-Abe order.
    orientation : float
        Signed area of the full contour (px^2): its sign is the orientation of both.
    """

    points: np.ndarray
    step: int
    full: np.ndarray
    orientation: float


def prepare_contour(contour, oriented_area, max_points=160, smooth=3):
    """Thin a blob's contour to about ``max_points`` points and smooth it.

    Parameters
    ----------
    contour : ndarray (P0, 2) int
        Boundary pixels (x, y) of the blob, P0 >= 12.
    oriented_area : float
        The contour's signed area (``cv2.contourArea(oriented=True)``).
    max_points : int
        Contours longer than this are thinned to every (P0 // max_points)-th point.
    smooth : int
        Circular moving-average window (points; 1: none).

    Returns
    -------
    Contour
    """
    full = np.asarray(contour)
    if full.ndim != 2 or full.shape[1] != 2 or full.shape[0] < 12:
        raise ValueError(f"contour must have shape (P >= 12, 2), got {full.shape}")
    step = max(1, full.shape[0] // int(max_points))
    pts = (full[::step] if step > 1 else full).astype(float)
    if smooth > 1:
        pts = smooth_closed(pts, smooth)
    return Contour(np.ascontiguousarray(pts), step, full, float(oriented_area))
