"""Tail beats: zero crossings and extremes of the tail tip's lateral displacement, the beat phase, and
the outgoing / returning phases of the Virtual fish paper.

The tail-tip signal y(t) (body lengths, in the body frame of a swimming stretch) crosses zero going up at
beat phase 0 (mod 2 pi) and going down at pi; its extremes are at pi/2 and 3 pi/2. The phase is
linear in time between these knots, so an asymmetric beat still has its extremes at quarter phases.
Within each half beat, the *outgoing* phase runs from zero to the extreme (the paper's concave curves),
the *returning* phase from the extreme back to zero (convex curves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

OUTGOING = 0
RETURNING = 1


@dataclass
class BeatPhase:
    """The beat phase of one run. Falsy (with ``reason``) when fewer than three crossings were found.

    Attributes
    ----------
    phase : ndarray (T,)
        Beat phase (rad), continuous, NaN outside the first..last knot.
    crossing_t : ndarray (C,)
        Zero-crossing times (s).
    crossing_phase : ndarray (C,)
        Their phases (multiples of pi; even multiples going up).
    reason : str
        Why no phase was found ('' when it was).
    """

    phase: np.ndarray
    crossing_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    crossing_phase: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reason: str = ""

    def __bool__(self):
        return not self.reason


def zero_crossings(t, y, hysteresis):
    """Zero crossings of a signal with hysteresis.

    A crossing counts only when the signal goes from below ``-hysteresis`` to above ``+hysteresis``
    (up) or back (down), so crossings alternate; its time is where the last sign change before the
    threshold happens, linearly interpolated.

    Parameters
    ----------
    t : ndarray (T,)
        Increasing times (s).
    y : ndarray (T,)
        Signal.
    hysteresis : float
        Threshold (same unit as y), >= 0.

    Returns
    -------
    times : ndarray (C,)
    directions : ndarray (C,) int
        +1 going up, -1 going down.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t and y must be 1-D of the same length, got {t.shape} and {y.shape}")
    if hysteresis < 0:
        raise ValueError(f"hysteresis must be >= 0, got {hysteresis}")
    state = np.zeros(y.size, dtype=int)
    state[y > hysteresis] = 1
    state[y < -hysteresis] = -1
    idx = np.flatnonzero(state)
    times, dirs = [], []
    if idx.size == 0:
        return np.zeros(0), np.zeros(0, dtype=int)
    prev = idx[0]
    for i in idx[1:]:
        if state[i] != state[prev]:
            # last sign change in (prev, i]
            seg = y[prev : i + 1]
            s = np.signbit(seg)
            change = np.flatnonzero(s[1:] != s[:-1])
            j = prev + int(change[-1])
            y0, y1 = y[j], y[j + 1]
            frac = 0.0 if y1 == y0 else -y0 / (y1 - y0)
            times.append(t[j] + frac * (t[j + 1] - t[j]))
            dirs.append(int(state[i]))
        prev = i
    return np.array(times), np.array(dirs, dtype=int)


def _extreme_time(t, y, t0, t1):
    """Time of max |y| in [t0, t1], refined with a parabola through the three samples around it."""
    sel = np.flatnonzero((t >= t0) & (t <= t1))
    if sel.size == 0:
        return 0.5 * (t0 + t1)
    k = sel[np.argmax(np.abs(y[sel]))]
    if 0 < k < t.size - 1:
        a, b, c = np.abs(y[k - 1 : k + 2])
        denom = a - 2 * b + c
        if denom < 0:
            off = 0.5 * (a - c) / denom
            if abs(off) < 1:
                dt = 0.5 * (t[k + 1] - t[k - 1])
                return float(np.clip(t[k] + off * dt, t0, t1))
    return float(np.clip(t[k], t0, t1))


