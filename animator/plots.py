"""Figures of a learned motion, like the Virtual fish paper's and those a biologist shows: the concave
(outgoing) and convex (returning) phase polynomials, the transition between them, the surface y(x, t)
of the source's mean beat beside the model's, the tail-tip trace with both models, the body-wave
envelope (amplitude along the body) and the phase along the body (the travelling wave's signature),
the source's beside the model's, and the held-out R^2 by degree. PNG files, matplotlib's Agg backend
(no display needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from animator.fit import LearnResult
from animator.models import BODY_X, poly_curve, predict, table_spline
from animator.phases import OUTGOING, RETURNING, phase_kind
from animator.score import first_harmonic, wave_shape


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_polynomials(res: LearnResult, path):
    """Two panels: the measured curves of the outgoing and returning phases, each divided by
    sin(phi) (so all collapse onto P(x)), with the fitted phase polynomial."""
    plt = _plt()
    d = res.data
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    kind = phase_kind(d.phase)
    s = np.sin(d.phase)
    for ax, k, name, key in ((axes[0], OUTGOING, "outgoing (concave)", "outgoing"), (axes[1], RETURNING, "returning (convex)", "returning")):
        sel = np.flatnonzero((kind == k) & (np.abs(s) > 0.5))
        rng = np.random.default_rng(0)
        for i in rng.choice(sel, size=min(80, sel.size), replace=False) if sel.size else []:
            ax.plot(BODY_X, d.lateral[i] / s[i], color="0.7", lw=0.6)
        ax.plot(BODY_X, poly_curve(res.standing[key]), color="C0" if k == OUTGOING else "C3", lw=2.5, label=f"P_{key}(x)")
        ax.plot(BODY_X, poly_curve(res.standing["averaged"]), "k--", lw=1, label="averaged")
        ax.set_title(f"{name}: y / sin(phi), {sel.size} curves")
        ax.set_xlabel("x (body lengths from the snout)")
        ax.legend(loc="upper left")
    axes[0].set_ylabel("P(x) (body lengths)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_transition(res: LearnResult, path):
    """The switch from the outgoing to the returning phase. Left: body curves at the switch (quarter
    beat): both phase polynomials, the paper's averaged polynomial, the mean-value transition and the
    measured mean curve. Right: the mid-body (x = 0.7) over one beat: phase polynomials switched hard
    (a jump), the averaged-polynomial transition, the mean values with the cubic spline, the
    travelling model and the measured phase means."""
    plt = _plt()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.2))
    m = res.tables["data"].shape[0]
    q = m // 4
    ax0.plot(BODY_X, poly_curve(res.standing["outgoing"]), "C0", lw=1.5, label="P_outgoing (concave)")
    ax0.plot(BODY_X, poly_curve(res.standing["returning"]), "C3", lw=1.5, label="P_returning (convex)")
    ax0.plot(BODY_X, poly_curve(res.standing["averaged"]), "C1--", lw=1.5, label="averaged polynomial")
    ax0.plot(BODY_X, res.tables["standing"][q], "b", lw=2.2, alpha=0.6, label="mean values (motion table)")
    ax0.plot(BODY_X, res.tables["data"][q], "k.", ms=6, label="measured mean curve")
    ax0.set_xlabel("x (body lengths from the snout)")
    ax0.set_ylabel("y (body lengths)")
    ax0.set_title("body curve at the switch (phase 1/4 beat)")
    ax0.legend(fontsize=8)
    u = np.linspace(0, 1, 600)
    phi = 2 * math.pi * u
    j = int(round(0.7 * (BODY_X.size - 1)))
    kind = phase_kind(phi)
    hard = np.where(kind == OUTGOING, poly_curve(res.standing["outgoing"], [BODY_X[j]])[0], poly_curve(res.standing["returning"], [BODY_X[j]])[0]) * np.sin(phi)
    ax1.plot(u, hard, color="0.6", lw=1, label="phase polynomials, hard switch")
    ax1.plot(u, table_spline(res.tables["standing_averaged"])(u)[:, j], "C1", lw=1.5, label="averaged polynomial transition")
    ax1.plot(u, table_spline(res.tables["standing"])(u)[:, j], "C0", lw=2, label="mean values + cubic spline")
    ax1.plot(u, table_spline(res.tables["travelling"])(u)[:, j], "C2--", lw=1.5, label="travelling (complex mode)")
    ax1.plot(np.arange(m) / m, res.tables["data"][:, j], "k.", ms=4, label="measured phase means")
    w = res.motion["parameters"]["standing"]["transition_beats"]
    for c in (0.0, 0.25, 0.5, 0.75, 1.0):
        ax1.axvspan(c - w, c + w, color="C0", alpha=0.07)
    ax1.set_xlim(0, 1)
    ax1.set_xlabel("beat phase (beats)")
    ax1.set_ylabel(f"lateral at x = {BODY_X[j]:.2f} (body lengths)")
    ax1.set_title("transitions (shaded windows)")
    ax1.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_surface(res: LearnResult, path):
    """The surface y(x, t) over two beats: the source's mean beat (phase means) beside the chosen
    model's, as maps on one colour scale."""
    plt = _plt()
    f = res.motion["freq_hz"]
    t = np.linspace(0, 2 / f, 200)
    model = res.motion["model"]
    src = table_spline(res.tables["data"])(t * f)
    mod = table_spline(res.tables[model])(t * f)
    lim = float(max(np.abs(src).max(), np.abs(mod).max()))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    fit = res.motion["fit"]
    for ax, y, title in ((axes[0], src, f"source: mean beat of {fit['beats']} beats, TI {fit['travelling_index']:.2f}"),
                         (axes[1], mod, f"{model} model, TI {fit[f'travelling_index_{model}']:.2f}, held-out R² {fit[f'r2_{model}']:.3f}")):
        im = ax.pcolormesh(BODY_X, t * 1000, y, cmap="coolwarm", shading="auto", vmin=-lim, vmax=lim)
        ax.set_xlabel("x (body lengths from the snout)")
        ax.set_title(title, fontsize=9)
    axes[0].set_ylabel(f"t (ms), tail beat {f:.3f} Hz")
    fig.colorbar(im, ax=axes, label="lateral y (body lengths)")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_tail(res: LearnResult, path, seconds=3.0):
    """Tail-tip lateral displacement (the beat, slow component taken out) of the longest swimming
    stretch over its first ``seconds``, with both models at the measured beat phase; turns shaded."""
    plt = _plt()
    d = res.data
    ids, counts = np.unique(d.stretch, return_counts=True)
    sel = np.flatnonzero(d.stretch == ids[np.argmax(counts)])
    sel = sel[d.t[sel] - d.t[sel][0] <= seconds]
    t = d.t[sel] - d.t[sel][0]
    fig, ax = plt.subplots(figsize=(10, 3.8))
    turn = d.turning[sel]
    if turn.any():
        ax.fill_between(t, 0, 1, where=turn, color="0.9", transform=ax.get_xaxis_transform(), label="turning")
    ax.plot(t, d.lateral[sel, -1], "k.", ms=3, label="measured")
    fit = res.motion["fit"]
    ax.plot(t, predict(res.tables["standing"], d.phase[sel])[:, -1], "C0", lw=1.2, label=f"standing (held-out R² {fit['r2_standing']:.3f})")
    ax.plot(t, predict(res.tables["travelling"], d.phase[sel])[:, -1], "C2--", lw=1.2, label=f"travelling (held-out R² {fit['r2_travelling']:.3f})")
    ax.set_xlabel("t (s) in the longest swimming stretch")
    ax.set_ylabel("tail-tip lateral (body lengths)")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _model_wave(res: LearnResult):
    """Envelope and phase along the body of the chosen model's table (its first harmonic)."""
    tab = res.tables[res.motion["model"]]
    phi = 2 * math.pi * np.arange(tab.shape[0]) / tab.shape[0]
    return wave_shape(first_harmonic(tab, phi))


