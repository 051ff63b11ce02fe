"""``vfish bench record``: does the recorder keep every frame at this size and rate, and at what disk cost.

Two ways to run it:

- alone (default): the sim camera renders every frame at its exposure instant (paced in real time at
  ``--fps``) and hands it to a :class:`~capture.recorder.Recorder`, as the capture node does;
- ``--with-loop``: the whole sim loop (``vfish sim --record``: capture, tracker, animator, display) runs
  for the time asked, recording, and the bench reads its session folder afterwards.

Report (ARCHITECTURE.md, Benchmarks): figure ``encode`` (ms per frame in the writer; with the loop, as the
capture node measured it at its start); counts ``frames_in`` (frames the camera handed over; with the
loop, every frame capture published: the session's ``poses.csv`` has a row for each), ``frames_lost``
(of those, not in the recording, by epoch and frame), ``frames_verified`` (``--verify``: read back and found
bit-exact: whole frames entire, crops over the crop, against the sim camera's own rendering of that
frame index, with the CSV's row), ``gb_per_hour``, ``disk_figure`` (raw: the disk rate the start went by
and where it came from, the start's write test or one remembered from a recording the disk held back;
printed too); params ``mode``, ``size``, ``fps``, ``minutes``. A recording that cannot keep up, or whose
planned length (the run's) will not fit on the disk, is refused at its start: the report's
``counts.refused`` holds that line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from capture.recorder.disk import disk_figure_note
from rig.cli import frame_size, positive


def _camera(width, height, fps, seed=1, fish=None, sim=None):
    from sim.camera import SimCamera

    kw = {k: v for k, v in (("fish", fish), ("sim", sim)) if v is not None}
    return SimCamera(width=width, height=height, fps=fps, seed=seed, **kw)


def verify(folder, camera) -> dict:
    """Read a recording back and compare every frame with the camera's rendering of its index.

    Returns
    -------
    dict
        ``frames_read``, ``frames_verified``, ``mismatches`` (the first few camera frame indices),
        ``csv_rows``, ``indices`` (the camera frame indices read, in order).
    """
    from rig.recording import read_csv
    from rig.video import VideoReader

    reader = VideoReader(folder)
    rows = sum(len(read_csv(Path(f).with_suffix(".csv"))) for f in reader.files)
    ok, bad, indices = 0, [], []
    for f in reader:
        if f.pixels is None or f.stamp is None:
            bad.append(f.index)
            continue
        i = f.stamp[1]
        indices.append(i)
        want = camera.render(i)
        if f.roi is None:
            good = np.array_equal(f.pixels, want)
        else:
            x, y, w, h = f.roi
            good = np.array_equal(f.pixels[y:y + h, x:x + w], want[y:y + h, x:x + w])
        if good:
            ok += 1
        elif len(bad) < 20:
            bad.append(i)
    return {"frames_read": len(indices), "frames_verified": ok, "mismatches": bad, "csv_rows": rows, "indices": indices}


def _folder_bytes(folder) -> int:
    return sum(p.stat().st_size for p in Path(folder).iterdir() if p.is_file())


def run_alone(width, height, fps, seconds, mode, codec, allow_drops, directory, do_verify):
    """Sim frames paced at ``fps`` into a Recorder; returns (report params/counts/figures as a dict)."""
    from capture.recorder import Recorder, RecorderError
    from capture.source import CapturedFrame
    from rig.config import RecordConfig

    camera = _camera(width, height, fps)
    first = camera.render(0)
    cfg = RecordConfig(enabled=True, dir=str(directory), mode=mode, codec=codec, allow_drops=allow_drops,
                       min_free_mb=100, rotate_mb=10_000_000, rotate_s=86400.0)
    try:
        rec = Recorder(directory, cfg, fps, first.shape, first.dtype, sample=first, planned_s=seconds)
    except RecorderError as exc:
        return {"refused": str(exc)}
    n = max(1, round(seconds * fps))
    period = 1e9 / fps
    late = 0
    t0 = time.monotonic_ns()
    for i in range(n):
        due = t0 + int(i * period)
        wait = due - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait / 1e9)
        else:
            late += wait < -period
        px = first if i == 0 else camera.render(i)
        rec.submit(CapturedFrame(px, i, due, time.monotonic_ns(), -1))
    stats = rec.close(timeout_s=60)
    wall = (time.monotonic_ns() - t0) / 1e9
    out = {"frames_in": n, "stats": stats, "write_ms": rec.write_ms, "plan": rec.plan, "wall_s": wall,
           "producer_late_frames": late}
    if do_verify:
        out["verify"] = verify(directory, camera)
    return out


def run_with_loop(width, height, fps, seconds, mode, codec, allow_drops, directory, do_verify):
    """``vfish sim --record`` for ``seconds``; what its capture published against what it recorded."""
    directory = Path(directory)
    session = directory / "session"
    cfg = directory / "bench.toml"
    cfg.write_text(f'[record]\nmode = "{mode}"\ncodec = "{codec}"\nallow_drops = {str(allow_drops).lower()}\n')
    cmd = [sys.executable, "-m", "rig.cli", "sim", "--config", str(cfg), "--record", str(session), "--seconds", str(seconds),
           "--size", f"{width}x{height}", "--fps", f"{fps:g}", "--quiet"]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    recording = session / "recording"
    capture = {}
    stats_file = session / "stats.jsonl"
    if stats_file.exists():
        for line in stats_file.read_text().splitlines():
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("topic") == "stats.capture":
                capture = msg
    figures = capture.get("figures", {})
    from rig.recording import read_csv, segments

    if figures.get("record_error") and not any(recording.glob("*.csv")):
        return {"refused": figures["record_error"]}
    if proc.returncode != 0 and not segments(recording):  # the folder may be there, empty
        return {"refused": refusal_line(proc.stderr, proc.stdout) or f"vfish sim exited {proc.returncode}"}

    rows = np.concatenate([read_csv(s.with_suffix(".csv")) for s in segments(recording)] or [np.zeros((0, 7), np.int64)])
    recorded = {(int(e), int(f)) for e, f in rows[:, :2]}
    published = _published(session)  # every frame capture published: poses.csv has a row for each
    if published is None:
        counts = capture.get("counts", {})
        published_n, lost = int(counts.get("published", counts.get("processed", len(rows)))), None
    else:
        published_n, lost = len(published), len(published - recorded)
    out = {"frames_in": published_n, "frames_lost": lost, "csv_rows": len(rows), "sim_status": proc.returncode, "capture_figures": figures,
           "bytes": _folder_bytes(recording) if recording.exists() else 0, "stderr_tail": proc.stderr.strip().splitlines()[-3:]}
    if do_verify and recording.exists():
        from rig.config import load_config

        conf = load_config(session / "config.toml") if (session / "config.toml").exists() else load_config(None)
        camera = _camera(width, height, fps, conf.capture.seed, conf.fish, conf.sim)
        out["verify"] = verify(recording, camera)
    return out


def refusal_line(*outputs: str) -> str:
    """Why a ``vfish sim --record`` recorded nothing, from its output: what the capture node said in its
    last error line (a recorder refused at its start: ``recorder: recording 1280x1024 at 200 fps cannot
    keep up on this machine: ...``), else the last line of the first output that has one; "" for none."""
    for text in outputs:
        for line in reversed(text.splitlines()):
            _, found, said = line.partition("capture: error: ")
            if found and said.strip():
                return said.strip()
    for text in outputs:
        if text.strip():
            return text.strip().splitlines()[-1]
    return ""


def _published(session: Path):
    """(epoch, frame) of every frame the session's capture published (its poses.csv), None without one."""
    from rig.poses import read_poses

    try:
        table = read_poses(session / "poses.csv")
    except Exception:  # noqa: BLE001 - no poses.csv (the run failed early): the stats' count stands in
        return None
    epochs = table.epoch if getattr(table, "epoch", None) is not None else np.zeros(len(table.frame), np.int64)
    return {(int(e), int(f)) for e, f in zip(epochs, table.frame)}


