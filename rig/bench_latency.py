"""``vfish bench latency``: the whole loop on the sim camera, latency per stage and end to end.

Runs ``vfish sim`` (every node as its own process, the display headless) for ``--seconds`` and reports,
from the ``t`` chains of the pose, stimulus and shown messages, p50/p95/p99/max of each stage
(``capture``, ``tracker``, ``animator``, ``display``) and ``end_to_end`` (exposure -> shown of the first
stimulus descending from each camera frame), frames published/processed/skipped per stage, and CPU per
process. It covers the stages that exist in this installation.

Counts (ARCHITECTURE.md, Benchmarks): ``camera_fps`` (the rate the camera achieved),
``tracker_processed_share`` (frames tracked / frames published), and ``end_to_end_p95_first_third_ms``
and ``end_to_end_p95_last_third_ms`` (the run's end-to-end samples in three parts by time: a backlog
shows as a last third slower than the first). ``--hog N`` runs N busy processes, each pinned to a
core of its own (the highest-numbered ones), for the whole run: a stand-in for a slower machine or a
busy lab PC.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rig.bench_tap import Tap, pipeline_ms, prediction_errors, sim_truth
from rig.benchreport import BenchReport
from rig.cli import examples, frame_size, positive
from rig.launch_cli import load_sim_config
from rig.launcher import launch
from rig.nodes import check_nodes

STAGES = ("capture", "tracker", "animator", "display", "end_to_end")


def plot_latency(report: BenchReport, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in (*STAGES, "pipeline", "staleness") if n in report.samples and report.samples[n].size]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for name in names:
        a = report.samples[name]
        axes[0].hist(a, bins=80, histtype="step", label=f"{name} (p50 {report.figures[name]['p50']:.2f} ms)")
    axes[0].set_xlabel("latency (ms)")
    axes[0].set_ylabel("messages")
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=8)
    axes[0].set_title("latency per stage")
    if "end_to_end" in names:
        a = report.samples["end_to_end"]
        axes[1].plot(a, ".", ms=2)
        axes[1].set_xlabel("shown camera frame (count)")
        axes[1].set_ylabel("end to end (ms)")
        axes[1].set_title("exposure -> shown, over the run")
    fig.suptitle(f"vfish bench latency: {report.params.get('size')} at {report.params.get('fps')} fps, {report.params.get('seconds')} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: what each hog process runs: a busy loop on the one core it is pinned to
_HOG = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True:\n    pass\n"


def start_hogs(n: int) -> tuple[list, list[int]]:
    """``n`` busy processes, each pinned to one of the highest-numbered cores this process may use."""
    cores = sorted(os.sched_getaffinity(0))
    if n > len(cores):
        raise SystemExit(f"vfish bench latency: --hog {n}: only {len(cores)} cores here")
    pinned = cores[len(cores) - n:]
    return [subprocess.Popen([sys.executable, "-c", _HOG, str(c)], stdin=subprocess.DEVNULL) for c in pinned], pinned


def stop_hogs(procs) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(5)


def add_backlog_counts(report: BenchReport, e2e: np.ndarray) -> None:
    """p95 of the first and the last third of the end-to-end samples (in the order of the run)."""
    if e2e.size >= 3:
        thirds = np.array_split(np.asarray(e2e, dtype=float), 3)
        report.counts["end_to_end_p95_first_third_ms"] = round(float(np.percentile(thirds[0], 95)), 3)
        report.counts["end_to_end_p95_last_third_ms"] = round(float(np.percentile(thirds[-1], 95)), 3)


def add_tap_figures(report: BenchReport, tap: Tap, config, trigger: str) -> None:
    """``pipeline``, and where the camera free-runs, ``prediction_mm``, ``lag_mm`` and their ratio
    (:mod:`rig.bench_tap`), with the sim fish's speeds in ``params``."""
    a = pipeline_ms(tap.stimuli)
    if a.size:
        report.add_figure("pipeline", a)
    report.params["sim_fish"] = {"swim_speed_bl_s": config.sim.swim_speed, "burst_speed_bl_s": config.sim.burst_speed,
                                 "burst_share": config.sim.burst_share}
    if trigger != "none":  # exposures at the box's pulses: the sim's time of a frame is not frame / fps
        return
    err = prediction_errors(tap.stimuli, sim_truth(config), config.fish.length_mm)
    for name, unit in (("prediction_mm", "mm"), ("lag_mm", "mm")):
        if err[name].size:
            report.add_figure(name, err[name], unit=unit)
    report.counts["prediction_samples"] = int(err["prediction_mm"].size)
    report.counts["prediction_stimuli_with_live_fish"] = err["considered"]
    if err["speed_bl_s"].size:
        report.counts["sim_fish_speed_bl_s_max"] = round(float(err["speed_bl_s"].max()), 2)
    if err["prediction_mm"].size and err["lag_mm"].size:
        report.add_ratio("prediction_mm", "lag_mm", "p95")


