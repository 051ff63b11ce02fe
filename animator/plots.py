"""Figures of a learned motion, like the Virtual fish paper's: the concave (outgoing) and convex
(returning) phase polynomials, the transition between them, the spline surface y(x, t) and the
tail-tip trace against both models. PNG files, matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from animator.fit import X, LearnResult, phase_kind, polyval, predict, table_spline
from animator.phases import OUTGOING, RETURNING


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
            ax.plot(X, d.lateral[i] / s[i], color="0.7", lw=0.6)
        ax.plot(X, polyval(res.standing[key]), color="C0" if k == OUTGOING else "C3", lw=2.5, label=f"P_{key}(x)")
        ax.plot(X, polyval(res.standing["averaged"]), "k--", lw=1, label="averaged")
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
    ax0.plot(X, polyval(res.standing["outgoing"]), "C0", lw=1.5, label="P_outgoing (concave)")
    ax0.plot(X, polyval(res.standing["returning"]), "C3", lw=1.5, label="P_returning (convex)")
    ax0.plot(X, polyval(res.standing["averaged"]), "C1--", lw=1.5, label="averaged polynomial")
    ax0.plot(X, res.tables["standing"][q], "b", lw=2.2, alpha=0.6, label="mean values (motion table)")
    ax0.plot(X, res.tables["data"][q], "k.", ms=6, label="measured mean curve")
    ax0.set_xlabel("x (body lengths from the snout)")
    ax0.set_ylabel("y (body lengths)")
    ax0.set_title("body curve at the switch (phase 1/4 beat)")
    ax0.legend(fontsize=8)
    u = np.linspace(0, 1, 600)
    phi = 2 * math.pi * u
    j = int(round(0.7 * (X.size - 1)))
    kind = phase_kind(phi)
    hard = np.where(kind == OUTGOING, polyval(res.standing["outgoing"], [X[j]])[0], polyval(res.standing["returning"], [X[j]])[0]) * np.sin(phi)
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
    ax1.set_ylabel(f"lateral at x = {X[j]:.2f} (body lengths)")
    ax1.set_title("transitions (shaded windows)")
    ax1.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_surface(res: LearnResult, path):
    """The spline surface y(x, t) of the chosen model over two beats (3-D surface and a map)."""
    plt = _plt()
    f = res.motion["freq_hz"]
    t = np.linspace(0, 2 / f, 160)
    y = table_spline(res.tables[res.motion["model"]])(t * f)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    xx, tt = np.meshgrid(X, t)
    ax.plot_surface(xx, tt * 1000, y, cmap="coolwarm", linewidth=0, antialiased=True)
    ax.set_xlabel("x (BL)")
    ax.set_ylabel("t (ms)")
    ax.set_zlabel("y (BL)")
    ax.set_title(f"{res.motion['model']} model y(x, t), {f:.2f} Hz")
    ax2 = fig.add_subplot(1, 2, 2)
    im = ax2.pcolormesh(X, t * 1000, y, cmap="coolwarm", shading="auto")
    fig.colorbar(im, ax=ax2, label="y (body lengths)")
    ax2.set_xlabel("x (body lengths from the snout)")
    ax2.set_ylabel("t (ms)")
    ax2.set_title(f"travelling index {res.motion['fit']['travelling_index']:.2f} (data)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_tail(res: LearnResult, path):
    """Tail-tip lateral displacement of the longest run against both models."""
    plt = _plt()
    d = res.data
    runs, counts = np.unique(d.run, return_counts=True)
    r = runs[np.argmax(counts)]
    sel = d.run == r
    fig, ax = plt.subplots(figsize=(10, 3.8))
    t = d.t[sel] - d.t[sel][0]
    ax.plot(t, d.lateral[sel, -1], "k.", ms=3, label="measured")
    fit = res.motion["fit"]
    ax.plot(t, predict(res.tables["standing"], d.phase[sel])[:, -1], "C0", lw=1.2, label=f"standing (held-out R² {fit['r2_standing']:.3f})")
    ax.plot(t, predict(res.tables["travelling"], d.phase[sel])[:, -1], "C2--", lw=1.2, label=f"travelling (held-out R² {fit['r2_travelling']:.3f})")
    ax.set_xlabel("t (s) in the longest straight run")
    ax.set_ylabel("tail-tip lateral (body lengths)")
    ax.legend(fontsize=8, loc="upper right")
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
    for name, fn in (("polynomials", plot_polynomials), ("transition", plot_transition), ("surface", plot_surface), ("tail", plot_tail), ("cv", plot_cv)):
        p = out / f"{name}.png"
        fn(res, p)
        paths.append(p)
    return paths