def bench(width=1280, height=1024, fps=200.0, seconds=10.0, mode="roi", codec="auto", allow_drops=False,
          with_loop=False, directory=None, do_verify=False):
    """Run the bench; returns a :class:`rig.benchreport.BenchReport`."""
    from rig.benchreport import BenchReport

    report = BenchReport("record", {"mode": mode, "size": f"{width}x{height}", "fps": fps, "minutes": seconds / 60.0,
                                    "codec": codec, "allow_drops": allow_drops, "with_loop": with_loop,
                                    "load_1min": os.getloadavg()[0]})
    tmp = None
    if directory is None:
        tmp = tempfile.TemporaryDirectory(prefix="vfish-bench-record-", dir=os.environ.get("VFISH_BENCH_DIR"))
        directory = tmp.name
    Path(directory).mkdir(parents=True, exist_ok=True)
    try:
        run = (run_with_loop if with_loop else run_alone)(width, height, fps, seconds, mode, codec, allow_drops,
                                                          directory, do_verify)
    finally:
        if tmp is not None:
            pass
    if "refused" in run:
        report.counts.update({"refused": run["refused"], "frames_in": 0, "frames_lost": 0, "frames_verified": 0,
                              "gb_per_hour": None})
    elif with_loop:
        v = run.get("verify", {})
        recorded = v.get("frames_read", run["csv_rows"])
        plan = run["capture_figures"].get("record_plan", {})
        key = "encode_ms_crop" if mode == "roi" and "encode_ms_crop" in plan else "encode_ms_whole"
        if key in plan:
            report.add_figure("encode", [plan[key]], "ms")
        lost = run["frames_lost"] if run["frames_lost"] is not None else max(0, run["frames_in"] - recorded)
        report.counts.update({
            "frames_in": run["frames_in"], "frames_lost": lost,
            "frames_verified": v.get("frames_verified"), "csv_rows": run["csv_rows"],
            "gb_per_hour": run["bytes"] / max(1, recorded) * fps * 3600 / 1e9,
            "codec": plan.get("codec"), "mode": plan.get("mode"), "camera_dropped": run["capture_figures"].get("camera_dropped"),
            "record_error": run["capture_figures"].get("record_error"), "mismatches": v.get("mismatches"),
            "sim_status": run["sim_status"], "disk_figure": disk_figure_note(plan) or None,
        })
        if run["sim_status"]:
            report.counts["sim_error"] = (run["stderr_tail"] or [""])[-1]
    else:
        st, v = run["stats"], run.get("verify", {})
        report.add_figure("encode", run["write_ms"], "ms")
        recorded = v.get("frames_read", st["written"])
        report.counts.update({
            "frames_in": run["frames_in"], "frames_lost": run["frames_in"] - recorded,
            "frames_verified": v.get("frames_verified"), "csv_rows": v.get("csv_rows"),
            "gb_per_hour": st["gb_per_hour"], "estimate_gb_per_hour": st["estimate_gb_per_hour"],
            "codec": st["codec"], "mode": st["mode"], "keyframes": st["keyframes"], "crops": st["crops"],
            "sustained_fps_measured_at_start": round(st["sustained_fps"], 1), "queue_frames": st["queue_frames"],
            "dropped_frames": st["dropped_frames"][:20], "error": st["error"], "mismatches": v.get("mismatches"),
            "cpu_percent_of_one_core": 100.0 * st["process_cpu_s"] / run["wall_s"],
            "producer_late_frames": run["producer_late_frames"],
            "disk_figure": disk_figure_note(run["plan"].measured) or None, "warning": st["warning"] or None,
        })
        report.params["plan"] = run["plan"].measured
    if tmp is not None:
        tmp.cleanup()
    return report


