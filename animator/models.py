"""The motion models fitted to a beat's curves (steps 4-6 of learning the motion).

- The Virtual fish paper's standing model y(x, t) = P(x) sin(B t), one polynomial P per phase: the
  outgoing (concave) and returning (convex) phases of each half beat, fitted by least squares over all
  curves of that phase (:func:`fit_standing`).
- Its transitions between the phases: the paper's averaged polynomial (P_out + P_ret) / 2 at the
  switch, and its better variant, the mean values of the measured curves in the transition window; the
  beat is tabulated at M phases and played with a periodic cubic spline in time (:func:`standing_table`,
  :func:`table_spline`), continuous in x and t.
- A complex-mode (travelling-wave) fit y = a(x) cos(phi) + b(x) sin(phi) = Re[Phi(x) e^{i phi}], which
  holds A(x) sin(kx - wt) and every first-harmonic body wave (:func:`fit_travelling`).

x is the arc-length position along the body (0 snout .. 1 tail tip, :data:`BODY_X`), y the lateral
displacement in body lengths, phi the tail's beat phase (rad; 0 at an upward zero crossing of the tail
tip, see :func:`animator.phases.beat_phase`).
"""

from __future__ import annotations

import math

import numpy as np

from animator.bodyframe import body_positions
from animator.phases import OUTGOING, RETURNING, phase_kind

#: arc-length positions of the 21 midline points (body lengths from the snout)
BODY_X = body_positions()


def poly_design(x, degree):
    """Design matrix of P(x) = sum_i c_i x^i, shape (len(x), degree + 1), lowest order first."""
    return np.polynomial.polynomial.polyvander(np.asarray(x, dtype=float), int(degree))


def poly_curve(coeffs, x=BODY_X):
    """P(x) = sum_i c_i x^i (coefficients lowest order first) at body positions x (default the 21
    midline positions :data:`BODY_X`)."""
    return np.polynomial.polynomial.polyval(np.asarray(x, dtype=float), np.asarray(coeffs, dtype=float))


def fit_phase_polynomial(lateral, phase, degree):
    """Least-squares P(x) of y(x, t) = P(x) sin(phi) over a set of curves.

    Parameters
    ----------
    lateral : ndarray (S, 21)
        Curves (body lengths).
    phase : ndarray (S,)
        Their beat phases (rad).
    degree : int

    Returns
    -------
    ndarray (degree + 1,)
        Coefficients, lowest order first (body lengths).
    """
    s = np.sin(np.asarray(phase, dtype=float))
    ss = float(s @ s)
    if ss <= 0:
        raise ValueError("phase: no curves away from the zero crossings")
    target = (s @ np.asarray(lateral, dtype=float)) / ss
    return np.linalg.lstsq(poly_design(BODY_X, degree), target, rcond=None)[0]


def fit_standing(lateral, phase, degree):
    """The paper's outgoing (concave) and returning (convex) phase polynomials.

    Returns
    -------
    dict
        ``outgoing``, ``returning``, ``averaged``: coefficient arrays (degree + 1,), body lengths.
    """
    kind = phase_kind(phase)
    out = fit_phase_polynomial(lateral[kind == OUTGOING], phase[kind == OUTGOING], degree)
    ret = fit_phase_polynomial(lateral[kind == RETURNING], phase[kind == RETURNING], degree)
    return {"outgoing": out, "returning": ret, "averaged": 0.5 * (out + ret)}


def outgoing_weight(phi, half_width):
    """Weight of the outgoing polynomial at beat phase ``phi`` (rad), linear ramps of half-width
    ``half_width`` (rad) around the switches at pi/2 (outgoing -> returning) and pi (returning ->
    outgoing); 0.5 exactly at a switch (the paper's averaged polynomial)."""
    psi = np.mod(np.asarray(phi, dtype=float), math.pi)
    w = float(half_width)
    if w <= 0:
        return (psi < 0.5 * math.pi).astype(float)
    up = np.clip(0.5 + (0.5 * math.pi - psi) / (2 * w), 0.0, 1.0)
    dist_to_pi = np.minimum(psi, math.pi - psi)
    down = np.clip(0.5 + (np.where(psi < 0.5 * math.pi, psi, psi - math.pi)) / (2 * w), 0.0, 1.0)
    return np.where(dist_to_pi < w, down, up)


#: phase means weigh about this many curves at each phase, at least (sparse data: wider kernels)
MIN_EFFECTIVE_CURVES = 8.0


def phase_means(lateral, phase, phases, width=None):
    """Mean measured curve at each of M phases over one beat (m / M beats): a Gaussian-weighted
    (kernel) mean over the curves' beat phases, circular, standard deviation ``width / M`` beats.

    ``width`` defaults to 0.75, widened where the data are sparse so that each phase weighs about
    :data:`MIN_EFFECTIVE_CURVES` curves (S curves spread over a beat give S * sigma * sqrt(2 pi)).

    Returns
    -------
    means : ndarray (M, 21)
        NaN rows where no curve lies within three standard deviations.
    counts : ndarray (M,)
        Effective number of curves (sum of weights) at each phase.
    """
    m = int(phases)
    u = np.mod(np.asarray(phase, dtype=float) / (2 * math.pi), 1.0)
    du = np.mod(u[None, :] - (np.arange(m) / m)[:, None] + 0.5, 1.0) - 0.5
    if width is None:
        sig = max(0.75 / m, MIN_EFFECTIVE_CURVES / (max(u.size, 1) * math.sqrt(2 * math.pi)))
    else:
        sig = float(width) / m
    wts = np.exp(-0.5 * (du / sig) ** 2)
    wts[np.abs(du) > 3 * sig] = 0.0
    counts = wts.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = (wts @ np.asarray(lateral, dtype=float)) / counts[:, None]
    means[counts <= 0] = np.nan
    return means, counts


