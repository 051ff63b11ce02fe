"""What a fish's swimming measures: the figures ``vfish learn`` reports, the same for a real fish's poses
and for a virtual fish's (``vfish animate``), so the two can be compared by one piece of code.

From the beat of every swimming stretch (:func:`animator.extract.extract`):

- ``freq_hz``: the tail-beat frequency;
- the body wave's first harmonic at each body position x, y(x, t) ~ Re[Phi(x) e^{i phi(t)}], fitted
  by least squares on the beat phase: its ``envelope`` |Phi(x)| (body lengths; the amplitude of the
  lateral displacement) and its ``phase`` along the body (rad, increasing toward the tail for a wave
  running from head to tail), unwrapped from the tail forward;
- ``phase_lag_rad``: the phase lag from 0.4 body lengths to the tail tip, the slope of an
  amplitude-weighted line through the phase over [0.4, 1] times 0.6 (a line, so that a standing
  wave's node, where the phase jumps by pi at almost no amplitude, does not count as lag);
- ``travelling_index``: of the mean beat (the phase means), by complex orthogonal decomposition
  (Feeny 2008): 0 standing, 1 travelling;
- ``stride_bl`` and ``speed_bl_s``: distance per beat and speed of the low-passed body centroid.

Positions x are arc-length fractions of the body (0 snout .. 1 tail tip).
"""

from __future__ import annotations

import math

import numpy as np

from animator.bodyframe import body_positions
from animator.extract import extract
from animator.models import fill_periodic, phase_means
from rig import body

#: body positions at which the envelope is reported (body lengths from the snout)
ENVELOPE_AT = (0.2, 0.4, 0.6, 0.8, 1.0)
#: the phase lag runs from here to the tail tip (body lengths from the snout)
LAG_FROM = 0.4


def first_harmonic(lateral, phase):
    """Least-squares Phi(x) of y(x, phi) = Re[Phi(x) e^{i phi}] + c(x), per body position.

    Parameters
    ----------
    lateral : ndarray (S, K)
        Curves (body lengths).
    phase : ndarray (S,)
        Their beat phases (rad).

    Returns
    -------
    ndarray (K,) complex
        Phi = a - i b for y = a cos(phi) + b sin(phi): |Phi| the amplitude, -arg(Phi) the phase lag.
    """
    phi = np.asarray(phase, dtype=float)
    g = np.stack([np.cos(phi), np.sin(phi), np.ones_like(phi)], axis=1)
    coef = np.linalg.lstsq(g, np.asarray(lateral, dtype=float), rcond=None)[0]
    return coef[0] - 1j * coef[1]


def wave_shape(phi_x):
    """Envelope (body lengths) and phase (rad, unwrapped from the tail forward, 0 at the tail tip,
    increasing toward the tail for a head-to-tail wave) of a complex mode Phi(x), each (K,)."""
    env = np.abs(phi_x)
    lag = -np.angle(phi_x)
    lag = np.unwrap(lag[::-1])[::-1]
    return env, lag - lag[-1]


def phase_lag(x, env, lag, start=LAG_FROM):
    """Phase lag (rad) from ``start`` to the tail tip: the slope of the amplitude-weighted (env^2) line
    through the phase over x >= start, times (1 - start)."""
    sel = np.asarray(x) >= start - 1e-9
    w = np.asarray(env, dtype=float)[sel]
    if not np.any(w > 0):
        return float("nan")
    slope = np.polyfit(np.asarray(x)[sel], np.asarray(lag)[sel], 1, w=w)[0]
    return float(slope * (1.0 - start))


def score_data(data, mean_beat=None) -> dict:
    """The figures of a fish's swimming (see the module docstring) from its :class:`LearnData`.

    Parameters
    ----------
    data : animator.extract.LearnData
    mean_beat : ndarray (M, K), optional
        The mean beat (phase means) for the travelling index; default: computed here.

    Returns
    -------
    dict
        ``freq_hz``, ``envelope_bl`` ({x: amplitude}), ``envelope`` (K,), ``phase_rad`` (K,),
        ``phase_lag_rad``, ``travelling_index``, ``stride_bl``, ``speed_bl_s``, ``beats``,
        ``tail_amplitude_bl``.
    """
    x = body_positions(data.lateral.shape[1])
    env, lag = wave_shape(first_harmonic(data.lateral, data.phase))
    if mean_beat is None:
        mean_beat = fill_periodic(phase_means(data.lateral, data.phase, 64)[0])
    return {
        "freq_hz": float(data.freq_hz),
        "envelope_bl": {f"{p:.1f}": float(np.interp(p, x, env)) for p in ENVELOPE_AT},
        "envelope": env.tolist(),
        "phase_rad": lag.tolist(),
        "phase_lag_rad": phase_lag(x, env, lag),
        "travelling_index": float(body.travelling_index(mean_beat)),
        "stride_bl": float(data.stride_bl),
        "speed_bl_s": float(data.speed_bl_s),
        "beats": int(data.n_beats),
        "tail_amplitude_bl": float(env[-1]),
    }


def score_poses(table, cfg) -> dict:
    """:func:`score_data` of a pose table (a real fish's, or a virtual one's from ``vfish animate``).

    Raises
    ------
    ValueError
        When the poses hold no swimming (the reason says why).
    """
    data = extract(table, cfg)
    if not data:
        raise ValueError(f"no swimming to score: {data.reason}")
    return score_data(data)


def compare(source: dict, virtual: dict) -> dict:
    """Differences of two scores: relative frequency error, envelope differences (body lengths) at
    :data:`ENVELOPE_AT`, phase-lag difference (rad and relative), travelling-index difference."""
    lag_s, lag_v = source["phase_lag_rad"], virtual["phase_lag_rad"]
    return {
        "freq_rel": float(virtual["freq_hz"] / source["freq_hz"] - 1.0),
        "envelope_bl": {k: float(virtual["envelope_bl"][k] - v) for k, v in source["envelope_bl"].items()},
        "phase_lag_rad": float(lag_v - lag_s),
        "phase_lag_rel": float((lag_v - lag_s) / abs(lag_s)) if abs(lag_s) > 1e-9 else float("nan"),
        "travelling_index": float(virtual["travelling_index"] - source["travelling_index"]),
    }


def within_targets(diff: dict) -> dict:
    """Issue 21's targets for a virtual fish against its source: frequency within 1 %, envelope within
    0.02 body lengths at each point, phase lag within 10 % or 0.2 rad (the larger)."""
    lag_ok = abs(diff["phase_lag_rad"]) <= 0.2 or (math.isfinite(diff["phase_lag_rel"]) and abs(diff["phase_lag_rel"]) <= 0.1)
    return {
        "freq": abs(diff["freq_rel"]) <= 0.01,
        "envelope": all(abs(v) <= 0.02 for v in diff["envelope_bl"].values()),
        "phase_lag": bool(lag_ok),
    }
