"""The fish's own frame for the midlines of a straight run (the Virtual fish paper's second step).

The frame has its x axis along the body axis, pointing from snout to tail, and its origin on the line
the snout travels along: either one frame for the whole run (:func:`run_axis`), or, for runs that
drift slowly, a frame per instant from one-beat moving means of the snout position and the
snout-to-tail direction (:func:`local_frames`; a mean over a whole beat cancels the beat itself); y is the signed perpendicular distance from that line, with the
handedness of image coordinates (a rotation, no reflection: for a fish lying along image +x, body y is
image y, i.e. down). Positions along the body are the midline's arc-length fractions (the 21 midline
points are evenly spaced by arc length, so point i sits at x = i / 20) and lateral displacements are in
body lengths.
"""

from __future__ import annotations

import numpy as np

from rig import body


def run_axis(head, midlines, travelled=False):
    """Axis of a straight run.

    Parameters
    ----------
    head : ndarray (T, 2)
        Head (snout) positions, image pixels (x right, y down).
    midlines : ndarray (T, K, 2)
        Midlines, snout first, image pixels.
    travelled : bool
        When the fish swam along the run, the axis is the line fitted to the head positions (oriented
        snout to tail); otherwise the mean snout-to-tail direction through the mean head position.

    Returns
    -------
    origin : ndarray (2,)
        A point on the snout's line.
    axis : ndarray (2,)
        Unit vector, snout to tail.
    """
    head = np.asarray(head, dtype=float)
    mid = np.asarray(midlines, dtype=float)
    if head.ndim != 2 or head.shape[1] != 2 or mid.ndim != 3 or mid.shape[0] != head.shape[0]:
        raise ValueError(f"head (T, 2) and midlines (T, K, 2) must match, got {head.shape} and {mid.shape}")
    chord = mid[:, -1] - mid[:, 0]
    unit = chord / np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    mean_dir = unit.mean(axis=0)
    if np.linalg.norm(mean_dir) < 1e-9:
        raise ValueError("midlines: no consistent body axis")
    mean_dir /= np.linalg.norm(mean_dir)
    origin = head.mean(axis=0)
    if travelled and head.shape[0] >= 2:
        axis = np.linalg.svd(head - origin, full_matrices=False)[2][0]
        if axis @ mean_dir < 0:
            axis = -axis
        return origin, axis
    return origin, mean_dir


def _moving_mean(a, window):
    """Centred moving mean over ``window`` rows ('valid' part only), shape (T - window + 1, ...)."""
    c = np.cumsum(np.concatenate([np.zeros((1,) + a.shape[1:]), a], axis=0), axis=0)
    return (c[window:] - c[:-window]) / window


def local_frames(head, midlines, window):
    """A body frame per instant: one-beat moving means of the snout position and the snout-to-tail
    unit vector.

    Parameters
    ----------
    head : ndarray (T, 2)
        Snout positions, image pixels (x right, y down).
    midlines : ndarray (T, K, 2)
        Midlines, snout first, image pixels.
    window : int
        Frames in one tail beat (>= 1).

    Returns
    -------
    origins : ndarray (T, 2)
    axes : ndarray (T, 2)
        Unit vectors, snout to tail.
    inside : ndarray (T,) bool
        Frames whose window lies wholly inside the run (the others are NaN).
    """
    head = np.asarray(head, dtype=float)
    mid = np.asarray(midlines, dtype=float)
    t = head.shape[0]
    w = int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    origins = np.full((t, 2), np.nan)
    axes = np.full((t, 2), np.nan)
    inside = np.zeros(t, dtype=bool)
    if w > t:
        return origins, axes, inside
    chord = mid[:, -1] - mid[:, 0]
    unit = chord / np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    o = _moving_mean(head, w)
    a = _moving_mean(unit, w)
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    lo = (w - 1) // 2
    origins[lo : lo + o.shape[0]] = o
    axes[lo : lo + o.shape[0]] = a
    inside[lo : lo + o.shape[0]] = True
    return origins, axes, inside


def to_body_frame(midlines, origin, axis, length=None):
    """Lateral displacements of midlines in a run's body frame.

    Parameters
    ----------
    midlines : ndarray (T, K, 2)
        Midlines, snout first, K points evenly spaced by arc length, image pixels.
    origin, axis : ndarray (2,) or (T, 2)
        From :func:`run_axis` (one frame) or :func:`local_frames` (one per midline).
    length : float, optional
        Body length (px). Default: the median arc length of the midlines.

    Returns
    -------
    ndarray (T, K)
        Lateral displacement (body lengths) at arc-length fractions ``linspace(0, 1, K)``.
    """
    mid = np.asarray(midlines, dtype=float)
    if mid.ndim != 3 or mid.shape[2] != 2:
        raise ValueError(f"midlines must have shape (T, K, 2), got {mid.shape}")
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    if a.ndim == 2:
        a = a[:, None, :]
    if length is None:
        seg = np.linalg.norm(np.diff(mid, axis=1), axis=2).sum(axis=1)
        length = float(np.median(seg))
    if not length > 0:
        raise ValueError(f"length must be > 0, got {length}")
    o = np.asarray(origin, dtype=float)
    d = mid - (o[:, None, :] if o.ndim == 2 else o)
    lateral = a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]
    return lateral / length


def body_positions(k=body.K_MIDLINE):
    """Arc-length fractions of the K midline points, shape (K,)."""
    return np.linspace(0.0, 1.0, int(k))