def fill_periodic(table):
    """Fill NaN rows of a periodic (M, BODY_X) table by linear interpolation in phase."""
    tab = np.array(table, dtype=float)
    good = np.flatnonzero(np.all(np.isfinite(tab), axis=1))
    if good.size == 0:
        raise ValueError("table: every row is empty")
    m = tab.shape[0]
    bad = np.flatnonzero(~np.all(np.isfinite(tab), axis=1))
    if bad.size:
        xp = np.concatenate((good - m, good, good + m))
        for j in range(tab.shape[1]):
            tab[bad, j] = np.interp(bad, xp, np.tile(tab[good, j], 3))
    return tab


def standing_table(params, phases, transition, mode="mean", means=None, counts=None, min_count=2.0):
    """One beat of the standing model at M phases, with its transitions.

    Parameters
    ----------
    params : dict
        From :func:`fit_standing`.
    phases : int
        M, rows of the table (phase m / M beats, phi = 2 pi m / M).
    transition : float
        Half-width of each transition window (beats).
    mode : {'averaged', 'mean'}
        ``'averaged'``: the paper's averaged polynomial, the phase polynomials blended linearly through
        (P_out + P_ret) / 2 across each switch. ``'mean'``: inside the transition windows, the averaged
        blend is mixed with the mean measured curves of those phases (``means``, from
        :func:`phase_means`, where a bin holds at least ``min_count`` curves), their weight rising
        linearly from 0 at a window's edge to 1 at the switch, so the table has no jumps.

    Returns
    -------
    ndarray (M, 21)
        Body lengths.
    """
    m = int(phases)
    phi = 2 * math.pi * np.arange(m) / m
    w = outgoing_weight(phi, 2 * math.pi * transition)
    p_out = poly_curve(params["outgoing"])
    p_ret = poly_curve(params["returning"])
    tab = (w[:, None] * p_out + (1 - w[:, None]) * p_ret) * np.sin(phi)[:, None]
    if mode == "averaged":
        return tab
    if mode != "mean":
        raise ValueError(f"mode must be 'averaged' or 'mean', got {mode!r}")
    if means is None or counts is None:
        raise ValueError("means and counts are needed for mode='mean'")
    # the mean values take over toward each switch: weight 1 at the switch, 0 at the window's edges,
    # so the table stays continuous where the polynomials and the measured means disagree
    beta = np.where(np.asarray(counts) >= min_count, 1.0 - 2.0 * np.abs(w - 0.5), 0.0)
    beta = np.clip(beta, 0.0, 1.0)[:, None]
    return (1.0 - beta) * tab + beta * fill_periodic(means)


def fit_travelling(lateral, phase, degree):
    """Complex-mode fit y = a(x) cos(phi) + b(x) sin(phi) with polynomial a, b.

    The design is separable (phase basis times polynomial basis), so the least-squares solution is
    the per-position fit on (cos, sin) followed by the polynomial projection.

    Returns
    -------
    dict
        ``a``, ``b``: coefficient arrays (degree + 1,), body lengths.
    """
    phi = np.asarray(phase, dtype=float)
    g = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    ab = np.linalg.lstsq(g, np.asarray(lateral, dtype=float), rcond=None)[0]
    v = poly_design(BODY_X, degree)
    return {"a": np.linalg.lstsq(v, ab[0], rcond=None)[0], "b": np.linalg.lstsq(v, ab[1], rcond=None)[0]}


def travelling_table(params, phases):
    """One beat of the travelling model at M phases, shape (M, 21), body lengths."""
    phi = 2 * math.pi * np.arange(int(phases)) / int(phases)
    return np.cos(phi)[:, None] * poly_curve(params["a"]) + np.sin(phi)[:, None] * poly_curve(params["b"])


def travelling_shape(params):
    """Envelope |Phi(x)| (body lengths, (21,)), phase lag (rad, (21,), increasing toward the tail for a
    head-to-tail wave) and wavelength (body lengths; inf for a standing wave) of the complex mode."""
    a, b = poly_curve(params["a"]), poly_curve(params["b"])
    env = np.hypot(a, b)
    lag = np.unwrap(np.arctan2(a, b))  # y = |Phi| sin(phi + lag)
    lag = -lag
    sel = env > 0.3 * env.max() if env.max() > 0 else np.ones(BODY_X.size, bool)
    wavelength = float("inf")
    if sel.sum() >= 3:
        slope = np.polyfit(BODY_X[sel], lag[sel], 1)[0]
        if abs(slope) > 1e-6:
            wavelength = float(2 * math.pi / abs(slope))
    return env, lag, wavelength


def table_spline(table):
    """Periodic cubic spline of an (M, 21) one-beat table in phase (beats): call it with u (beats)."""
    from scipy.interpolate import CubicSpline

    tab = np.asarray(table, dtype=float)
    u = np.linspace(0.0, 1.0, tab.shape[0] + 1)
    spline = CubicSpline(u, np.concatenate([tab, tab[:1]]), axis=0, bc_type="periodic")
    return lambda uu: spline(np.mod(uu, 1.0))


def predict(table, phase):
    """Curves of a one-beat table at beat phases ``phase`` (rad), shape (S, 21)."""
    return table_spline(table)(np.asarray(phase, dtype=float) / (2 * math.pi))


def r_squared(y, yhat):
    """1 - SS_res / SS_tot, SS_tot about the mean curve of y (per body position)."""
    y = np.asarray(y, dtype=float)
    ss_tot = float(((y - y.mean(axis=0)) ** 2).sum())
    ss_res = float(((y - np.asarray(yhat, dtype=float)) ** 2).sum())
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