def beat_phase(t, y_tail, hysteresis_frac=0.25, hysteresis=None) -> BeatPhase:
    """Beat phase of a run from its tail-tip lateral displacement.

    Parameters
    ----------
    t : ndarray (T,)
        Times (s), increasing.
    y_tail : ndarray (T,)
        Tail-tip lateral displacement (body lengths), mean removed.
    hysteresis_frac : float
        Hysteresis as a fraction of the 90th percentile of |y_tail|.
    hysteresis : float, optional
        Absolute hysteresis (body lengths) instead, e.g. from the amplitude of all runs together, so
        that a run without beats (a rest) finds no crossings in its noise.

    Returns
    -------
    BeatPhase
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y_tail, dtype=float)
    nan = np.full(t.shape, np.nan)
    if t.size < 4:
        return BeatPhase(nan, reason=f"run too short ({t.size} frames)")
    amp = float(np.percentile(np.abs(y), 90))
    if not amp > 0:
        return BeatPhase(nan, reason="the tail does not move")
    times, dirs = zero_crossings(t, y, hysteresis_frac * amp if hysteresis is None else float(hysteresis))
    if times.size < 3:
        return BeatPhase(nan, reason=f"only {times.size} tail zero crossings")
    k0 = 0 if dirs[0] > 0 else 1
    cphase = math.pi * (k0 + np.arange(times.size))
    knots_t, knots_p = [times[0]], [cphase[0]]
    for i in range(times.size - 1):
        knots_t += [_extreme_time(t, y, times[i], times[i + 1]), times[i + 1]]
        knots_p += [cphase[i] + 0.5 * math.pi, cphase[i + 1]]
    knots_t = np.array(knots_t)
    knots_p = np.array(knots_p)
    keep = np.concatenate(([True], np.diff(knots_t) > 0))
    knots_t, knots_p = knots_t[keep], knots_p[keep]
    phase = np.interp(t, knots_t, knots_p)
    phase[(t < knots_t[0]) | (t > knots_t[-1])] = np.nan
    return BeatPhase(phase, times, cphase)


def pooled_frequency(phases, tolerance=0.15) -> float:
    """Tail-beat frequency (Hz) common to several runs, robust to disturbed crossings at run ends.

    Each run's full periods are the times between crossings two apart (same direction, so an
    asymmetric beat does not matter); periods more than ``tolerance`` from the median of all runs
    (a turn beginning, a truncated window) are left out, and the frequency is one over the mean of
    the rest.

    Parameters
    ----------
    phases : list of BeatPhase
        Each with at least three crossings (one full period).
    tolerance : float
        Relative deviation from the median period that is still a period.
    """
    periods = [bp.crossing_t[2:] - bp.crossing_t[:-2] for bp in phases if bp.crossing_t.size >= 3]
    if not periods:
        raise ValueError("phases: need at least one run with three crossings")
    p = np.concatenate(periods)
    med = float(np.median(p))
    if not med > 0:
        raise ValueError("phases: crossing times do not increase")
    good = p[np.abs(p - med) <= tolerance * med]
    if good.size == 0:  # an even count of periods whose two middle ones disagree: the median stands
        return 1.0 / med
    return 1.0 / float(good.mean())


def sine_fit_frequency(segments, f_init, span=0.15, steps=301):
    """Tail-beat frequency (Hz) that best fits every run with one sinusoid each (a shared frequency,
    a free amplitude, phase and offset per run): the peak of the runs' summed least-squares
    periodogram near ``f_init``, refined with a parabola.

    It uses every sample rather than the zero crossings alone, and leaves out samples that a fit at
    ``f_init`` misses by more than four robust standard deviations (a tracking glitch at the tail
    tip), so a disturbed crossing moves it little.

    Parameters
    ----------
    segments : list of (t, y)
        Per run: times (s), shape (T,), and the tail's lateral displacement, shape (T,).
    f_init : float
        Starting estimate (Hz), e.g. :func:`pooled_frequency`.
    span : float
        Relative half-width of the search around ``f_init``.
    steps : int
        Frequencies tried.
    """
    if not f_init > 0:
        raise ValueError(f"f_init must be positive, got {f_init}")
    freqs = f_init * np.linspace(1.0 - span, 1.0 + span, int(steps))
    explained = np.zeros(freqs.size)
    for t, y in segments:
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        if t.size < 4:
            continue
        t = t - t.mean()
        y = y - y.mean()
        w0 = 2.0 * math.pi * f_init * t
        g0 = np.stack([np.cos(w0), np.sin(w0), np.ones_like(w0)], axis=1)
        res = y - g0 @ np.linalg.lstsq(g0, y, rcond=None)[0]
        mad = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        if mad > 0:
            keep = np.abs(res) <= 4.0 * mad
            if keep.sum() >= 4:
                t, y = t[keep], y[keep] - y[keep].mean()
        for i, f in enumerate(freqs):
            w = 2.0 * math.pi * f * t
            g = np.stack([np.cos(w), np.sin(w), np.ones_like(w)], axis=1)
            coef, *_ = np.linalg.lstsq(g, y, rcond=None)
            explained[i] += float(y @ (g @ coef))
    k = int(np.argmax(explained))
    if 0 < k < freqs.size - 1:
        a, b, c = explained[k - 1 : k + 2]
        denom = a - 2 * b + c
        if denom < 0:
            return float(freqs[k] + 0.5 * (a - c) / denom * (freqs[1] - freqs[0]))
    return float(freqs[k])


def phase_kind(phase):
    """OUTGOING (0) where the phase within its half beat is below pi/2, else RETURNING (1).

    Parameters
    ----------
    phase : ndarray
        Beat phase (rad).
    """
    return (np.mod(np.asarray(phase, dtype=float), math.pi) >= 0.5 * math.pi).astype(int)
