"""The fish's own frame while it swims, turns included (the Virtual fish paper's second step).

A swimming fish yaws with every beat and turns between beats; the beat is what the motion model needs,
so the frame must follow the fish's course but not its beat. Here the frame of frame t is one-beat
low-passes of the body's pose: its origin the low-passed centroid of the midline, its x axis the
low-passed direction of the anterior body (snout to 0.4 body lengths, the part that bends least),
pointing from snout to tail. The low-pass is a box of exactly one beat period, fractional in frames
(:func:`beat_lowpass`): its response is zero at the tail-beat frequency and at every harmonic, so a
periodic beat leaves nothing in the frame. What a slow frame still leaves in the lateral displacements
(its slow offset and angle, and a turn's C-bend) is the slow component of each body position, the same
low-pass of its lateral displacement, and is taken out (:func:`split_slow`); in turns, the C-bend that
the one-beat low-pass could not follow is taken out as well (:func:`curl_part`, used by
:func:`animator.extract.uncurl`). What remains is the beat.

What was tried, on the truth of a 12 s clip (``vfish synth`` at 120 fps, 640x512, seed 1, a 3.5 Hz
travelling wave of travelling index 0.639, turns and no pauses: 42 beats swum); held-out R^2 of the
travelling model, beats used:

- the seed's straight runs with one axis per run: R^2 0.907, 12 beats; with one-beat moving means of
  the snout and of the snout-to-tail chord (a whole number of frames): 0.994, 15 beats;
- a per-frame snout-to-tail chord as the axis: the tail tip lies on the axis, so no beat is found;
- every swimming stretch, the seed's moving-mean frame, the slow component taken out: 0.982, 39
  beats; a two-beat low-pass (the box applied twice) for the frame and the slow component follows a
  turn too slowly: 0.74;
- every swimming stretch, this frame, the slow component taken out: 0.985, 39 beats (TI 0.615), and
  with a turn's C-bend taken out too: 0.985 (TI 0.620); on seed 2, 0.990 and 0.993; at 8 Hz, 0.995 and
  0.996 on 93 beats. A low-passed snout-to-tail chord or whole-body axis instead of the anterior body
  gave the same R^2 (0.986) and TI within 0.015.

Body y is the signed perpendicular distance from the axis, with the handedness of image coordinates (a
rotation, no reflection: for a fish lying along image +x, body y is image y, i.e. down). Positions along
the body are the midline's arc-length fractions (the 21 midline points are evenly spaced by arc length,
so point i sits at x = i / 20); lateral displacements are in body lengths. Points are image pixels, x
right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import math

import numpy as np

from rig import body

#: the anterior body that gives the frame's axis: midline points from the snout to this fraction
ANTERIOR = 0.4
#: one-beat boxes in the low-pass of the frame and of the slow component (each costs a beat of a
#: stretch's ends, half at each)
FRAME_PASSES = 1
SLOW_PASSES = 1
#: a turn: the body frame turns faster than this (rad/s)
TURN_RATE = 1.0


def body_positions(k=body.K_MIDLINE):
    """Arc-length fractions of the K midline points, shape (K,)."""
    return np.linspace(0.0, 1.0, int(k))


def box_weights(width):
    """Weights of a centred box of ``width`` frames (fractional), odd length, summing to 1.

    Sample k gets the overlap of [k - 1/2, k + 1/2] with [-width/2, width/2]: the box of a whole beat
    applied to the signal held between samples, whose response is zero at the frequency of one cycle
    per ``width`` frames.
    """
    w = float(width)
    if not w >= 1.0:
        raise ValueError(f"width must be >= 1 frame, got {width}")
    half = 0.5 * w
    n = int(math.ceil(half - 0.5))
    k = np.arange(-n, n + 1, dtype=float)
    wts = np.clip(np.minimum(k + 0.5, half) - np.maximum(k - 0.5, -half), 0.0, 1.0)
    return wts / wts.sum()


def beat_lowpass(signal, valid, frames_per_beat, passes=2):
    """One-beat low-pass of a signal along axis 0, per stretch of valid frames.

    Parameters
    ----------
    signal : ndarray (T, ...)
    valid : ndarray (T,) bool
        Frames to use; each run of valid frames is filtered on its own.
    frames_per_beat : float
        Length of one tail beat in frames (fps / f), fractional.
    passes : int
        Times the box is applied (2: a triangle of two beats, with double zeros at the beat frequency).

    Returns
    -------
    ndarray (T, ...)
        NaN where the filter's window does not lie wholly inside a valid stretch.
    """
    x = np.asarray(signal, dtype=float)
    ok = np.asarray(valid, dtype=bool)
    if ok.shape != x.shape[:1]:
        raise ValueError(f"valid must have one value per row of signal, got {ok.shape} and {x.shape}")
    kernel = np.array([1.0])
    box = box_weights(frames_per_beat)
    for _ in range(int(passes)):
        kernel = np.convolve(kernel, box)
    half = kernel.size // 2
    out = np.full(x.shape, np.nan)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(int), [0]))))
    flat = x.reshape(x.shape[0], -1)
    res = out.reshape(x.shape[0], -1)
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a < kernel.size:
            continue
        seg = flat[a:b]
        # 'valid' convolution of every column at once: a sliding window over the kernel
        windows = np.lib.stride_tricks.sliding_window_view(seg, kernel.size, axis=0)
        res[a + half : b - half] = windows @ kernel[::-1]
    return out


def anterior_direction(midlines):
    """Unit direction (T, 2) of the anterior body, snout to tail: the principal axis of the midline
    points from the snout to :data:`ANTERIOR` of the body length (image pixels in, unit vectors out)."""
    mid = np.asarray(midlines, dtype=float)
    k = mid.shape[1]
    front = mid[:, : int(round(ANTERIOR * (k - 1))) + 1]
    d = front - front.mean(axis=1, keepdims=True)
    cov = np.einsum("tki,tkj->tij", d, d)
    # principal axis of a 2x2 covariance in closed form
    ang = 0.5 * np.arctan2(2 * cov[:, 0, 1], cov[:, 0, 0] - cov[:, 1, 1])
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    sign = np.sign(np.einsum("ti,ti->t", u, front[:, -1] - front[:, 0]))
    return u * np.where(sign == 0, 1.0, sign)[:, None]


def swim_frames(midlines, valid, frames_per_beat):
    """A body frame per instant that follows the course but not the beat (see the module docstring).

    Parameters
    ----------
    midlines : ndarray (T, K, 2)
        Midlines, snout first, image pixels.
    valid : ndarray (T,) bool
    frames_per_beat : float

    Returns
    -------
    origins : ndarray (T, 2)
        Low-passed midline centroids, image pixels (NaN where the filter had no whole window).
    axes : ndarray (T, 2)
        Unit vectors, snout to tail.
    """
    mid = np.asarray(midlines, dtype=float)
    if mid.ndim != 3 or mid.shape[2] != 2:
        raise ValueError(f"midlines must have shape (T, K, 2), got {mid.shape}")
    ok = np.asarray(valid, dtype=bool) & np.all(np.isfinite(mid.reshape(mid.shape[0], -1)), axis=1)
    safe = np.where(ok[:, None, None], mid, 0.0)
    origins = beat_lowpass(safe.mean(axis=1), ok, frames_per_beat, passes=FRAME_PASSES)
    axes = beat_lowpass(anterior_direction(safe), ok, frames_per_beat, passes=FRAME_PASSES)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return origins, axes


def to_body_frame(midlines, origin, axis, length):
    """Lateral displacements of midlines in a body frame.

    Parameters
    ----------
    midlines : ndarray (T, K, 2)
        Midlines, snout first, K points evenly spaced by arc length, image pixels.
    origin, axis : ndarray (2,) or (T, 2)
        One frame, or one per midline (:func:`swim_frames`).
    length : float
        Body length (px).

    Returns
    -------
    ndarray (T, K)
        Lateral displacement (body lengths) at arc-length fractions ``linspace(0, 1, K)``.
    """
    mid = np.asarray(midlines, dtype=float)
    if mid.ndim != 3 or mid.shape[2] != 2:
        raise ValueError(f"midlines must have shape (T, K, 2), got {mid.shape}")
    if not length > 0:
        raise ValueError(f"length must be > 0, got {length}")
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    if a.ndim == 2:
        a = a[:, None, :]
    o = np.asarray(origin, dtype=float)
    d = mid - (o[:, None, :] if o.ndim == 2 else o)
    lateral = a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]
    return lateral / float(length)


def turning(axes, valid, fps, frames_per_beat, rate=TURN_RATE):
    """Frames of a turn: where the body frame's axis turns faster than ``rate`` (rad/s), widened by one
    beat each side (a turn's C-bend builds up and relaxes around its fastest turning).

    Parameters
    ----------
    axes : ndarray (T, 2)
        From :func:`swim_frames` (NaN rows count as not turning).
    valid : ndarray (T,) bool
    fps : float
    frames_per_beat : float

    Returns
    -------
    ndarray (T,) bool
    """
    a = np.asarray(axes, dtype=float)
    ok = np.asarray(valid, dtype=bool) & np.all(np.isfinite(a), axis=1)
    ang = np.arctan2(np.where(ok, a[:, 1], 0.0), np.where(ok, a[:, 0], 1.0))
    step = np.angle(np.exp(1j * np.diff(ang)))
    fast = np.zeros(a.shape[0], dtype=bool)
    fast[1:] = (np.abs(step) * fps > rate) & ok[1:] & ok[:-1]
    k = int(math.ceil(frames_per_beat))
    return np.convolve(fast.astype(float), np.ones(2 * k + 1), "same") > 0.5


def curl_part(lateral):
    """The C-bend part of curves (S, K): their least-squares quadratic in the body position x (a turn's
    curvature with what a slow frame leaves, an offset and an angle), shape (S, K)."""
    y = np.asarray(lateral, dtype=float)
    x = body_positions(y.shape[-1])
    v = np.stack([np.ones_like(x), x, x * x], axis=1)
    return y @ (v @ np.linalg.pinv(v)).T


def split_slow(lateral, valid, frames_per_beat):
    """Split lateral displacements into the beat and the slow component (a turn's curvature, what the
    frame left of the course): slow = the one-beat low-pass of each body position, beat = the rest.

    Returns
    -------
    beat, slow : ndarray (T, K)
        Body lengths; NaN where the low-pass had no whole window.
    """
    slow = beat_lowpass(lateral, valid, frames_per_beat, passes=SLOW_PASSES)
    return np.asarray(lateral, dtype=float) - slow, slow
