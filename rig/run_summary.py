"""What a run of the rig amounts to: the live summary line, and at the end ``summary.json`` and
``latency.json`` in the session folder, from what the launcher collected."""

from __future__ import annotations

import time

import numpy as np

from rig.session_summary import run_status


def summary_line(launcher) -> str:
    """The live one-line summary: each node's rate, skipped or dropped frames and latency, then end to end."""
    parts = []
    for name in launcher.nodes:
        if name == "console":  # no stats of its own: its page shows the others'
            continue
        s = launcher.stats.get(name)
        p = launcher.procs[name]
        if p.restart_due is not None or p.poll() is not None:
            parts.append(f"{name} DOWN")
            continue
        if s is None:
            parts.append(f"{name} -")
            continue
        rate = s["rates"].get("processed_hz", 0.0)
        text = f"{name} {rate:.0f}/s"
        skipped = s["counts"].get("skipped", 0)
        if name != "capture":
            text += f" skip {skipped}"
        else:
            text += f" drop {s['figures'].get('camera_dropped', 0)}"
        lat = s["figures"].get("latency_ms", {})
        if lat.get("n"):
            text += f" {lat['p50']:.1f}ms"
        parts.append(text)
    over = getattr(launcher, "overloaded", {})
    if over:  # first, so a narrow terminal still shows it
        parts.insert(0, "OVERLOAD " + "; ".join(f"{o.stage} skips {o.percent:.1f} %: {o.hint.split(' (')[0]}" for o in over.values()))
    e2e = launcher.latency.array("end_to_end")[-400:]
    if e2e.size:
        parts.append(f"end-to-end p50 {np.percentile(e2e, 50):.1f} ms p99 {np.percentile(e2e, 99):.1f} ms")
    return " | ".join(parts)

def finish(launcher, exit_s: dict) -> dict:
    """Write the run's ``summary.json`` and ``latency.json`` into its session folder; return the summary.

    ``exit_s``: how long each node took to exit when stopped (:meth:`rig.launcher.Launcher.stop`).
    """
    duration = time.monotonic() - (launcher.camera_started or time.monotonic())
    summary = {"duration_s": round(duration, 3), "nodes": launcher.nodes, "stop_s": exit_s, "exit_codes": dict(launcher.exit_codes),
               "events": launcher.events, "stages": {}}
    if launcher.ended_node:
        summary["ended_by"] = launcher.ended_node
    if launcher.stop_failures:
        summary["stop_failures"] = dict(launcher.stop_failures)
    lost = {**launcher.lines_lost, **{f"forwarding {n}": p.lines_lost for n, p in launcher.procs.items() if p.lines_lost}}
    if lost:
        summary["lines_lost"] = lost
    for name in launcher.nodes:
        s = launcher.stats.get(name, {})
        proc = launcher.procs.get(name)
        summary["stages"][name] = {"counts": total_counts(launcher, name), "figures": s.get("figures", {}),
                                   "restarts": proc.restarts if proc else 0}
        c0, c1 = launcher.cpu_start.get(name), launcher.cpu_end.get(name)
        if c0 is not None and c1 is not None and duration > 0 and proc is not None and not proc.restarts:
            summary["stages"][name]["cpu_percent"] = round(100.0 * (c1 - c0) / duration, 1)
        if launcher.rss_end.get(name) is not None:
            summary["stages"][name]["rss_mb"] = round(launcher.rss_end[name], 1)
    cap = summary["stages"].get("capture", {}).get("counts", {})
    span = launcher.exposure_span
    if cap.get("processed", 0) > 1 and span is not None and span[1] > span[0]:
        # frames published over the exposures they span: the camera may start before the launcher
        # has seen every node ready, so the run's wall time would overstate the rate
        summary["camera_fps_achieved"] = round((cap["processed"] - 1) / ((span[1] - span[0]) / 1e9), 2)
    elif duration > 0 and cap.get("processed"):
        summary["camera_fps_achieved"] = round(cap["processed"] / duration, 2)
    latency = {"end_stage": launcher.latency.end_stage, "figures": {}, "histograms": {}}
    for name in launcher.latency.samples:
        a = launcher.latency.array(name)
        if a.size:
            latency["figures"][name] = {"n": int(a.size), **dict(zip(("p50", "p95", "p99"), map(float, np.percentile(a, [50, 95, 99])))), "max": float(a.max())}
            counts, edges = np.histogram(a, bins=60)
            latency["histograms"][name] = {"counts": counts.tolist(), "edges_ms": edges.tolist()}
    summary["latency_ms"] = latency["figures"]
    summary["poses"] = launcher.session.pose_summary()  # rows per published frame: how many have no pose, and why
    launcher.session.write_json("latency.json", latency)
    failed = launcher.failed_node
    status = run_status(failed, launcher.procs[failed].reason() if failed in launcher.procs else "", launcher.stop_failures,
                        getattr(launcher, "error", None), cap.get("published", 0))
    return launcher.session.write_summary(summary, status)  # with the wall clock, status and spans; report.html

def total_counts(launcher, name: str) -> dict:
    """A node's counts over the whole run: the last stats of each of its processes (a restarted node
    counts from zero again), summed; a count that is not a number is the newest process's."""
    by_pid = launcher.counts_by_pid.get(name) or {None: launcher.stats.get(name, {}).get("counts", {})}
    total: dict = {}
    for counts in by_pid.values():
        for key, value in counts.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and isinstance(total.get(key, 0), (int, float)):
                total[key] = total.get(key, 0) + value
            else:
                total[key] = value
    return total


def format_summary(summary: dict) -> str:
    """The run's summary as the lines printed when it ends: counts per node, then latency per figure."""
    lines = [f"ran {summary['duration_s']:.1f} s" + (f", camera at {summary['camera_fps_achieved']:.1f} fps" if "camera_fps_achieved" in summary else "")]
    for name, st in summary["stages"].items():
        c = st["counts"]
        text = f"  {name:<9} published {c.get('published', 0):>7}  processed {c.get('processed', 0):>7}  skipped {c.get('skipped', 0):>5}  errors {c.get('errors', 0)}"
        if name == "capture":
            text += f"  camera drops {st['figures'].get('camera_dropped', 0)}"
        if "cpu_percent" in st:
            text += f"  cpu {st['cpu_percent']:.0f}%"
        if st.get("restarts"):
            text += f"  restarts {st['restarts']}"
        lines.append(text)
    for name, f in summary["latency_ms"].items():
        lines.append(f"  latency {name:<11} p50 {f['p50']:7.2f} ms  p99 {f['p99']:7.2f} ms  max {f['max']:7.2f} ms  (n={f['n']})")
    return "\n".join(lines)
