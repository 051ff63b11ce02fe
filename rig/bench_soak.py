"""``vfish bench soak --minutes M``: the loop on the sim camera for a long time, memory and CPU per node.

Samples every node's resident memory and CPU use every ``--every`` seconds. Reports per node the memory
after warm-up (the first ``--warmup`` minutes) and its growth to the end, CPU percent over the run, and
the share of camera frames the tracker processed; ``--plot`` draws memory and CPU over time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rig.benchreport import BenchReport
from rig.cli import frame_size, positive
from rig.launch_cli import load_sim_config
from rig.launcher import launch
from rig.nodes import check_nodes
from rig.procstat import cpu_seconds, rss_mb


class Sampler:
    def __init__(self, every_s: float):
        self.every_s = every_s
        self.last = 0.0
        self.rows: list[dict] = []
        self._prev_cpu: dict = {}

    def __call__(self, launcher) -> None:
        now = time.monotonic()
        if launcher.camera_started is None or now - self.last < self.every_s:
            return
        self.last = now
        row = {"t_s": now - launcher.camera_started}
        for name, proc in launcher.procs.items():
            pid = proc.pid
            cpu, rss = cpu_seconds(pid), rss_mb(pid)
            prev = self._prev_cpu.get(name)
            if cpu is not None and prev is not None and prev[0] == pid:
                row[f"{name}_cpu_percent"] = 100.0 * (cpu - prev[1]) / (now - prev[2])
            if cpu is not None:
                self._prev_cpu[name] = (pid, cpu, now)
            if rss is not None:
                row[f"{name}_rss_mb"] = rss
        self.rows.append(row)


def plot_soak(sampler: Sampler, nodes, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t = np.array([r["t_s"] for r in sampler.rows]) / 60.0
    for name in nodes:
        axes[0].plot(t, [r.get(f"{name}_rss_mb", np.nan) for r in sampler.rows], label=name)
        axes[1].plot(t, [r.get(f"{name}_cpu_percent", np.nan) for r in sampler.rows], label=name)
    axes[0].set_ylabel("resident memory (MB)")
    axes[1].set_ylabel("CPU (% of one core)")
    axes[1].set_xlabel("minutes")
    axes[0].legend()
    fig.suptitle("vfish bench soak")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish bench soak", description="The loop on the sim camera for a long run: memory and CPU per node over time.")
    parser.add_argument("--minutes", type=positive(float), default=30.0, help="how long to run (default 30)")
    parser.add_argument("--warmup", type=positive(float, zero=True), default=1.0, help="minutes of warm-up before memory growth is measured (default 1)")
    parser.add_argument("--every", type=positive(float), default=5.0, help="seconds between samples (default 5)")
    parser.add_argument("--fps", type=positive(float), default=200.0, help="camera rate (default 200)")
    parser.add_argument("--size", type=frame_size, default=(1280, 1024), help="camera frame size WxH (default 1280x1024)")
    parser.add_argument("--config", help="rig config TOML")
    parser.add_argument("--session", help="session folder (default: a temporary one)")
    parser.add_argument("-o", "--output", help="write the JSON report here")
    parser.add_argument("--plot", help="write a PNG of memory and CPU over time")
    args = parser.parse_args(argv)
    overrides = {"capture": {"source": "sim", "fps": args.fps, "width": args.size[0], "height": args.size[1]}}
    config = load_sim_config(args.config, overrides, (960, 540))
    check_nodes(config, source=args.config)  # before a session folder is made or a node started
    session = Path(args.session) if args.session else Path(tempfile.mkdtemp(prefix="vfish-soak-"))
    sampler = Sampler(args.every)
    launcher = launch(config, session, args.minutes * 60.0, live=False, on_tick=sampler)
    report = BenchReport("soak", {"minutes": args.minutes, "warmup_minutes": args.warmup, "fps": args.fps,
                                  "size": f"{args.size[0]}x{args.size[1]}", "every_s": args.every, "session": str(session)})
    warm = [r for r in sampler.rows if r["t_s"] >= args.warmup * 60.0]
    for name in launcher.nodes:
        cpu = [r[f"{name}_cpu_percent"] for r in sampler.rows if f"{name}_cpu_percent" in r]
        rss = [r[f"{name}_rss_mb"] for r in warm if f"{name}_rss_mb" in r]
        report.add_figure(f"{name}_cpu", cpu, unit="%")
        report.add_figure(f"{name}_rss", rss, unit="MB")
        if rss:
            report.counts[f"{name}_rss_growth_mb"] = round(rss[-1] - rss[0], 2)
        report.counts[f"{name}_restarts"] = launcher.procs[name].restarts
    stages = launcher.summary["stages"]
    published = stages.get("capture", {}).get("counts", {}).get("published", 0)
    processed = stages.get("tracker", {}).get("counts", {}).get("processed", 0)
    if published:
        report.ratios["tracker_processed/capture_published"] = processed / published
    report.counts["camera_fps_achieved"] = launcher.summary.get("camera_fps_achieved")
    report.emit(args.output)
    if args.plot:
        plot_soak(sampler, launcher.nodes, args.plot)
        print(f"wrote {args.plot}")
    return launcher.status
