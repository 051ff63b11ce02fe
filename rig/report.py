"""``report.html`` beside ``summary.json``: a session as a biologist reads it, in plots (matplotlib, PNG).

- ``latency_time.png``: latency per stage over the run, median and 99th percentile of each second, against
  seconds since the first camera frame;
- ``latency_hist.png``: the same samples as histograms, one per stage, with their median and p99;
- ``frames.png``: frames processed and skipped per node, per second (from the nodes' stats) and in total;
- ``path.png``: the fish's head over the camera's view (image pixels, y down, as the camera sees the tank),
  coloured by time; frames without a pose are counted by reason;
- for a trial (the folder has its ``protocol.toml``), the trials package's own picture of it
  (``trial.png``: the path over the tank in mm with its zones, a heat map, per phase), shown once it is there.

Every figure says the span it covers in its title. A run without frames gets a page with its status only.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

STAGES = ("capture", "tracker", "animator", "display", "end_to_end")
#: the width of the time bins of the plots over time (s)
BIN_S = 1.0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def binned(times_s: np.ndarray, values: np.ndarray, width: float = BIN_S):
    """Median and 99th percentile of ``values`` in bins of ``width`` seconds of ``times_s``.

    Returns
    -------
    centres, p50, p99 : ndarray
        One entry per bin from the first sample's to the last's, in time order; NaN in a bin without
        samples (so that a plot shows the gap instead of a line across it).
    """
    times_s = np.asarray(times_s, dtype=float)
    values = np.asarray(values, dtype=float)
    if times_s.size == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    index = np.floor(times_s / width).astype(np.int64)
    order = np.argsort(index, kind="stable")
    index, values = index[order], values[order]
    bins, starts = np.unique(index, return_index=True)
    groups = np.split(values, starts[1:])
    every = np.arange(bins[0], bins[-1] + 1)
    p50 = np.full(every.size, np.nan)
    p99 = np.full(every.size, np.nan)
    p50[bins - bins[0]] = [np.percentile(g, 50) for g in groups]
    p99[bins - bins[0]] = [np.percentile(g, 99) for g in groups]
    return (every + 0.5) * width, p50, p99


def stats_rates(stats_path: Path) -> dict:
    """Per node, from ``stats.jsonl``: seconds (since the first stats line) and frames processed and
    skipped in each interval between its stats messages (a restarted process counts from zero again)."""
    rows: dict = {}
    t0 = None
    if not stats_path.exists():
        return {}
    for line in stats_path.read_text().splitlines():
        try:
            s = json.loads(line)
        except json.JSONDecodeError:  # a torn last line after a kill
            continue
        t = s.get("t_received_ns")
        if t is None or "name" not in s:
            continue
        t0 = t if t0 is None else t0
        rows.setdefault(s["name"], []).append(((t - t0) / 1e9, s.get("pid"), s.get("counts", {})))
    out = {}
    for name, entries in rows.items():
        times, processed, skipped = [], [], []
        prev = {}
        for t_s, pid, counts in entries:
            before = prev.get(pid, {"processed": 0, "skipped": 0})
            times.append(t_s)
            processed.append(max(0, counts.get("processed", 0) - before["processed"]))
            skipped.append(max(0, counts.get("skipped", 0) - before["skipped"]))
            prev[pid] = {"processed": counts.get("processed", 0), "skipped": counts.get("skipped", 0)}
        out[name] = (np.array(times), np.array(processed), np.array(skipped))
    return out


def _plot_latency_time(plt, series: dict, t0_ns: int, path: Path) -> bool:
    present = [s for s in STAGES if len(series.get(s, ()))]
    if not present:
        return False
    fig, axes = plt.subplots(len(present), 1, figsize=(10, 1.9 * len(present) + 0.8), sharex=True, squeeze=False)
    for ax, stage in zip(axes[:, 0], present):
        data = np.asarray(series[stage], dtype=float)
        centres, p50, p99 = binned((data[:, 0] - t0_ns) / 1e9, data[:, 1])
        ax.plot(centres, p99, color="tab:red", lw=1, marker=".", ms=3, label="p99")
        ax.plot(centres, p50, color="tab:blue", lw=1.2, marker=".", ms=3, label="median")
        ax.set_ylabel(f"{stage.replace('_', ' ')}\n(ms)")
        # a start-up second (the background being learned) would flatten the rest: cut the scale there, say so
        known = np.sort(p99[np.isfinite(p99)])
        top = float(known[-1])
        usual = max(3.0 * float(np.median(known)), 1.2 * float(known[-2]) if known.size > 1 else 0.0)
        if top > usual > 0:
            ax.set_ylim(0, usual)
            over = p99 > usual
            ax.plot(centres[over], np.full(int(over.sum()), 0.95 * usual), ls="", marker="^", color="tab:red", ms=5)
            worst = int(np.nanargmax(p99))
            ax.annotate(f"off scale: p99 {top:.0f} ms at {centres[worst]:.0f} s", xy=(centres[worst], usual), xytext=(4, -12),
                        textcoords="offset points", fontsize=8, color="tab:red")
        else:
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time since the first camera frame (s)")
    fig.suptitle(f"Latency per stage, each {BIN_S:g} s of the whole run: median and 99th percentile")
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return True


def _plot_latency_hist(plt, series: dict, path: Path) -> bool:
    present = [s for s in STAGES if len(series.get(s, ()))]
    if not present:
        return False
    cols = min(3, len(present))
    rows = -(-len(present) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.8 * rows + 0.6), squeeze=False)
    for ax in axes.flat[len(present):]:
        ax.set_visible(False)
    for ax, stage in zip(axes.flat, present):
        values = np.asarray(series[stage], dtype=float)[:, 1]
        p50, p99 = np.percentile(values, [50, 99])
        top = max(min(float(values.max()), 2.0 * p99), 1e-3)  # a rare long stall would squash the rest
        ax.hist(np.clip(values, 0, top), bins=60, range=(0, top), color="tab:gray")
        ax.axvline(p50, color="tab:blue", lw=1, label=f"median {p50:.2f}")
        ax.axvline(p99, color="tab:red", lw=1, label=f"p99 {p99:.2f}")
        beyond = int((values > top).sum())
        note = f", {beyond} above {top:.0f} ms in the last bin, max {values.max():.0f}" if beyond else ""
        ax.set_title(f"{stage.replace('_', ' ')} (n={values.size}{note})", fontsize=9)
        ax.set_xlabel("ms")
        ax.legend(fontsize=7)
    fig.suptitle("Latency per stage over the whole run, one sample per camera frame (ms)")
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return True


def _plot_frames(plt, rates: dict, nodes: list, path: Path) -> bool:
    names = [n for n in nodes if n in rates] + [n for n in rates if n not in nodes]
    if not names:
        return False
    fig, (ax, bar) = plt.subplots(1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [3, 1]})
    totals_p, totals_s = [], []
    for name in names:
        t, processed, skipped = rates[name]
        line, = ax.plot(t, processed, lw=1.2, label=f"{name} processed")
        if skipped.any():
            ax.plot(t, skipped, lw=1, ls="--", color=line.get_color(), label=f"{name} skipped")
        totals_p.append(int(processed.sum()))
        totals_s.append(int(skipped.sum()))
    ax.set_xlabel("time since the first stats (s)")
    ax.set_ylabel("frames per stats interval")
    ax.set_title("Frames per node, per stats interval (1 s)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    x = np.arange(len(names))
    bar.bar(x, totals_p, color="tab:green", label="processed")
    bar.bar(x, totals_s, bottom=totals_p, color="tab:orange", label="skipped")
    bar.set_xticks(x, names, rotation=30, fontsize=8)
    bar.set_title("whole run", fontsize=10)
    bar.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return True


def _plot_path(plt, session_dir: Path, frame_size, path: Path) -> dict | None:
    poses_path = session_dir / "poses.csv"
    if not poses_path.exists():
        return None
    from rig.poses import read_poses

    table = read_poses(poses_path)
    if len(table) == 0:
        return None
    found = table.found.astype(bool)
    reasons = {}
    if table.reason is not None:
        for r in table.reason[~found]:
            reasons[str(r) or "lost"] = reasons.get(str(r) or "lost", 0) + 1
    elif (~found).any():
        reasons["lost"] = int((~found).sum())
    fig, ax = plt.subplots(figsize=(8, 8 * frame_size[1] / frame_size[0] + 0.8))
    head = table.head[found]
    span = f"{table.t_s[0]:.1f}-{table.t_s[-1]:.1f} s"
    if head.size:
        points = ax.scatter(head[:, 0], head[:, 1], c=table.t_s[found], s=2, cmap="viridis")
        fig.colorbar(points, ax=ax, label="time since the first camera frame (s)", shrink=0.8)
    ax.set_xlim(0, frame_size[0])
    ax.set_ylim(frame_size[1], 0)  # image coordinates: y down, as the camera sees the tank
    ax.set_aspect("equal")
    ax.set_xlabel("x (camera px)")
    ax.set_ylabel("y (camera px)")
    missing = ", ".join(f"{n} {k}" for k, n in sorted(reasons.items())) or "none"
    ax.set_title(f"The fish's head over the camera's view, {span}\n{int(found.sum())} of {len(table)} frames with a pose "
                 f"(without: {missing})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return {"frames": len(table), "found": int(found.sum()), "without_pose": reasons}


def _table(rows: list[list], header: list[str]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Virtual fish session {name}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:1em auto;color:#222}} table{{border-collapse:collapse;margin:.5em 0}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}} th{{background:#eee}} .status{{font-size:1.2em;padding:.3em .6em;
display:inline-block}} .ok{{background:#d9f2d9}} .bad{{background:#f8d7d7}} img{{max-width:100%;display:block;margin:.5em 0 1.5em}}
</style></head><body>
<h1>Session {name}</h1>
<p class="status {cls}">{status}</p>
<p>{when}</p>
{tables}
{figures}
<p><small>Written by {version}. Figures and numbers: summary.json, latency.json; every stream as CSV beside this page.</small></p>
</body></html>
"""


