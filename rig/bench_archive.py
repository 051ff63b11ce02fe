"""``vfish bench archive``: how much faster ``vfish track`` goes over an archive with more jobs.

The bench records ``--recordings`` short sim recordings (``[record] mode = "roi"``, FFV1, the realistic
sim at ``--size`` and ``--fps``, a different seed each, as ``sessions/sNN/recording``), runs one short
``vfish track`` first so numba's on-disk cache is warm for every run after, then times ``vfish track
sessions -o DIR -j N`` for each N of ``-j`` (each as its own process, the way a user runs it, progress bar
included), alternating the N ``--repeat`` times so the load of a shared machine falls on all of them
alike. With ``--cluster`` it also starts a 2-worker ``dask.distributed`` LocalCluster and times the same
command with ``--cluster ADDRESS``. Every run's CSVs must equal the first run's byte for byte.

Report (ARCHITECTURE.md, Benchmarks): figures ``j1``, ``j2``, … and ``cluster`` in frames/s (one sample
per repeat, whole command: start-up, reading, tracking and writing); ratios ``jN/j1`` (p50 over p50);
counts ``frames`` (per run), ``recordings``, ``csv_identical`` (every run's CSVs equal the first's;
``csv_differ`` lists the runs and files that do not: the code the runs import must not change meanwhile),
``cpu_s_jN`` (CPU seconds of the whole command, all its processes, median over repeats: a ``-j 2`` that
takes more CPU than ``-j 1`` pays for its parallelism) and ``load_1min`` at the start and the end.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rig.cli import examples, frame_size, positive


def jobs_list(text: str) -> list[int]:
    """``-j 1,2`` → [1, 2] (argparse type)."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected job counts like 1,2, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected job counts >= 1 like 1,2, got {text!r}")
    return list(dict.fromkeys(values))


def make_recordings(folder, n: int, width: int, height: int, fps: float, seconds: float, seed: int = 1) -> list[Path]:
    """``n`` roi recordings of the sim fish, ``seconds`` long each, as ``folder/sNN/recording``."""
    from capture.recorder import Plan, Recorder
    from capture.source import CapturedFrame
    from rig.config import RecordConfig
    from sim.camera import SimCamera

    frames = max(1, round(seconds * fps))
    cfg = RecordConfig(enabled=True, mode="roi", codec="ffv1", min_free_mb=0)
    out = []
    for k in range(n):
        folder_k = Path(folder) / f"s{k:02d}" / "recording"
        camera = SimCamera(width=width, height=height, fps=fps, seed=seed + k)
        # the queue holds the whole recording: frames are made faster than real time, none may drop
        plan = Plan.fixed("ffv1", "roi", camera.shape, crop_px=cfg.roi_px, queue_frames=frames + 1)
        rec = Recorder(folder_k, cfg, fps, camera.shape, np.uint8, plan=plan, epoch=1)
        t0 = 10**12
        for i in range(frames):
            t = t0 + round(i * 1e9 / fps)
            if not rec.submit(CapturedFrame(camera.render(i), i, t, t + 1000, -1)):
                raise RuntimeError(f"{folder_k}: the recorder dropped frame {i}")
        stats = rec.close(timeout_s=600)
        if stats["error"]:
            raise RuntimeError(f"{folder_k}: {stats['error']}")
        out.append(folder_k)
    return out


def track_command(inputs, output, jobs=None, cluster=None, progress=True, max_frames=None) -> list[str]:
    cmd = [sys.executable, "-m", "rig.cli", "track", *map(str, inputs), "-o", str(output)]
    cmd += ["--cluster", cluster] if cluster else ["-j", str(jobs)]
    if not progress:
        cmd.append("--no-progress")
    if max_frames:
        cmd += ["--max-frames", str(max_frames)]
    return cmd


