"""Body geometry shared by the simulator, tracker, animator and display.

Conventions (ARCHITECTURE.md):

- Points are (x, y) in image coordinates: pixels, x to the right, y down, (0, 0) the centre of the
  top-left pixel. The same functions work in tank millimetres, which keep the image's axes.
- Angles are radians, ``atan2(dy, dx)`` in the frame the points live in (clockwise seen from above in
  image coordinates).
- A midline runs from the snout tip (index 0) to the tail tip (index -1). It is resampled to K = 21
  points evenly spaced by arc length.
- The bone chain: N bones whose lengths are fractions of body length (summing to 1). Joints are the
  midline points at the cumulative fractions of its arc length: joint 0 the snout, joint N the tail tip.
  Bone k runs from joint k to joint k+1; its angle is the direction of that chord, head to tail.
- ``heading`` is where the fish faces: bone 0's angle plus pi, wrapped to (-pi, pi].
- Bends are differences of consecutive bone angles, wrapped (N-1 values).

Body-wave models work in the fish's own frame, in body lengths: x along the body from snout (0) to
tail (1), y the lateral displacement. Frequencies are in Hz, never per frame.

A little over 400 lines: it is the one place for the body's conventions and the functions that keep them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

K_MIDLINE = 21


def wrap_angle(angle):
    """Wrap angles (rad) to the interval (-pi, pi].

    Parameters
    ----------
    angle : float or ndarray
        Angles in radians.

    Returns
    -------
    float or ndarray
        The same angles in (-pi, pi].
    """
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def _as_curve(points, name="points"):
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2), got {pts.shape}")
    if pts.shape[0] < 2:
        raise ValueError(f"{name} needs at least 2 points, got {pts.shape[0]}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name} contains non-finite values")
    return pts


def cumulative_arc_length(points):
    """Cumulative arc length along a polyline.

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Polyline vertices (x, y).

    Returns
    -------
    ndarray, shape (M,)
        Arc length from the first point to each point; element 0 is 0.
    """
    pts = _as_curve(points)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    return np.concatenate(([0.0], np.cumsum(seg)))


def points_at_arc_fractions(points, fractions):
    """Points on a polyline at given fractions of its total arc length (linear interpolation).

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Polyline vertices (x, y).
    fractions : array_like, shape (J,)
        Values in [0, 1]; 0 is the first point, 1 the last.

    Returns
    -------
    ndarray, shape (J, 2)
    """
    pts = _as_curve(points)
    s = cumulative_arc_length(pts)
    total = s[-1]
    if total <= 0:
        raise ValueError("points has zero arc length")
    f = np.asarray(fractions, dtype=float)
    if np.any(f < -1e-12) or np.any(f > 1 + 1e-12):
        raise ValueError("fractions must lie in [0, 1]")
    target = np.clip(f, 0.0, 1.0) * total
    x = np.interp(target, s, pts[:, 0])
    y = np.interp(target, s, pts[:, 1])
    return np.stack([x, y], axis=-1)


def resample_by_arc_length(points, k=K_MIDLINE):
    """Resample a polyline to ``k`` points evenly spaced by arc length, keeping both ends.

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Polyline vertices (x, y), M >= 2, with non-zero total length.
    k : int
        Number of output points (>= 2).

    Returns
    -------
    ndarray, shape (k, 2)
    """
    if int(k) < 2:
        raise ValueError(f"k must be >= 2, got {k}")
    return points_at_arc_fractions(points, np.linspace(0.0, 1.0, int(k)))


def bone_fractions(n_bones, fractions=None):
    """Bone lengths as fractions of body length.

    Parameters
    ----------
    n_bones : int
        Number of bones N (>= 1).
    fractions : array_like of N floats, optional
        Relative bone lengths; normalised to sum to 1. Default: N equal bones.

    Returns
    -------
    ndarray, shape (N,)
        Positive fractions summing to 1.
    """
    n = int(n_bones)
    if n < 1:
        raise ValueError(f"n_bones must be >= 1, got {n_bones}")
    if fractions is None or len(fractions) == 0:
        return np.full(n, 1.0 / n)
    f = np.asarray(fractions, dtype=float)
    if f.shape != (n,):
        raise ValueError(f"fractions must have {n} values, got {f.size}")
    if np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError("fractions must all be positive")
    return f / f.sum()


def joint_fractions(fractions):
    """Cumulative fractions of arc length at the N+1 joints (0 at the snout, 1 at the tail tip)."""
    f = np.asarray(fractions, dtype=float)
    return np.concatenate(([0.0], np.cumsum(f) / f.sum()))


def joints(midline, fractions):
    """Joint positions on a midline.

    Parameters
    ----------
    midline : ndarray, shape (M, 2)
        Snout-to-tail polyline (x, y).
    fractions : array_like, shape (N,)
        Bone-length fractions (see :func:`bone_fractions`).

    Returns
    -------
    ndarray, shape (N + 1, 2)
        Joint 0 is the snout, joint N the tail tip.
    """
    return points_at_arc_fractions(midline, joint_fractions(fractions))


def bone_angles_from_midline(midline, fractions):
    """Bone angles (rad) of the chord from joint k to joint k+1, head to tail.

    Parameters
    ----------
    midline : ndarray, shape (M, 2)
        Snout-to-tail polyline (x, y).
    fractions : array_like, shape (N,)
        Bone-length fractions.

    Returns
    -------
    ndarray, shape (N,)
        ``atan2(dy, dx)`` of each chord, in (-pi, pi].
    """
    j = joints(midline, fractions)
    d = np.diff(j, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def chain_from_bone_angles(snout, angles, length, fractions):
    """Joint positions of a bone chain laid out from the snout.

    Parameters
    ----------
    snout : array_like, shape (2,)
        Joint 0 (x, y).
    angles : array_like, shape (N,)
        Bone angles (rad), head to tail.
    length : float
        Body length (same unit as ``snout``).
    fractions : array_like, shape (N,)
        Bone-length fractions.

    Returns
    -------
    ndarray, shape (N + 1, 2)
    """
    a = np.asarray(angles, dtype=float)
    f = bone_fractions(a.size, fractions)
    steps = (f * float(length))[:, None] * np.stack([np.cos(a), np.sin(a)], axis=-1)
    origin = np.asarray(snout, dtype=float).reshape(1, 2)
    return np.concatenate([origin, origin + np.cumsum(steps, axis=0)], axis=0)


def midline_from_bone_angles(snout, angles, length, fractions, k=K_MIDLINE):
    """A K-point midline along the straight bones of a chain (the inverse of the bone fit).

    The polyline through the joints is resampled by arc length. Every output point lies on the chain,
    but the K-point polyline cuts the corners at the joints, so measuring it again with
    :func:`bone_angles_from_midline` gives ``angles`` back only approximately (within a few degrees for
    fish-like bends; exactly for a straight chain).

    Returns
    -------
    ndarray, shape (k, 2)
    """
    return resample_by_arc_length(chain_from_bone_angles(snout, angles, length, fractions), k)


def heading_from_bones(angles):
    """Heading (rad): bone 0's angle plus pi, wrapped to (-pi, pi]."""
    return wrap_angle(float(np.asarray(angles, dtype=float)[0]) + math.pi)


