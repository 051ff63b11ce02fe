"""Step 8 of the Virtual fish pipeline: the bone chain fitted to the middle curve.

The middle curve is split by cumulative arc length into N pieces whose lengths follow the configured
bone fractions; a line is fitted to each piece by singular value decomposition (total least squares:
the direction of least perpendicular scatter, which holds for vertical bones where y = kx + b fails),
oriented head to tail. The first right singular vector of a piece's centred points is the principal
axis of its 2x2 scatter matrix, at angle 0.5 atan2(2 Sxy, Sxx - Syy), which is how it is computed
here. The bone angles are ``atan2(dy, dx)`` of those directions in image coordinates (pixels, x
right, y down), i.e. clockwise as seen from above the tank.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from rig import body


@functools.lru_cache(maxsize=256)
def _query(fractions, samples, k):
    """Arc-length fractions sampled by :func:`fit_chain` (k midline points, then ``samples`` per bone,
    then the N + 1 joints), and N (cached; the array is shared, never written)."""
    f = body.bone_fractions(len(fractions), fractions)
    jf = body.joint_fractions(f)
    t = np.linspace(0.0, 1.0, samples)
    where = (jf[:-1, None] + (jf[1:] - jf[:-1])[:, None] * t[None, :]).ravel()
    return np.concatenate([np.linspace(0.0, 1.0, k), np.clip(where, 0.0, 1.0), jf]), f.size


@dataclass
class Chain:
    """The fitted bone chain.

    Attributes
    ----------
    midline : ndarray (K, 2)
        The middle curve resampled to K points evenly spaced by arc length (snout first).
    bones : ndarray (N,)
        Bone angles (rad) in (-pi, pi], each the fitted line's direction pointing head to tail.
    joints : ndarray (N + 1, 2)
        Joint positions on the midline (joint 0 the snout, joint N the tail tip).
    length : float
        Arc length of ``midline`` (px), as the truth measures it.
    """

    midline: np.ndarray
    bones: np.ndarray
    joints: np.ndarray
    length: float


def fit_chain(midline, fractions, samples=9, k=body.K_MIDLINE):
    """The K-point midline and the bone angles of a head-to-tail middle curve, from one arc-length sampling.

    Parameters
    ----------
    midline : ndarray (M, 2)
        Snout to tail tip (x, y), M >= 2, non-zero length.
    fractions : array_like (N,)
        Bone-length fractions (normalised here); a tuple of floats is used as it is.
    samples : int
        Points per bone for the line fit (>= 2).
    k : int
        Points of the resampled midline (evenly spaced by arc length, both ends kept).

    Returns
    -------
    Chain
    """
    if int(samples) < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    pts = np.ascontiguousarray(midline, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"midline must have shape (M >= 2, 2), got {pts.shape}")
    key = fractions if isinstance(fractions, tuple) else tuple(float(v) for v in np.asarray(fractions, dtype=float).ravel())
    query, n = _query(key, int(samples), int(k))
    z = pts.view(np.complex128).reshape(-1)
    arc = np.empty(z.shape[0])
    arc[0] = 0.0
    np.add.accumulate(np.abs(z[1:] - z[:-1]), out=arc[1:])
    if not arc[-1] > 0:
        raise ValueError("midline must have a non-zero length")
    every = np.interp(query * arc[-1], arc, z)
    k = int(k)
    mid = every[:k]
    pieces = every[k : k + n * int(samples)].reshape(n, int(samples))
    centred = pieces - np.add.reduce(pieces, axis=1, keepdims=True) * (1.0 / int(samples))
    s2 = np.add.reduce(centred * centred, axis=1)  # Sxx - Syy + 2i Sxy
    u = np.exp(0.5j * np.arctan2(s2.imag, s2.real))
    u[(u * (pieces[:, -1] - pieces[:, 0]).conj()).real < 0] *= -1.0  # head to tail: along the piece's chord
    length = float(np.add.reduce(np.abs(mid[1:] - mid[:-1])))
    joints = every[k + n * int(samples) :]
    return Chain(mid.view(float).reshape(-1, 2).copy(), np.arctan2(u.imag, u.real), joints.view(float).reshape(-1, 2).copy(), length)


def fit_bones(midline, fractions, samples=9):
    """Bone angles and joints of a head-to-tail midline (:func:`fit_chain`).

    Returns
    -------
    angles : ndarray (N,)
    joints : ndarray (N + 1, 2)
    """
    chain = fit_chain(midline, fractions, samples)
    return chain.bones, chain.joints