def plot_envelope(res: LearnResult, path):
    """The body-wave envelope: amplitude of the beat along the body, the source's and the model's."""
    plt = _plt()
    env_s, _ = wave_shape(first_harmonic(res.data.lateral, res.data.phase))
    env_m, _ = _model_wave(res)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(BODY_X, env_s, "ko", ms=4, label="source (first harmonic)")
    ax.plot(BODY_X, env_m, "C3", lw=2, label=f"{res.motion['model']} model")
    ax.set_xlabel("x (body lengths from the snout)")
    ax.set_ylabel("amplitude (body lengths)")
    ax.set_title(f"body-wave envelope, tail {env_s[-1]:.3f} BL")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_phase(res: LearnResult, path):
    """The phase of the beat along the body (0 at the tail tip; rising toward the tail for a wave that
    runs from head to tail), the source's and the model's; where the amplitude is under a tenth of the
    tail's the phase is drawn faint (it means little there)."""
    plt = _plt()
    env_s, lag_s = wave_shape(first_harmonic(res.data.lateral, res.data.phase))
    env_m, lag_m = _model_wave(res)
    fig, ax = plt.subplots(figsize=(6, 4))
    strong = env_s >= 0.1 * env_s.max()
    ax.plot(BODY_X[~strong], lag_s[~strong], "o", color="0.7", ms=4)
    ax.plot(BODY_X[strong], lag_s[strong], "ko", ms=4, label="source")
    ax.plot(BODY_X, lag_m, "C3", lw=2, label=f"{res.motion['model']} model")
    sc = res.score
    ax.set_xlabel("x (body lengths from the snout)")
    ax.set_ylabel("phase (rad, 0 at the tail tip)")
    ax.set_title(f"phase along the body: lag 0.4 BL to the tail {sc['phase_lag_rad']:.2f} rad", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_cv(res: LearnResult, path):
    """Held-out-beat R^2 against polynomial degree for both models."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for k, c in (("standing", "C0"), ("standing_averaged", "C1"), ("travelling", "C2")):
        ds = sorted(res.cv[k])
        ax.plot(ds, [res.cv[k][d] for d in ds], "o-", color=c, label=k)
    ax.set_xlabel("polynomial degree")
    ax.set_ylabel("held-out R²")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_all(res: LearnResult, folder) -> list:
    """Write every figure into ``folder`` (created); return the paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    figures = (("surface", plot_surface), ("tail", plot_tail), ("envelope", plot_envelope), ("phase", plot_phase),
               ("polynomials", plot_polynomials), ("transition", plot_transition), ("cv", plot_cv))
    for name, fn in figures:
        p = out / f"{name}.png"
        fn(res, p)
        paths.append(p)
    return paths
