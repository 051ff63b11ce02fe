"""Learning the swimming motion from a Poses CSV (the Virtual fish paper, and beyond it).

Steps (ARCHITECTURE.md):

1-3. The beat of every swimming stretch, turns included, in the fish's own frame, with its beat phase,
     the tail-beat frequency B (stored in Hz) and the stride (:mod:`animator.extract`,
     :mod:`animator.bodyframe`, :mod:`animator.phases`).
4-6. The paper's standing model with its transitions and the travelling (complex-mode) model
     (:mod:`animator.models`).
7.   Both models are scored by R^2 on held-out whole beats (k-fold by beat); the polynomial degree is
     chosen by the same cross-validation unless the config fixes it; the config picks which model is
     baked into the motion file (``generator = "auto"`` takes the better R^2).
8.   The figures a biologist reads the fit by (:mod:`animator.score`): tail-beat frequency, the body
     wave's envelope and phase along the body, the travelling index (Feeny 2008).

The body phase ``phi`` is the tail's beat phase: 0 at an upward zero crossing of the tail tip, pi/2 at
its maximum (see :func:`animator.phases.beat_phase`); ``phi = 2 pi B t`` in the motion file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from animator.extract import LearnData, extract, mean_beat_of, uncurl
from animator.models import (
    fill_periodic,
    fit_standing,
    fit_travelling,
    phase_means,
    predict,
    standing_table,
    table_spline,
    travelling_shape,
    travelling_table,
)
from animator.score import score_data
from rig import body
from rig import motion as rmotion

#: held-out R^2 by which the travelling model must beat the standing one for ``generator = "auto"``
AUTO_MARGIN = 0.005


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

    Whole beats are held out (k-fold by beat). A held-out curve in a turn has its C-bend taken out
    with the training beats' mean beat (:func:`animator.extract.uncurl`), as learning does, so what it
    knows of the held-out beats is only what the training beats say.

    Returns
    -------
    dict
        ``{model: {degree: r2}}`` for 'standing', 'standing_averaged' and 'travelling'.
    """
    folds = min(int(cfg.folds), data.n_beats)
    fold = np.mod(data.beat, folds)
    out = {k: {} for k in ("standing", "standing_averaged", "travelling")}
    tests = []
    for f in range(folds):
        train, test = fold != f, fold == f
        if train.sum() < 4 or test.sum() == 0:
            continue
        mean_beat = mean_beat_of(data.lateral[train], data.phase[train])
        y = uncurl(data.before_uncurl[test], data.phase[test], data.turning[test], mean_beat)
        tests.append((train, test, y))
    for d in degrees:
        res = {k: 0.0 for k in out}
        tot = 0.0
        for train, test, y in tests:
            _, _, tables = model_tables(data.lateral[train], data.phase[train], d, d, cfg)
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
    score : dict
        The source fish's figures (:func:`animator.score.score_data`).
    """

    motion: dict = field(default_factory=dict)
    data: LearnData = field(default_factory=LearnData)
    standing: dict = field(default_factory=dict)
    travelling: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)
    cv: dict = field(default_factory=dict)
    score: dict = field(default_factory=dict)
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
    stride = data.stride_bl
    score = score_data(data, tables["data"])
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
            "stride": "least squares of speed = stride_bl * f over the whole beats of every swimming stretch",
            # stride = s0 + s1 (A - A_ref), A the tail amplitude; s1 = 0 unless the beats support it
            "stride_amplitude": dict(data.stride_fit, form="speed = f * (s0_bl + s1_bl_per_bl * (A - amplitude_ref_bl)), "
                                     "A the beat's tail amplitude (half peak-to-peak, BL), within amplitude_range_bl"),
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
            "stretches": len(data.stretches),
            "turning_share": float(np.mean(data.turning)) if data.turning.size else 0.0,
            "swum_s": float(sum(data.stretches_s)),
            "beats": data.n_beats,
            "curves": int(data.phase.size),
            "length_px": float(data.length_px),
            "area_px": float(data.area_px) if math.isfinite(data.area_px) else None,
            "fps": float(data.fps),
            "tail_amplitude_bl": float(chosen_env[-1]),
        },
        "score": {k: v for k, v in score.items() if k not in ("envelope", "phase_rad")},
        "source": dict(source or {}),
    }
    return LearnResult(motion=motion, data=data, standing=sp, travelling=tp, tables=tables, cv=cv, score=score)