def bench_main(argv=None) -> int:
    """``vfish bench record``; see the module docstring."""
    p = argparse.ArgumentParser(
        prog="vfish bench record",
        description="Record sim frames at a size and rate and say whether every frame was kept, at what disk cost. "
                    "Example: vfish bench record --mode roi --size 1280x1024 --fps 200 --minutes 10 --verify --with-loop")
    p.add_argument("--mode", choices=["roi", "full"], default="roi", help="[record] mode (default roi)")
    p.add_argument("--codec", choices=["auto", "ffv1", "raw"], default="auto", help="[record] codec (default auto)")
    p.add_argument("--size", type=frame_size, default=(1280, 1024), help="frame size WxH (default 1280x1024)")
    p.add_argument("--fps", type=positive(float), default=200.0, help="camera rate (default 200)")
    p.add_argument("--minutes", type=positive(float), default=None, help="length of the run (default 0.5)")
    p.add_argument("--seconds", type=positive(float), default=None, help="length of the run in seconds (instead of --minutes)")
    p.add_argument("--allow-drops", action="store_true", help="[record] allow_drops = true: record what it can")
    p.add_argument("--with-loop", action="store_true", help="run the whole sim loop (vfish sim --record) instead of the recorder alone")
    p.add_argument("--verify", action="store_true", help="read every frame back and compare it bit for bit")
    p.add_argument("--dir", default=None, help="where to write (default a temporary folder, removed after)")
    p.add_argument("-o", "--output", default=None, help="write the JSON report here")
    a = p.parse_args(argv)
    seconds = a.seconds if a.seconds else 60.0 * (a.minutes if a.minutes else 0.5)
    w, h = a.size
    report = bench(w, h, a.fps, seconds, a.mode, a.codec, a.allow_drops, a.with_loop, a.dir, a.verify)
    print(report.table())
    if report.counts.get("disk_figure"):
        print(report.counts["disk_figure"])
    if "refused" in report.counts:
        print(f"refused at start: {report.counts['refused']}")
    if a.output:
        report.write(a.output)
    return 0
