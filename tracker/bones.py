"""Step 8 of the Virtual fish pipeline: the bone chain fitted to the middle curve.

The middle curve is split by cumulative arc length into N pieces whose lengths follow the configured
bone fractions; a line is fitted to each piece by singular value decomposition (total least squares:
the direction of least perpendicular scatter, which holds for vertical bones where y = kx + b fails),
oriented head to tail. The bone angles are ``atan2(dy, dx)`` of those directions in image coordinates
(pixels, x right, y down), i.e. clockwise as seen from above the tank.

:func:`fit_bones` and :func:`fit_chain` call ``np.linalg.svd``; the tracker's per-frame path
(:func:`_fit_chain`) takes the same first right singular vector in closed form (the principal axis of
each piece's 2x2 scatter matrix), which gives the same angles to 1e-15 rad at a fraction of the cost.
"""

from __future__ import annotations

import functools

import numpy as np

from rig import body


def fit_bones(midline, fractions, samples=9):
    """Bone angles of a head-to-tail midline by an SVD line fit per piece.

    Parameters
    ----------
    midline : ndarray (M, 2)
        Snout to tail tip (x, y), M >= 2, non-zero length.
    fractions : array_like (N,)
        Bone lengths as fractions of body length (normalised here).
    samples : int
        Points sampled evenly by arc length along each piece (>= 2).

    Returns
    -------
    angles : ndarray (N,)
        Bone angles (rad) in (-pi, pi], each the fitted line's direction pointing head to tail.
    joints : ndarray (N + 1, 2)
        Joint positions on the midline (joint 0 the snout, joint N the tail tip).
    """
    if int(samples) < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    f = body.bone_fractions(len(fractions), fractions)
    jf = body.joint_fractions(f)
    t = np.linspace(0.0, 1.0, int(samples))
    where = (jf[:-1, None] + (jf[1:] - jf[:-1])[:, None] * t[None, :]).ravel()
    pts = body.points_at_arc_fractions(midline, np.clip(where, 0.0, 1.0)).reshape(f.size, int(samples), 2)
    centred = pts - pts.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    direction = vt[:, 0, :]
    chord = pts[:, -1, :] - pts[:, 0, :]
    sign = np.where((direction * chord).sum(axis=1) < 0, -1.0, 1.0)
    direction = direction * sign[:, None]
    angles = np.arctan2(direction[:, 1], direction[:, 0])
    joints = np.concatenate([pts[:, 0, :], pts[-1:, -1, :]])
    return angles, joints


def fit_chain(midline, fractions, samples=9, k=body.K_MIDLINE):
    """The K-point midline and the bone angles of a head-to-tail middle curve, from one arc-length sampling.

    Parameters
    ----------
    midline : ndarray (M, 2)
        Snout to tail tip (x, y), M >= 2, non-zero length.
    fractions : array_like (N,)
        Bone-length fractions.
    samples : int
        Points per bone for the SVD line fit (>= 2).
    k : int
        Points of the resampled midline (evenly spaced by arc length, both ends kept).

    Returns
    -------
    resampled : ndarray (k, 2)
        :func:`rig.body.resample_by_arc_length` of the midline.
    angles : ndarray (N,)
        Bone angles (rad), as :func:`fit_bones`.
    """
    if int(samples) < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    query = _chain_query(fractions, samples, k)
    every = body.points_at_arc_fractions(midline, query[0])
    pts = every[int(k):].reshape(query[1], int(samples), 2)
    centred = pts - pts.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    direction = vt[:, 0, :]
    chord = pts[:, -1, :] - pts[:, 0, :]
    direction = np.where(((direction * chord).sum(axis=1) < 0)[:, None], -direction, direction)
    return every[: int(k)], np.arctan2(direction[:, 1], direction[:, 0])


def _chain_query(fractions, samples, k):
    """Arc-length fractions sampled by :func:`fit_chain` (k midline points, then ``samples`` per bone), and N."""
    return _chain_query_of(tuple(float(v) for v in np.asarray(fractions, dtype=float).ravel()), int(samples), int(k))


@functools.lru_cache(maxsize=256)
def _chain_query_of(fractions, samples, k):
    """:func:`_chain_query` for ``fractions`` as a tuple (cached; the array is shared, never written)."""
    f = body.bone_fractions(len(fractions), fractions)
    jf = body.joint_fractions(f)
    t = np.linspace(0.0, 1.0, samples)
    where = (jf[:-1, None] + (jf[1:] - jf[:-1])[:, None] * t[None, :]).ravel()
    return np.concatenate([np.linspace(0.0, 1.0, k), np.clip(where, 0.0, 1.0)]), f.size


def _fit_chain(midline, query, samples=9, k=body.K_MIDLINE):
    """:func:`fit_chain` on a checked float (M, 2) midline with a :func:`_chain_query`, no checks (hot path).

    The line of each piece is the first right singular vector of its centred points, computed in closed
    form: it is the principal eigenvector of the 2x2 scatter matrix X^T X, at angle
    0.5 atan2(2 Sxy, Sxx - Syy) (the same total least squares fit as the SVD, without the overhead of
    ``np.linalg.svd`` on eight 9x2 matrices). With the centred points as complex numbers z = x + iy,
    sum(z^2) = Sxx - Syy + 2i Sxy, so that angle is half the argument of sum(z^2).

    Returns
    -------
    resampled : ndarray (k, 2)
    angles : ndarray (N,)
    length : float
        Arc length of ``resampled`` (px).
    """
    z = np.ascontiguousarray(midline, dtype=float).view(np.complex128).reshape(-1)
    arc = np.empty(z.shape[0])
    arc[0] = 0.0
    np.add.accumulate(np.abs(z[1:] - z[:-1]), out=arc[1:])
    every = np.interp(query[0] * arc[-1], arc, z)
    mid = every[:k]
    pts = every[k:].reshape(query[1], samples)
    centred = pts - np.add.reduce(pts, axis=1, keepdims=True) * (1.0 / samples)
    s2 = np.add.reduce(centred * centred, axis=1)
    u = np.exp(0.5j * np.arctan2(s2.imag, s2.real))
    # orient each line head to tail: along its piece's chord
    u[(u * (pts[:, -1] - pts[:, 0]).conj()).real < 0] *= -1.0
    length = float(np.add.reduce(np.abs(mid[1:] - mid[:-1])))
    return mid.view(float).reshape(-1, 2), np.arctan2(u.imag, u.real), length