def bends_from_bones(angles):
    """Bends (rad): wrapped differences of consecutive bone angles, shape (N-1,)."""
    return wrap_angle(np.diff(np.asarray(angles, dtype=float)))


def bones_from_bends(heading, bends):
    """Bone angles from a heading and N-1 bends (the inverse of the two functions above)."""
    b = np.asarray(bends, dtype=float)
    first = wrap_angle(float(heading) + math.pi)
    return wrap_angle(first + np.concatenate(([0.0], np.cumsum(b))))


# --------------------------------------------------------------------------------------------
# Body-wave models, in body lengths and Hz


def _polyval(coeffs, x):
    """P(x) = sum_i c_i x^i (coefficients lowest order first)."""
    return np.polynomial.polynomial.polyval(x, np.asarray(coeffs, dtype=float))


@dataclass(frozen=True)
class StandingWave:
    """The paper's y(x, t) = P(x) * sin(2*pi*f*t): every point of the body in phase.

    Attributes
    ----------
    coeffs : tuple of float
        P(x) = sum_i coeffs[i] * x**i, x in body lengths from the snout, y in body lengths.
    freq_hz : float
        Tail-beat frequency (Hz).
    """

    coeffs: tuple = (0.0, -0.02, 0.0, 0.12)
    freq_hz: float = 3.0

    def lateral(self, x, t):
        """Lateral displacement (body lengths) at body positions x (body lengths) and time t (s)."""
        x = np.asarray(x, dtype=float)
        return _polyval(self.coeffs, x) * math.sin(2.0 * math.pi * self.freq_hz * float(t))

    def envelope(self, x):
        """Amplitude envelope |P(x)| (body lengths)."""
        return np.abs(_polyval(self.coeffs, np.asarray(x, dtype=float)))

    @property
    def travelling_index(self):
        return 0.0


