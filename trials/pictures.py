"""The picture of a trial: per phase, the head's path over the tank with the zones, and a heat map.

Drawn in tank mm as filmed (x right, y down), so the picture looks like the camera's view. Matplotlib
with the Agg backend (no display needed).
"""

from __future__ import annotations

import numpy as np

ZONE_COLOURS = ("tab:orange", "tab:blue", "tab:green", "tab:purple", "tab:brown")


def trial_picture(path, t_s, head_mm, phases, zones, tank_mm, title: str = "", bin_mm: float = 5.0) -> None:
    """Write the trial's picture (PNG) to ``path``: one column per phase, the path on top, the heat map
    (time per ``bin_mm`` square, s) below.

    Parameters
    ----------
    t_s, head_mm : arrays (n,), (n, 2)
        Exposure times (s from the trial's start) and head points (tank mm, NaN where untracked).
    phases : list of trials.protocol.PhaseRun
    zones : list of trials.zones.Zone
    tank_mm : (width, height)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    t = np.asarray(t_s, float)
    head = np.asarray(head_mm, float).reshape(-1, 2)
    w, h = tank_mm
    n = max(1, len(phases))
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 2 * 3.6 * h / w + 1.2), squeeze=False)
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    bins = (max(1, int(np.ceil(w / bin_mm))), max(1, int(np.ceil(h / bin_mm))))
    for i, phase in enumerate(phases):
        sel = (t >= phase.t0) & (t < phase.t1)
        p = head[sel]
        for row in (0, 1):
            ax = axes[row, i]
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            for j, z in enumerate(zones):
                if z.rest:
                    continue
                colour = ZONE_COLOURS[j % len(ZONE_COLOURS)]
                ax.add_patch(Polygon(np.asarray(z.points), closed=True, fill=row == 0, alpha=0.15 if row == 0 else 1.0,
                                     edgecolor=colour, facecolor=colour, lw=1.0))
                if row == 0:
                    cx, cy = np.mean(np.asarray(z.points), axis=0)
                    label = phase.show.get(z.display, "") if z.display else ""
                    ax.text(cx, cy, f"{z.display}\n{label}", ha="center", va="center", fontsize=6, color=colour)
        ax = axes[0, i]
        ax.plot(p[:, 0], p[:, 1], lw=0.6, color="k")
        ax.set_title(f"{phase.name}\n{phase.t0:.0f}-{phase.t1:.0f} s", fontsize=8)
        ax = axes[1, i]
        ok = np.all(np.isfinite(p), axis=1)
        heat, _, _ = np.histogram2d(p[ok, 0], p[ok, 1], bins=bins, range=[[0, w], [0, h]])
        im = ax.imshow((heat * period).T, extent=(0, w, h, 0), origin="upper", cmap="magma", interpolation="nearest")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
        ax.set_xlabel("tank x (mm)", fontsize=7)
    axes[0, 0].set_ylabel("path: tank y (mm)", fontsize=7)
    axes[1, 0].set_ylabel("time per bin (s)", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
