"""``vfish bench soak``: the rig for a long time, memory and CPU per node, and at the end whether anything
was lost.

Two rigs:

- plain (default): ``vfish sim``, the loop on the sim camera (``--record``: the camera recorded too);
- ``--trial PROTOCOL``: the whole rig as a lab runs it, ``vfish trial --sim``: row ``--row`` of the
  protocol's schedule with its phases scaled to the run's length, a headless display per protocol
  display, the camera recorded (``[record] mode``, roi by default) and the trials node scoring it;

with ``--console`` the console node too, its page kept open in headless chromium for the whole run, a
screenshot of it every ``--shot-every`` seconds into ``--shots DIR`` (:class:`console.bench.PageShots`).

Samples every node's resident memory and CPU use every ``--every`` seconds. At the end the exact checks
of :mod:`rig.soak_checks`, one line each (PASS or FAIL): every published frame has a row in
``poses.csv``; every stimulus and ``shown`` a CSV row; with a recording, every published frame in its
timestamp CSVs and the recording read back (every ``--verify-every``-th frame compared bit for bit with
the sim camera's rendering); with a trial, its counts
adding up; memory flat after ``--warmup`` minutes (at most ``--max-growth`` MB/hour per node). Exit
status 1 when a check fails. ``--plot`` draws memory and CPU over time.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from rig import soak_checks
from rig.benchreport import BenchReport
from rig.cli import examples, frame_size, positive
from rig.errors import CommandError
from rig.launch_cli import load_sim_config
from rig.launcher import Launcher, run_launcher
from rig.nodes import check_nodes
from rig.procstat import cpu_seconds, rss_mb
from rig.session import claim_session_dir

#: the screenshots' page is asked for its last shot this long before the run's end (s)
LAST_SHOT_S = 15.0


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


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vfish bench soak", description="The rig for a long run: memory and CPU per node over "
                                "time, and at the end whether every frame, pose, stimulus and trial count is there.")
    p.add_argument("--minutes", type=positive(float), default=30.0, help="how long to run (default 30); a --trial's phases are scaled to it")
    p.add_argument("--warmup", type=positive(float, zero=True), default=1.0, help="minutes of warm-up before memory growth is measured (default 1)")
    p.add_argument("--every", type=positive(float), default=5.0, help="seconds between samples (default 5)")
    p.add_argument("--fps", type=positive(float), help="camera rate (default 200; with --trial 30, as vfish trial --sim)")
    p.add_argument("--size", type=frame_size, help="camera frame size WxH (default 1280x1024; with --trial 640x512, as vfish trial --sim)")
    p.add_argument("--config", help="rig config TOML")
    p.add_argument("--session", help="session folder, new or empty (default: a temporary one, kept)")
    p.add_argument("--trial", metavar="PROTOCOL", help="run a trial of this protocol as vfish trial --sim does (the camera recorded)")
    p.add_argument("--row", type=positive(int), default=1, help="--trial: row K of the protocol's schedule (default 1)")
    p.add_argument("--record", action="store_true", help="record the camera ([record] mode: roi by default) and check the recording "
                   "(a --trial always records)")
    p.add_argument("--verify-every", type=positive(int), default=10, help="compare every N-th frame read back from the recording "
                   "with the sim camera's rendering, bit for bit (default 10; every frame is read back and counted)")
    p.add_argument("--console", action="store_true", help="the console too, its page open in headless chromium all the run")
    p.add_argument("--shots", metavar="DIR", help="--console: save a screenshot of the page here every --shot-every seconds")
    p.add_argument("--shot-every", type=positive(float), default=300.0, help="seconds between screenshots (default 300)")
    p.add_argument("--max-growth", type=positive(float), default=soak_checks.MAX_GROWTH_MB_PER_HOUR,
                   help=f"MB/hour a node's memory may grow after warm-up (default {soak_checks.MAX_GROWTH_MB_PER_HOUR:g})")
    p.add_argument("-o", "--output", help="write the JSON report here")
    p.add_argument("--plot", help="write a PNG of memory and CPU over time")
    return examples(p, "vfish bench soak --minutes 30 --plot soak.png    the sim loop, memory and CPU per node",
                    "vfish bench soak --trial examples/binary_choice.toml --console --record --minutes 30 --warmup 5 "
                    "--shots /tmp/soak-shots -o soak.json    the whole rig as a lab runs it")


def sim_setup(args):
    """The plain rig: the config, the seconds to run, no rig lock (the launcher takes it), no trial, and
    when the run ends (s after the camera's start)."""
    w, h = args.size or (1280, 1024)
    overrides = {"capture": {"source": "sim", "fps": args.fps or 200.0, "width": w, "height": h}}
    if args.record:
        overrides["record"] = {"enabled": True}
    config = load_sim_config(args.config, overrides, (960, 540))
    if args.console:
        from console.bench import bench_config

        config = bench_config(config)
    check_nodes(config, source=args.config)  # before a node is started
    return config, args.minutes * 60.0, None, {}, args.minutes * 60.0


def trial_setup(args):
    """The trial's rig as ``vfish trial --sim`` makes it (:mod:`trials.cli`): the config, the seconds to
    run (the trial, its start and the backstop), the rig lock, the trial's params, and when the trials
    node ends the run (s after the camera's start)."""
    from rig import calibration as cal
    from rig.config import load_config
    from rig.riglock import claim_rig
    from trials.cli import BACKSTOP_S, prefer_walls, trial_config
    from trials.protocol import load_protocol, timeline

    protocol = load_protocol(args.trial)
    start_s = load_config(args.config).trials.start_after_s
    seconds = max(1.0, args.minutes * 60.0 - start_s)
    phases = timeline(protocol, args.row, seconds)
    how = argparse.Namespace(config=args.config, trial=args.row, seconds=seconds, sim=True, fps=args.fps or 30.0,
                             size=args.size or (640, 512), display_size=(480, 270), refresh_hz=30.0)
    config = trial_config(how, protocol)
    if args.console:
        from console.bench import bench_config

        config = bench_config(config)
    calibration = cal.for_config(config)
    for d in protocol.displays:
        calibration.display(d)
    if config.sim.prefers:
        config = config.replace("sim", prefer_walls=prefer_walls(protocol, phases, calibration, config.sim.prefers, start_s))
    check_nodes(config.replace("trials", protocol=str(Path(args.trial).resolve())), source=args.config)
    rig_lock = claim_rig(config)
    params = {"protocol": str(args.trial), "row": args.row, "trial_seconds": round(seconds, 3), "displays": list(protocol.displays),
              "phases": [{"name": p.name, "seconds": round(p.seconds, 3), "show": p.show} for p in phases]}
    return config, start_s + phases[-1].t1 + BACKSTOP_S, rig_lock, params, start_s + phases[-1].t1


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.shots and not args.console:
        raise CommandError("--shots: the screenshots are of the console's page: add --console")
    config, seconds, rig_lock, trial_params, end_s = (trial_setup if args.trial else sim_setup)(args)
    try:  # after the config's checks: a refused config leaves no folder
        session = Path(claim_session_dir(args.session)) if args.session else Path(tempfile.mkdtemp(prefix="vfish-soak-"))
        if args.trial:  # the session's own copy, as vfish trial keeps
            shutil.copyfile(args.trial, session / "protocol.toml")
            config = config.replace("trials", protocol=str(session / "protocol.toml"), out_dir=str(session))
    except BaseException:
        if rig_lock is not None:
            os.close(rig_lock)
        raise
    recorded = config.record.enabled
    sampler = Sampler(args.every)
    page = None
    if args.console:
        from console.bench import PageShots

        page = PageShots(config, args.shots, args.shot_every)
        page.start()
    def on_tick(launcher) -> None:
        sampler(launcher)
        if page is not None:
            page.on_tick(launcher)
            if launcher.camera_started is not None and time.monotonic() - launcher.camera_started >= end_s - LAST_SHOT_S:
                page.last_shot()

    error = None
    launcher = Launcher(config, session, seconds=seconds, live=False, rig_lock=rig_lock)
    try:
        run_launcher(launcher, on_tick)
    except CommandError as exc:  # a node that failed, or had to be killed while stopping: the checks say what is whole
        if launcher.camera_started is None:
            raise
        error = exc
    finally:
        if page is not None:
            page.stop()
    write_samples(sampler.rows, launcher.nodes, session / "soak_samples.csv")
    report = report_of(args, config, session, sampler, launcher, trial_params, recorded, page, error, end_s)
    report.emit(args.output)
    for line in report.counts["checks"]:
        print(line)
    if args.plot:
        plot_soak(sampler, launcher.nodes, args.plot)
        print(f"wrote {args.plot}")
    if error is not None:
        print(f"vfish bench soak: {error}")
    return 0 if report.counts["passed"] else 1


def write_samples(rows: list[dict], nodes, path: Path) -> None:
    """The memory and CPU samples as a CSV (``t_s``, then each node's MB and CPU percent)."""
    columns = ["t_s"] + [f"{n}_{k}" for n in nodes for k in ("rss_mb", "cpu_percent")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow(["" if r.get(c) is None else round(r[c], 3) for c in columns])


def report_of(args, config, session, sampler, launcher, trial_params, recorded, page, error, end_s) -> BenchReport:
    """The soak's report: figures of CPU and memory per node, and the checks' counts and lines."""
    report = BenchReport("soak", {"minutes": args.minutes, "warmup_minutes": args.warmup, "fps": config.capture.fps,
                                  "size": f"{config.capture.width}x{config.capture.height}", "every_s": args.every,
                                  "session": str(session), "samples": str(session / "soak_samples.csv"),
                                  "displays": list(config.rig.displays), "record": recorded,
                                  "record_mode": config.record.mode if recorded else None, "console": bool(args.console),
                                  **({"trial": trial_params} if trial_params else {})})
    warmup_s = args.warmup * 60.0
    warm = [r for r in sampler.rows if r["t_s"] >= warmup_s]
    for name in launcher.nodes:
        cpu = [r[f"{name}_cpu_percent"] for r in sampler.rows if f"{name}_cpu_percent" in r]
        rss = [r[f"{name}_rss_mb"] for r in warm if f"{name}_rss_mb" in r]
        report.add_figure(f"{name}_cpu", cpu, unit="%")
        report.add_figure(f"{name}_rss", rss, unit="MB")
        if rss:
            report.counts[f"{name}_rss_growth_mb"] = round(rss[-1] - rss[0], 2)
        report.counts[f"{name}_restarts"] = launcher.procs[name].restarts
    summary = launcher.summary
    if not summary:  # the run raised: its summary.json is whole
        summary = json.loads((session / "summary.json").read_text()) if (session / "summary.json").exists() else {}
    stages = summary.get("stages", {})
    published = stages.get("capture", {}).get("counts", {}).get("published", 0)
    processed = stages.get("tracker", {}).get("counts", {}).get("processed", 0)
    if published:
        report.ratios["tracker_processed/capture_published"] = processed / published
    report.counts["camera_fps_achieved"] = summary.get("camera_fps_achieved")
    # a trial's samples end with it: the trials node then writes its files and draws its picture
    checks = {"memory": soak_checks.memory(sampler.rows, launcher.nodes, warmup_s, end_s if trial_params else None, args.max_growth)}
    try:
        rows = soak_checks.published_frames(session)
    except Exception as exc:  # noqa: BLE001 - no poses.csv: the run failed early, and the check says so
        rows = None
        checks["frames"] = {"ok": False, "line": f"frames: FAIL: {exc}"}
    if rows is not None:
        checks["frames"] = soak_checks.frames(rows, stages.get("capture", {}))
        checks["streams"] = soak_checks.streams(session, stages, config.rig.displays)
        if recorded:
            checks["recording"] = soak_checks.recording(session, rows, sim_camera(session), args.verify_every)
        if trial_params:
            checks["trial"] = soak_checks.trial(session, rows)
    if page is not None:
        shots = page.summary()
        report.counts["console_page"] = shots
        ok = not shots.get("error") and bool(shots["shots"]) and shots["shots_live"] == len(shots["shots"])
        checks["console"] = {"ok": ok, "line": f"console: {'PASS' if ok else 'FAIL'}: page open all the run, {len(shots['shots'])} "
                                               f"screenshots ({shots['shots_live']} with the page live), {shots['images']} images drawn"
                                               + (f"; {shots['error']}" if shots.get("error") else "")
                                               + (f"; in {args.shots}" if args.shots else "")}
    for name, c in checks.items():
        report.counts[f"check_{name}"] = {k: v for k, v in c.items() if k != "line"}
    report.counts["checks"] = [c["line"] for c in checks.values()]
    report.counts["passed"] = all(c["ok"] for c in checks.values()) and error is None and not getattr(launcher, "status", 1)
    if error is not None:
        report.counts["error"] = str(error)
    return report


def sim_camera(session: Path):
    """The run's sim camera, made from its session's config, to compare the recording with."""
    from rig.config import load_config
    from sim.camera import SimCamera

    config = load_config(session / "config.toml")
    cap = config.capture
    return SimCamera(width=cap.width, height=cap.height, fps=cap.fps, seed=cap.seed, fish=config.fish, sim=config.sim)