def run_track(cmd) -> dict:
    """Run one ``vfish track``; its wall time and the CPU time of it and all its processes."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
        raise RuntimeError(f"{' '.join(cmd[2:5])} ...: {tail}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


def csvs(folder) -> dict:
    return {p.name: p.read_bytes() for p in sorted(Path(folder).glob("*.csv"))}


def differing(got: dict, reference: dict) -> list[str]:
    """The CSV names whose bytes differ between two runs, or that only one of them wrote."""
    return sorted(set(got) ^ set(reference) | {k for k in got.keys() & reference.keys() if got[k] != reference[k]})


def count_frames(folder) -> int:
    return sum(max(0, data.count(b"\n") - 1) for data in csvs(folder).values())


def _start_cluster():
    from distributed import LocalCluster

    return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)


def bench(recordings=8, jobs=(1, 2), width=1280, height=1024, fps=200.0, seconds=5.0, repeat=1, cluster=False,
          progress=True, directory=None, seed=1):
    """Run the bench; returns a :class:`rig.benchreport.BenchReport`."""
    from rig.benchreport import BenchReport

    report = BenchReport("archive", {"recordings": recordings, "jobs": list(jobs), "size": f"{width}x{height}",
                                     "fps": fps, "seconds": seconds, "mode": "roi", "repeat": repeat,
                                     "cluster": "LocalCluster 2 workers" if cluster else None,
                                     "progress_bar": progress, "cores": os.cpu_count(),
                                     "load_1min": os.getloadavg()[0]})
    tmp = tempfile.TemporaryDirectory(prefix="vfish-bench-archive-") if directory is None else None
    root = Path(tmp.name if tmp else directory)
    root.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        inputs = make_recordings(root / "sessions", recordings, width, height, fps, seconds, seed)
        report.counts["recording_s"] = round(time.perf_counter() - t0, 1)
        run_track(track_command(inputs[:1], root / "warm", 1, progress=False, max_frames=20))  # numba's cache
        sessions = [root / "sessions"]
        runs = {f"j{n}": [] for n in jobs}
        reference = frames = None
        differ = []  # "RUN: FILE, ..." of each run whose CSVs are not the first run's

        def timed(name, **kw):
            nonlocal reference, frames
            out = root / "poses" / name
            shutil.rmtree(out, ignore_errors=True)
            r = run_track(track_command(sessions, out, progress=progress, **kw))
            got = csvs(out)
            if reference is None:
                reference, frames = got, count_frames(out)
            bad = differing(got, reference)
            if bad:
                differ.append(f"{name}: {', '.join(bad)}")
            runs.setdefault(name.split("-")[0], []).append(r)

        for k in range(repeat):
            for n in (jobs if k % 2 == 0 else list(reversed(jobs))):
                timed(f"j{n}-{k}", jobs=n)
        if cluster:
            with _start_cluster() as c:
                for k in range(repeat):
                    timed(f"cluster-{k}", cluster=c.scheduler_address)
        for name, rs in runs.items():
            report.add_figure(name, [frames / r["wall_s"] for r in rs], "frames/s")
            if name != "cluster":  # the cluster's workers are not the command's processes
                report.counts[f"cpu_s_{name}"] = round(statistics.median(r["cpu_s"] for r in rs), 2)
            report.counts[f"wall_s_{name}"] = round(statistics.median(r["wall_s"] for r in rs), 2)
        for name in runs:
            if name != f"j{jobs[0]}":
                report.add_ratio(name, f"j{jobs[0]}")
        report.counts.update({"frames": frames, "recordings": recordings, "csv_identical": not differ,
                              "csv_differ": differ, "load_1min_end": os.getloadavg()[0]})
    finally:
        if tmp is not None:
            tmp.cleanup()
    return report


def main(argv=None) -> int:
    """``vfish bench archive``; see the module docstring."""
    p = argparse.ArgumentParser(
        prog="vfish bench archive",
        description="Track an archive of sim recordings with -j 1, -j 2, ... (and a 2-worker Dask LocalCluster) and "
                    "compare the frames per second, measured in the same run.")
    p.add_argument("--recordings", type=positive(int), default=8, help="sim recordings to make and track (default 8)")
    p.add_argument("-j", "--jobs", type=jobs_list, default=[1, 2], help="job counts to time, the first the baseline (default 1,2)")
    p.add_argument("--size", type=frame_size, default=(1280, 1024), help="frame size WxH (default 1280x1024)")
    p.add_argument("--fps", type=positive(float), default=200.0, help="the recordings' camera rate (default 200)")
    p.add_argument("--seconds", type=positive(float), default=5.0, help="length of each recording (default 5)")
    p.add_argument("--repeat", type=positive(int), default=1, help="time each job count this many times, alternating (default 1)")
    p.add_argument("--cluster", action="store_true", help="also time --cluster on a 2-worker LocalCluster (needs vfish[cluster])")
    p.add_argument("--no-progress", action="store_true", help="run vfish track without its progress bar")
    p.add_argument("--dir", default=None, help="where to write the recordings and CSVs (default a temporary folder, removed after)")
    p.add_argument("-o", "--output", default=None, help="write the JSON report here")
    examples(p, "vfish bench archive --recordings 8 -j 1,2 --cluster -o archive.json   the issue's figure",
             "vfish bench archive --recordings 2 --seconds 0.5 --size 640x512          a quick check")
    a = p.parse_args(argv)
    if a.cluster:
        try:
            import distributed  # noqa: F401
        except ImportError:
            p.error("--cluster needs dask.distributed: pip install 'vfish[cluster]'")
    w, h = a.size
    report = bench(a.recordings, a.jobs, w, h, a.fps, a.seconds, a.repeat, a.cluster, not a.no_progress, a.dir)
    report.emit(a.output)
    return 0 if report.counts.get("csv_identical") else 1
