"""The stride (body lengths swum per tail beat) as a line in the tail-beat amplitude, fitted from the
per-beat values of :mod:`animator.extract`, with the rule that decides whether the beats support a slope."""

from __future__ import annotations

import math

import numpy as np

#: the stride's slope in tail amplitude (:func:`stride_fit`) needs this many whole beats,
STRIDE_MIN_BEATS = 8
#: this spread of their tail amplitudes (standard deviation over mean),
STRIDE_MIN_SPREAD = 0.05
#: and a slope this many standard errors from zero
STRIDE_MIN_T = 3.0
#: shortest stride the slope may give over the beats' amplitudes (body lengths per beat)
STRIDE_MIN_BL = 0.05


def stride_fit(freq_hz, speed_bl_s, amplitude_bl):
    """The stride (body lengths per beat) as a line in the tail-beat amplitude, from per-beat values.

    Least squares of ``speed = f * (s0 + s1 * (A - A_ref))`` over the beats: the constant stride's fit
    (``speed = f * stride``) with a slope in the beat's tail amplitude A (half peak-to-peak, body
    lengths). ``A_ref`` is the f^2-weighted mean of the amplitudes, which makes the two terms
    orthogonal, so ``s0`` is the constant stride (:attr:`animator.extract.LearnData.stride_bl`) whether
    or not the slope is kept.

    The slope is kept only when the beats support it: at least :data:`STRIDE_MIN_BEATS` beats with
    finite values, amplitudes spread by at least :data:`STRIDE_MIN_SPREAD` (std / mean), the slope at
    least :data:`STRIDE_MIN_T` standard errors from zero, and a stride of at least
    :data:`STRIDE_MIN_BL` over the beats' amplitudes; otherwise ``s1`` is 0 and ``why`` says which
    failed. The per-beat values overlap (each beat runs from a crossing to the next one of the same
    direction, half a beat after the last one began), so they are not independent: the t of 3 rather
    than 2 leaves room for that, and a slope found in noise would make the virtual fish speed up with
    its amplitude where the fish did not.

    Parameters
    ----------
    freq_hz, speed_bl_s, amplitude_bl : array_like (B,)
        Per beat: frequency (Hz), speed (body lengths/s), tail amplitude (body lengths).

    Returns
    -------
    dict
        ``s0_bl``, ``s1_bl_per_bl`` (stride change per body length of tail amplitude),
        ``amplitude_ref_bl``, ``amplitude_range_bl`` ([min, max] over the beats, or None),
        ``t_value`` (slope over its standard error, or None), ``beats``, ``sloped`` (bool), ``why``.
    """
    f, u, a = (np.asarray(v, dtype=float).ravel() for v in (freq_hz, speed_bl_s, amplitude_bl))
    ok = np.isfinite(f) & np.isfinite(u) & np.isfinite(a) & (f > 0)
    f, u, a = f[ok], u[ok], a[ok]
    n = int(f.size)
    w = f * f
    s0 = float(f @ u / w.sum()) if n else 0.0
    a_ref = float(w @ a / w.sum()) if n else float("nan")
    out = {"s0_bl": s0, "s1_bl_per_bl": 0.0, "amplitude_ref_bl": a_ref if n else None,
           "amplitude_range_bl": [float(a.min()), float(a.max())] if n else None,
           "t_value": None, "beats": n, "sloped": False, "why": ""}
    if n < STRIDE_MIN_BEATS:
        out["why"] = f"{n} beats, fewer than {STRIDE_MIN_BEATS}"
        return out
    spread = float(np.std(a) / np.mean(a)) if np.mean(a) > 0 else 0.0
    if not spread >= STRIDE_MIN_SPREAD:
        out["why"] = f"tail amplitudes spread by {spread:.3f} (std / mean), less than {STRIDE_MIN_SPREAD:g}"
        return out
    x = f * (a - a_ref)
    s1 = float(x @ u / (x @ x))
    resid = u - s0 * f - s1 * x
    se = math.sqrt(float(resid @ resid) / (n - 2) / float(x @ x))
    t_value = abs(s1) / se if se > 0 else (math.inf if s1 != 0 else 0.0)
    out["t_value"] = float(t_value) if math.isfinite(t_value) else None
    if not t_value >= STRIDE_MIN_T:
        out["why"] = f"slope {s1:.3g} is {t_value:.2f} standard errors from 0, fewer than {STRIDE_MIN_T:g}"
        return out
    lowest = min(s0 + s1 * (a.min() - a_ref), s0 + s1 * (a.max() - a_ref))
    if lowest < STRIDE_MIN_BL:
        out["why"] = f"the slope gives a stride of {lowest:.3f} BL, below {STRIDE_MIN_BL:g}"
        return out
    out.update(s1_bl_per_bl=s1, sloped=True)
    return out
