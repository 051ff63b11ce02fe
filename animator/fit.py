"""Learning the swimming motion from a Poses CSV (the Virtual fish paper, and beyond it).

Steps (ARCHITECTURE.md, issue 5):

1. Straight runs of the head track (:mod:`animator.runs`).
2. Each run's midlines in the fish's own frame, in body lengths (:mod:`animator.bodyframe`).
3. Tail beats and their outgoing (concave) / returning (convex) phases (:mod:`animator.phases`);
   the tail-beat frequency B (stored in Hz) from a sine fit with one frequency shared by all runs,
   started at the median period between the tail's zero crossings.
4. The paper's standing model y(x, t) = P(x) sin(B t), one polynomial P per phase, fitted by least
   squares over all curves of that phase.
5. Transitions between the phases: the paper's averaged polynomial (P_out + P_ret) / 2 at the switch,
   and its better variant, the mean values of the measured curves in the transition window; the beat
   is then tabulated at M phases and played with a periodic cubic spline in time (continuous in x and t).
6. Beyond the paper: a complex-mode (travelling-wave) fit y = a(x) cos(phi) + b(x) sin(phi) =
   Re[Phi(x) e^{i phi}], which holds A(x) sin(kx - wt) and every first-harmonic body wave; its
   travelling index is 1 / cond([a b]) (Feeny 2008).
7. Both models are scored by R^2 on held-out whole beats (k-fold by beat); the polynomial degree is
   chosen by the same cross-validation unless the config fixes it; the config picks which model is
   baked into the motion file (``generator = "auto"`` takes the better R^2).

The body phase ``phi`` is the tail's beat phase: 0 at an upward zero crossing of the tail tip, pi/2 at
its maximum (see :func:`animator.phases.beat_phase`); ``phi = 2 pi B t`` in the motion file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from animator.bodyframe import body_positions, local_frames, run_axis, to_body_frame
from animator.phases import OUTGOING, RETURNING, beat_phase, phase_kind, pooled_frequency, sine_fit_frequency
from animator.runs import find_straight_runs
from rig import body
from rig import motion as rmotion

X = body_positions()
#: held-out R^2 by which the travelling model must beat the standing one for ``generator = "auto"``
AUTO_MARGIN = 0.005


# --------------------------------------------------------------------------------------------
# data


@dataclass
class LearnData:
    """Curves of all straight runs in the body frame, with their beat phase.

    Falsy (with ``reason``) when no usable run was found.

    Attributes
    ----------
    lateral : ndarray (S, 21)
        Lateral displacement (body lengths) at arc-length fractions 0..1.
    phase : ndarray (S,)
        Beat phase (rad), continuous within a run.
    beat : ndarray (S,) int
        Global beat index (unique across runs), for holding out whole beats.
    t : ndarray (S,)
        Time (s).
    run : ndarray (S,) int
        Index into ``runs``.
    runs : list of Run
    freq_hz : float
        Tail-beat frequency pooled over runs.
    speed_bl_s : float
        Mean swimming speed over the runs (body lengths/s).
    length_px : float
        Median body length (px).
    fps : float
    """

    lateral: np.ndarray = field(default_factory=lambda: np.zeros((0, X.size)))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beat: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    run: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    runs: list = field(default_factory=list)
    freq_hz: float = float("nan")
    speed_bl_s: float = 0.0
    length_px: float = float("nan")
    fps: float = float("nan")
    reason: str = ""

    def __bool__(self):
        return not self.reason

    @property
    def n_beats(self):
        return int(np.unique(self.beat).size)


#: hysteresis of the tail's zero crossings, a fraction of the beat amplitude of all runs together
HYSTERESIS = 0.25


def rough_frequency(t, bones, valid, f_min=0.5):
    """Rough tail-beat frequency (Hz) from the spectrum of the tail's bend, or NaN.

    The signal is the last bend minus the first (rad): the beat is strongest at the tail, while a turn's
    C-bend of about uniform curvature adds the same to both and cancels. Every valid stretch of at
    least 16 frames is detrended and Hann-windowed, the power spectra are summed and weighted by
    frequency (the spectrum of a half derivative, against what slow drifts remain, without lifting
    white pose noise as much as a full derivative would), and the peak above ``f_min`` (and below
    fps / 2.5) is the beat.

    Parameters
    ----------
    t : ndarray (F,)
        Times (s).
    bones : ndarray (F, N)
        Bone angles (rad).
    valid : ndarray (F,) bool
    f_min : float
        Lowest frequency considered (Hz).
    """
    if bones.shape[1] < 3:
        return float("nan")
    bends = np.angle(np.exp(1j * np.diff(bones, axis=1)))
    sig = bends[:, -1] - bends[:, 0]  # a C-bend of uniform curvature (a turn) cancels
    fps = 1.0 / float(np.median(np.diff(t)))
    nfft = 8192
    freqs = np.fft.rfftfreq(nfft, 1.0 / fps)
    power = np.zeros(freqs.size)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], valid.astype(int), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a < 16:
            continue
        x = sig[a:b]
        k = np.arange(x.size)
        x = (x - np.polyval(np.polyfit(k, x, 1), k)) * np.hanning(x.size)
        power += np.abs(np.fft.rfft(x, n=max(nfft, x.size))[: freqs.size]) ** 2
    band = (freqs >= f_min) & (freqs <= fps / 2.5)
    weighted = power * freqs
    if not weighted[band].max(initial=0.0) > 1e-12:
        return float("nan")
    return float(freqs[band][np.argmax(weighted[band])])


def extract(table, cfg) -> LearnData:
    """Straight runs of a pose table, in the body frame, with their beat phases.

    Parameters
    ----------
    table : rig.poses.PoseTable
        Poses in image pixels (x right, y down).
    cfg : animator.config.AnimatorConfig
        ``run_*`` thresholds and ``min_confidence``.

    Returns
    -------
    LearnData
    """
    n = len(table)
    if n < 8:
        return LearnData(reason=f"only {n} frames")
    t = np.asarray(table.t_s, dtype=float)
    if np.any(np.diff(t) <= 0):
        return LearnData(reason="t_s is not increasing")
    valid = table.found & (table.confidence >= cfg.min_confidence)
    valid &= np.all(np.isfinite(table.midline.reshape(n, -1)), axis=1) & np.all(np.isfinite(table.bones), axis=1)
    if valid.sum() < 8:
        return LearnData(reason=f"only {int(valid.sum())} frames with a confident pose")
    seglen = np.linalg.norm(np.diff(table.midline, axis=1), axis=2).sum(axis=1)
    length_px = float(np.median(seglen[valid]))
    fps = 1.0 / float(np.median(np.diff(t)))
    f0 = rough_frequency(t, table.bones, valid, f_min=cfg.min_freq_hz)
    if not np.isfinite(f0) or f0 <= 0:
        return LearnData(reason="no tail beats found (the tail's bend does not change)")
    data = _extract_at(table, cfg, t, valid, length_px, fps, f0)
    if data and abs(data.freq_hz - f0) > 0.03 * f0:
        # the spectrum's peak was off (a harmonic, a short clip): once more at the runs' frequency
        again = _extract_at(table, cfg, t, valid, length_px, fps, data.freq_hz)
        if again:
            data = again
    return data


def _extract_at(table, cfg, t, valid, length_px, fps, f0) -> LearnData:
    """:func:`extract` for a given rough beat frequency f0 (Hz): sets the run length and the windows."""
    frames_per_beat = fps / f0
    # a turn curls the whole body: its total bend, averaged over a beat (which cancels the beat),
    # ends a straight run
    window = max(1, int(round(frames_per_beat)))
    curl = np.angle(np.exp(1j * (table.bones[:, -1] - table.bones[:, 0])))
    kernel = np.ones(window)
    count = np.convolve(valid.astype(float), kernel, "same")
    curl = np.convolve(np.where(valid, curl, 0.0), kernel, "same") / np.maximum(count, 1.0)
    full = count >= window - 0.5  # a partial window (next to a gap or an end) does not cancel the beat
    straight = valid & ~(full & (np.abs(curl) > cfg.run_max_curl_rad))
    runs = find_straight_runs(
        table.head,
        straight,
        table.heading,
        max_residual=cfg.run_residual_bl * length_px,
        min_frames=max(8, int(math.ceil(cfg.run_min_beats * frames_per_beat))),
        min_distance=cfg.run_min_distance_bl * length_px,
        max_turn=cfg.run_max_turn_rad,
        smooth_frames=max(1, int(round(frames_per_beat))),
    )
    if not runs:
        return LearnData(reason=f"no straight runs (residual {cfg.run_residual_bl} BL, {cfg.run_min_beats} beats, distance {cfg.run_min_distance_bl} BL)", length_px=length_px, fps=fps)
    frames = []
    for run in runs:
        sl = slice(run.start, run.stop)
        head, mid, tt = table.head[sl], table.midline[sl], t[sl]
        if cfg.body_frame == "local":
            origin, axis, ok = local_frames(head, mid, max(1, int(round(frames_per_beat))))
            if ok.sum() < 4:
                continue
            head, mid, tt = head[ok], mid[ok], tt[ok]
            y = to_body_frame(mid, origin[ok], axis[ok], length_px)
        else:
            origin, axis = run_axis(head, mid, travelled=run.distance > 0.5 * length_px)
            y = to_body_frame(mid, origin, axis, length_px)
        frames.append((run, head, tt, y - y.mean(axis=0)))
    if not frames:
        return LearnData(reason=f"{len(runs)} straight runs, all shorter than a beat", runs=runs, length_px=length_px, fps=fps)
    # one hysteresis for all runs, from the beat amplitude of all of them: a run without beats (a
    # rest, a glide) finds no crossings in its noise, and one with weak beats is left out
    tails = np.concatenate([np.abs(y[:, -1]) for _, _, _, y in frames])
    amp = float(np.percentile(tails, 95))
    hyst = HYSTERESIS * amp
    parts, phases, kept, whole = [], [], [], []
    dist = dur = 0.0
    for run, head, tt, y in frames:
        if np.percentile(np.abs(y[:, -1]), 90) < max(2 * hyst, cfg.run_min_amplitude_bl):
            continue
        bp = beat_phase(tt, y[:, -1], hysteresis=hyst)
        if not bp:
            continue
        inside = np.isfinite(bp.phase)
        y = y - y[inside].mean(axis=0)  # static bend over the beats, not the partial ends
        bp = beat_phase(tt, y[:, -1], hysteresis=hyst)
        if not bp or (bp.crossing_t.size - 1) / 2 < cfg.run_min_beats * 0.5:
            continue
        inside = np.isfinite(bp.phase)
        parts.append((y[inside], bp.phase[inside], tt[inside]))
        whole.append((tt, y[:, -1]))
        phases.append(bp)
        kept.append(run)
        dist += float(np.linalg.norm(head[-1] - head[0]))
        dur += float(tt[-1] - tt[0])
    if not kept:
        return LearnData(reason=f"{len(runs)} straight runs, none with whole tail beats of at least {cfg.run_min_amplitude_bl} BL", runs=runs, length_px=length_px, fps=fps)
    freq = sine_fit_frequency(whole, pooled_frequency(phases))
    lat, ph, beat, ts, rid = [], [], [], [], []
    offset = 0
    for i, (y, p, tt) in enumerate(parts):
        b = np.floor(p / (2 * math.pi)).astype(int)
        b = b - b.min()
        lat.append(y)
        ph.append(p)
        beat.append(b + offset)
        ts.append(tt)
        rid.append(np.full(p.size, i))
        offset += int(b.max()) + 1
    return LearnData(
        lateral=np.concatenate(lat),
        phase=np.concatenate(ph),
        beat=np.concatenate(beat),
        t=np.concatenate(ts),
        run=np.concatenate(rid),
        runs=kept,
        freq_hz=float(freq),
        speed_bl_s=dist / dur / length_px if dur > 0 else 0.0,
        length_px=length_px,
        fps=fps,
    )


# --------------------------------------------------------------------------------------------
# models


def vander(x, degree):
    """Design matrix of P(x) = sum_i c_i x^i, shape (len(x), degree + 1), lowest order first."""
    return np.polynomial.polynomial.polyvander(np.asarray(x, dtype=float), int(degree))


def polyval(coeffs, x=X):
    """P(x) for coefficients lowest order first."""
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
    return np.linalg.lstsq(vander(X, degree), target, rcond=None)[0]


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
    """Fill NaN rows of a periodic (M, X) table by linear interpolation in phase."""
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
    p_out = polyval(params["outgoing"])
    p_ret = polyval(params["returning"])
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
    v = vander(X, degree)
    return {"a": np.linalg.lstsq(v, ab[0], rcond=None)[0], "b": np.linalg.lstsq(v, ab[1], rcond=None)[0]}


def travelling_table(params, phases):
    """One beat of the travelling model at M phases, shape (M, 21), body lengths."""
    phi = 2 * math.pi * np.arange(int(phases)) / int(phases)
    return np.cos(phi)[:, None] * polyval(params["a"]) + np.sin(phi)[:, None] * polyval(params["b"])


def travelling_shape(params):
    """Envelope |Phi(x)| (body lengths, (21,)), phase lag (rad, (21,), increasing toward the tail for a
    head-to-tail wave) and wavelength (body lengths; inf for a standing wave) of the complex mode."""
    a, b = polyval(params["a"]), polyval(params["b"])
    env = np.hypot(a, b)
    lag = np.unwrap(np.arctan2(a, b))  # y = |Phi| sin(phi + lag)
    lag = -lag
    sel = env > 0.3 * env.max() if env.max() > 0 else np.ones(X.size, bool)
    wavelength = float("inf")
    if sel.sum() >= 3:
        slope = np.polyfit(X[sel], lag[sel], 1)[0]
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


def model_tables(lat, ph, degree_s, degree_t, cfg):
    """Fit both models on curves (S, 21) with phases (S,); return (standing params, travelling params,
    {'standing': table, 'standing_averaged': table, 'travelling': table})."""
    sp = fit_standing(lat, ph, degree_s)
    tp = fit_travelling(lat, ph, degree_t)
    means, counts = phase_means(lat, ph, cfg.phases)
    tables = {
        "standing": standing_table(sp, cfg.phases, cfg.transition, "mean", means, counts),
        "standing_averaged": standing_table(sp, cfg.phases, cfg.transition, "averaged"),
        "travelling": travelling_table(tp, cfg.phases),
    }
    return sp, tp, tables


def cross_validate(data: LearnData, cfg, degrees):
    """Held-out-beat R^2 of both models for each degree.

    Returns
    -------
    dict
        ``{model: {degree: r2}}`` for 'standing', 'standing_averaged' and 'travelling'.
    """
    folds = min(int(cfg.folds), data.n_beats)
    fold = np.mod(data.beat, folds)
    out = {k: {} for k in ("standing", "standing_averaged", "travelling")}
    for d in degrees:
        res = {k: 0.0 for k in out}
        tot = 0.0
        for f in range(folds):
            train, test = fold != f, fold == f
            if train.sum() < 4 or test.sum() == 0:
                continue
            _, _, tables = model_tables(data.lateral[train], data.phase[train], d, d, cfg)
            y = data.lateral[test]
            tot += float(((y - y.mean(axis=0)) ** 2).sum())
            for k in out:
                res[k] += float(((y - predict(tables[k], data.phase[test])) ** 2).sum())
        for k in out:
            out[k][int(d)] = 1.0 - res[k] / tot if tot > 0 else float("nan")
    return out


# --------------------------------------------------------------------------------------------
# the whole fit


@dataclass
class LearnResult:
    """The learned motion. Falsy (with ``reason``) when learning failed.

    Attributes
    ----------
    motion : dict
        The motion-file object (:mod:`rig.motion`).
    data : LearnData
    standing, travelling : dict
        Fitted parameters (coefficient arrays).
    tables : dict
        One-beat tables (M, 21) of 'standing', 'standing_averaged', 'travelling', 'data' (phase means).
    cv : dict
        ``{model: {degree: held-out R^2}}``.
    """

    motion: dict = field(default_factory=dict)
    data: LearnData = field(default_factory=LearnData)
    standing: dict = field(default_factory=dict)
    travelling: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)
    cv: dict = field(default_factory=dict)
    reason: str = ""

    def __bool__(self):
        return not self.reason


def _best_degree(scores):
    finite = {d: r for d, r in scores.items() if np.isfinite(r)}
    if not finite:
        return min(scores)
    best = max(finite.values())
    # the smallest degree within 0.002 of the best (parsimony)
    return min(d for d, r in finite.items() if r >= best - 0.002)


def learn(table, cfg, source=None) -> LearnResult:
    """Learn both motion models from a pose table.

    Parameters
    ----------
    table : rig.poses.PoseTable
    cfg : animator.config.AnimatorConfig
    source : dict, optional
        Recorded in the motion file's ``source``.

    Returns
    -------
    LearnResult
    """
    data = extract(table, cfg)
    if not data:
        return LearnResult(data=data, reason=data.reason)
    if data.n_beats < 2:
        return LearnResult(data=data, reason=f"only {data.n_beats} whole tail beat(s); need 2 to hold one out")
    degrees = [cfg.degree] if cfg.degree > 0 else list(range(1, cfg.max_degree + 1))
    cv = cross_validate(data, cfg, degrees)
    deg_s = _best_degree(cv["standing"])
    deg_t = _best_degree(cv["travelling"])
    sp, tp, tables = model_tables(data.lateral, data.phase, deg_s, deg_t, cfg)
    means, counts = phase_means(data.lateral, data.phase, cfg.phases)
    tables["data"] = fill_periodic(means)
    r2 = {k: cv[k][deg_s if k.startswith("standing") else deg_t] for k in cv}
    if cfg.generator == "auto":
        # the paper's standing model unless the travelling one explains clearly more
        chosen = "travelling" if r2["travelling"] > r2["standing"] + AUTO_MARGIN else "standing"
    else:
        chosen = cfg.generator
    env, lag, wavelength = travelling_shape(tp)
    ti_data = body.travelling_index(tables["data"])
    ti = {k: body.travelling_index(tables[k]) for k in ("standing", "travelling")}
    chosen_env = np.abs(table_spline(tables[chosen])(np.arange(256) / 256)).max(axis=0)
    stride = data.speed_bl_s / data.freq_hz if data.freq_hz > 0 else 0.0
    tail_pp = 2 * float(chosen_env[-1])
    motion = {
        "version": rmotion.VERSION,
        "units": dict(rmotion.UNITS),
        "model": chosen,
        "freq_hz": float(data.freq_hz),
        "table": {"phases": int(cfg.phases), "lateral": np.round(tables[chosen], 7).tolist()},
        "parameters": {
            "standing": {
                "degree": int(deg_s),
                "outgoing": sp["outgoing"].tolist(),
                "returning": sp["returning"].tolist(),
                "averaged": sp["averaged"].tolist(),
                "transition_beats": float(cfg.transition),
                "form": "y = P(x) sin(2 pi freq_hz t), P_outgoing / P_returning per phase, P(x) = sum c_i x^i",
            },
            "travelling": {
                "degree": int(deg_t),
                "a": tp["a"].tolist(),
                "b": tp["b"].tolist(),
                "wavelength_bl": wavelength if math.isfinite(wavelength) else None,
                "envelope": np.round(env, 6).tolist(),
                "form": "y = a(x) cos(2 pi freq_hz t) + b(x) sin(2 pi freq_hz t), a, b = sum c_i x^i",
            },
            "speed_bl_s": float(data.speed_bl_s),
            "stride_bl": float(stride),
            "strouhal": float(tail_pp / stride) if stride > 0.05 else None,
            "envelope": np.round(chosen_env, 6).tolist(),
        },
        "fit": {
            "r2_standing": float(r2["standing"]),
            "r2_standing_averaged": float(r2["standing_averaged"]),
            "r2_travelling": float(r2["travelling"]),
            "held_out": f"{min(cfg.folds, data.n_beats)}-fold by whole beats",
            "travelling_index": float(ti_data),
            "travelling_index_standing": float(ti["standing"]),
            "travelling_index_travelling": float(ti["travelling"]),
            "cv_r2": {k: {str(d): float(r) for d, r in v.items()} for k, v in cv.items()},
            "runs": len(data.runs),
            "beats": data.n_beats,
            "curves": int(data.phase.size),
            "length_px": float(data.length_px),
            "tail_amplitude_bl": float(chosen_env[-1]),
        },
        "source": dict(source or {}),
    }
    return LearnResult(motion=motion, data=data, standing=sp, travelling=tp, tables=tables, cv=cv)