def write_report(session_dir: Path, summary: dict, series: dict, t0_ns: int | None, frame_size=(1280, 1024),
                 fps: float | None = None) -> list[Path]:
    """Write ``report.html`` and its PNGs into ``session_dir``; returns the files written.

    ``summary``: the readable summary (:func:`rig.session_summary.readable`); ``series``: stage ->
    sequence of (exposure ns, latency ms) (:class:`rig.session_summary.LatencySeries`); ``t0_ns``: the
    first camera frame's exposure (ns), the origin of the time axes; ``frame_size`` (w, h) and ``fps``:
    the camera's, as configured.
    """
    session_dir = Path(session_dir)
    written, figures = [], []
    status = summary.get("status", "?")
    rates = stats_rates(session_dir / "stats.jsonl")
    has_data = any(len(series.get(s, ())) for s in STAGES) or (session_dir / "poses.csv").exists() or rates
    if has_data:
        plt = _pyplot()
        t0 = t0_ns if t0_ns is not None else min((series[s][0][0] for s in STAGES if len(series.get(s, ()))), default=0)
        plots = [("latency_time.png", lambda p: _plot_latency_time(plt, series, t0, p), "Latency over time"),
                 ("latency_hist.png", lambda p: _plot_latency_hist(plt, series, p), "Latency distribution"),
                 ("frames.png", lambda p: _plot_frames(plt, rates, summary.get("nodes", []), p), "Frames per node"),
                 ("path.png", lambda p: _plot_path(plt, session_dir, frame_size, p), "The fish's path")]
        for name, plot, title in plots:
            if plot(session_dir / name):
                written.append(session_dir / name)
                figures.append(f'<h2>{html.escape(title)}</h2><img src="{name}" alt="{html.escape(title)}">')
    if (session_dir / "trial.png").exists() or (session_dir / "protocol.toml").exists():
        # a trial: the trials package draws its picture (the path in tank mm, the zones), maybe after this page
        figures.append('<div><h2>The trial: path over the tank and its zones</h2><img src="trial.png" alt="the trial" '
                       'onerror="this.parentNode.style.display=\'none\'"></div>')
    stage_rows = []
    for name, st in summary.get("stages", {}).items():
        c = st.get("counts", {})
        dropped = st.get("figures", {}).get("camera_dropped", "") if name == "capture" else ""
        stage_rows.append([name, c.get("published", ""), c.get("processed", ""), c.get("skipped", ""), dropped,
                           c.get("errors", 0) + c.get("errors_wire", 0), st.get("restarts", 0)])
    lat_rows = [[name, f["n"], f"{f['p50']:.2f}", f"{f['p95']:.2f}", f"{f['p99']:.2f}", f"{f['max']:.2f}"]
                for name, f in summary.get("latency_ms", {}).items() if isinstance(f, dict)]
    tables = ""
    if stage_rows:
        tables += "<h2>Frames per node (whole run)</h2>" + _table(stage_rows, ["node", "published", "processed", "skipped", "camera drops", "errors", "restarts"])
    if lat_rows:
        tables += "<h2>Latency (ms, whole run, one sample per camera frame)</h2>" + _table(lat_rows, ["stage", "n", "median", "p95", "p99", "max"])
    rate = f", camera at {summary['camera_fps_achieved']} fps" if "camera_fps_achieved" in summary else ""
    rate += f" ({fps:g} configured)" if rate and fps else ""
    when = (f"From {summary.get('started', '?')} to {summary.get('ended', '?')}: {summary.get('duration_s', 0)} s of camera frames"
            f"{rate}, {summary.get('frames', 0)} frames.")
    from rig import version

    page = PAGE.format(name=html.escape(session_dir.name), status=html.escape(status), cls="ok" if status == "ok" else "bad",
                       when=html.escape(when), tables=tables, figures="\n".join(figures), version=html.escape(version.describe()))
    from rig.session import write_atomic

    write_atomic(session_dir / "report.html", page)
    written.append(session_dir / "report.html")
    return written