@dataclass(frozen=True)
class TravellingWave:
    """A body wave y(x, t) = A(x) * (sin(kx) cos(wt) - r cos(kx) sin(wt)), k = 2 pi / wavelength.

    With ``r`` = 1 this is A(x) * sin(kx - wt), a wave travelling from head to tail; with ``r`` = 0 it
    is a standing wave with nodes; in between its travelling index (Feeny 2008) is close to ``r``
    (exactly ``r`` when A(x) sin(kx) and A(x) cos(kx) are orthogonal with equal norms).

    Attributes
    ----------
    amp_coeffs : tuple of float
        A(x) = sum_i amp_coeffs[i] * x**i, in body lengths, x in body lengths from the snout.
    wavelength : float
        Body-wave wavelength (body lengths).
    freq_hz : float
        Tail-beat frequency (Hz).
    r : float
        Travelling part, 0 (standing) to 1 (pure travelling).
    """

    amp_coeffs: tuple = (0.02, -0.08, 0.16)
    wavelength: float = 1.0
    freq_hz: float = 3.0
    r: float = 1.0

    def lateral(self, x, t):
        """Lateral displacement (body lengths) at body positions x (body lengths) and time t (s)."""
        x = np.asarray(x, dtype=float)
        a = _polyval(self.amp_coeffs, x)
        wt = 2.0 * math.pi * self.freq_hz * float(t)
        kx = 2.0 * math.pi / self.wavelength * x
        return a * (np.sin(kx) * math.cos(wt) - self.r * np.cos(kx) * math.sin(wt))

    def envelope(self, x):
        """Upper bound of |y| at x (body lengths): |A(x)|."""
        return np.abs(_polyval(self.amp_coeffs, np.asarray(x, dtype=float)))


def body_curve(lateral, k=K_MIDLINE, samples=201):
    """An inextensible body of unit length whose lateral displacement follows ``lateral``.

    The lateral displacement is taken as a function of arc length s from the snout; x follows from
    keeping every element's length, x(s) = integral of sqrt(1 - (dy/ds)^2) ds, so the curve is
    always exactly one body length long.

    Parameters
    ----------
    lateral : callable
        ``lateral(s) -> y`` for an array of s in [0, 1] (body lengths).
    k : int
        Number of output points.
    samples : int
        Integration samples along the body.

    Returns
    -------
    ndarray, shape (k, 2)
        Body-frame midline (x along the body, y lateral), snout first, in body lengths, with the
        snout at (0, lateral(0)).
    """
    s = np.linspace(0.0, 1.0, int(samples))
    y = np.asarray(lateral(s), dtype=float)
    dy = np.gradient(y, s)
    dx = np.sqrt(np.clip(1.0 - dy**2, 0.05, 1.0))
    x = np.concatenate(([0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]) * np.diff(s))))
    curve = np.stack([x, y], axis=-1)
    return resample_by_arc_length(curve, k)


def travelling_index(lateral):
    """Travelling index of a body wave by complex orthogonal decomposition (Feeny 2008).

    Parameters
    ----------
    lateral : ndarray, shape (T, X)
        Lateral displacements y(x, t): T instants (rows) at X body positions (columns). T should
        span several beats.

    Returns
    -------
    float
        ``1 / cond([a b])`` of the dominant complex mode phi = a + ib: 0 for a standing wave, 1 for a
        pure travelling wave.
    """
    from scipy.signal import hilbert

    y = np.asarray(lateral, dtype=float)
    if y.ndim != 2 or y.shape[0] < 4 or y.shape[1] < 2:
        raise ValueError(f"lateral must have shape (T>=4, X>=2), got {y.shape}")
    y = y - y.mean(axis=0, keepdims=True)
    z = hilbert(y, axis=0)
    r = (z.conj().T @ z) / z.shape[0]
    w, v = np.linalg.eigh(r)
    phi = v[:, np.argmax(w)]
    sv = np.linalg.svd(np.stack([phi.real, phi.imag], axis=-1), compute_uv=False)
    if sv[0] <= 0:
        return 0.0
    return float(sv[-1] / sv[0])


@dataclass
class BoneChain:
    """The fish's bone chain from the ``[fish]`` config: body length and N bone fractions."""

    length_mm: float
    fractions: np.ndarray = field(default_factory=lambda: bone_fractions(8))

    @property
    def n_bones(self):
        return int(len(self.fractions))