def main(argv=None) -> int:
    parser = examples(argparse.ArgumentParser(prog="vfish bench latency", description="Latency of the whole loop on the sim camera, per stage and end to end."),
                      "vfish bench latency --seconds 30 -o latency.json",
                      "vfish bench latency --seconds 30 --hog 1 -o hog.json   # a busy process on one core beside the rig")
    parser.add_argument("--seconds", type=positive(float), default=20.0, help="how long to run (default 20)")
    parser.add_argument("--fps", type=positive(float), default=200.0, help="camera rate (default 200)")
    parser.add_argument("--size", type=frame_size, default=(1280, 1024), help="camera frame size WxH (default 1280x1024)")
    parser.add_argument("--trigger", choices=["none", "sim"], default="none", help="exposures from the simulated trigger box")
    parser.add_argument("--config", help="rig config TOML (default: every default)")
    parser.add_argument("--display-size", type=frame_size, default=(960, 540), help="headless display pixels (default 960x540)")
    parser.add_argument("--session", help="session folder (default: a temporary one)")
    parser.add_argument("--hog", type=positive(int, zero=True), default=0,
                        help="run N busy processes, each pinned to a core, for the whole run (default 0)")
    parser.add_argument("--burst-speed", type=positive(float, zero=True), default=8.0,
                        help="speed of the sim fish's burst runs, body lengths/s, for prediction_mm and lag_mm (default 8; 0: the config's sim fish)")
    parser.add_argument("-o", "--output", help="write the JSON report here")
    parser.add_argument("--plot", help="write a PNG of the latency histograms and the end-to-end trace")
    parser.add_argument("--console", action="store_true", help="run the console too and open its page in headless chromium "
                        "in blocks, open and closed in turn: end_to_end_console against end_to_end_plain, the console's CPU")
    parser.add_argument("--console-block-s", type=positive(float), default=5.0, help="with --console: length of each block (s, default 5)")
    args = parser.parse_args(argv)
    overrides = {"capture": {"source": "sim", "fps": args.fps, "width": args.size[0], "height": args.size[1], "trigger": args.trigger}}
    if args.burst_speed:
        overrides["sim"] = {"burst_speed": args.burst_speed}
    config = load_sim_config(args.config, overrides, args.display_size)
    check_nodes(config, source=args.config)  # before a session folder is made or a node started
    session = Path(args.session) if args.session else Path(tempfile.mkdtemp(prefix="vfish-bench-latency-"))
    page = None
    if args.console:  # the console package by dotted name: rig imports no other package at import time
        console_bench = importlib.import_module("console.bench")
        config = console_bench.bench_config(config)
        page = console_bench.PageBlocks(config, args.console_block_s)
        page.start()
    tap = Tap(config)  # stimulus and shown messages, for pipeline, prediction_mm and lag_mm
    tap.start()
    hogs, hog_cores = start_hogs(args.hog) if args.hog else ([], [])
    try:
        try:
            launcher = launch(config, session, args.seconds, live=False, on_tick=page.on_tick if page else None)
        finally:
            if page is not None:
                page.stop()
    finally:
        stop_hogs(hogs)
        tap.stop()
    summary = launcher.summary
    report = BenchReport("latency", {"seconds": args.seconds, "fps": args.fps, "size": f"{args.size[0]}x{args.size[1]}",
                                     "trigger": args.trigger, "display_size": f"{args.display_size[0]}x{args.display_size[1]}",
                                     "nodes": launcher.nodes, "end_stage": launcher.latency.end_stage, "session": str(session),
                                     "hog": args.hog, "hog_cores": hog_cores})
    for name in (*STAGES, "staleness"):
        a = launcher.latency.array(name)
        if a.size:
            report.add_figure(name, a)
    add_tap_figures(report, tap, config, args.trigger)
    for name, st in summary["stages"].items():
        c = st["counts"]
        report.counts[name] = {"published": c.get("published", 0), "processed": c.get("processed", 0), "skipped": c.get("skipped", 0),
                               "errors": c.get("errors", 0), "cpu_percent": st.get("cpu_percent"), "rss_mb": st.get("rss_mb")}
    cap = summary["stages"].get("capture", {})
    report.counts["camera_fps"] = summary.get("camera_fps_achieved")
    report.counts["camera_fps_achieved"] = summary.get("camera_fps_achieved")
    report.counts["camera_dropped"] = cap.get("figures", {}).get("camera_dropped", 0)
    trk = report.counts.get("tracker")
    if trk and cap.get("counts", {}).get("published"):
        report.ratios["tracker_processed/capture_published"] = trk["processed"] / cap["counts"]["published"]
        report.counts["tracker_processed_share"] = round(trk["processed"] / cap["counts"]["published"], 4)
    add_backlog_counts(report, launcher.latency.array("end_to_end"))
    if summary.get("poses"):
        report.counts["poses_rows"] = {k: summary["poses"][k] for k in ("rows", "with_pose", "skipped", "dropped")}
    if page is not None:
        page.add_figures(report)
    report.emit(args.output)
    if args.plot:
        plot_latency(report, args.plot)
        print(f"wrote {args.plot}")
    return launcher.status
