"""``vfish bench track [-o report.json] [--clip CLIP] [--frames N] [--config F]``: time per frame of the tracker.

The frames come from a video, decoded beforehand so decoding is excluded: ``--clip``, or a clip of one
fish at 1280x1024 that ``vfish synth`` writes for the run (the sim's default preset; the synth runs
as a separate command, since the tracker never imports the sim and so cannot see the truth). The
tracker runs single-threaded (``cv2.setNumThreads(1)``) on every frame and does all it does in the node:
background upkeep, region of interest, full-frame fallbacks. On the same frames, interleaved so both
see the same machine load, runs the floor pipeline: ``cv2.absdiff`` against a fixed background (the
median of the frames the tracker learns its background from, :func:`floor_background`),
``cv2.threshold`` and ``cv2.findContours(RETR_EXTERNAL, CHAIN_APPROX_NONE)`` on the full frame. The
tracker thus runs right after a full frame went through the caches, as it does in the node after
receiving one. A second pass in alternating blocks of 50 frames gives both on warm caches
(``tracker_warm_p50_ms``, ``floor_warm_p50_ms`` and their ratio).

A last pass, the node's (``--wire-fps``, default 200; 0 leaves it out), sends the frames on the rig's
``frame`` topic from a second process at the camera's rate and times both pipelines on the frames as
the tracker node receives them (``copy=False``, a view of the received message), in alternating blocks
of 50 (in the floor's blocks the tracker also runs, untimed, so that it goes on tracking):
``tracker_wire_p50_ms``, ``floor_wire_p50_ms``, their ratio ``tracker_wire/floor_wire``, and the
frames received and skipped. Between frames each process waits for the next, as the nodes do.

The tracker runs with every default, or with the ``[tracker]`` and ``[fish]`` sections of ``--config``
(the keys that differ from the defaults are in ``params``, ``tracker_settings``); the floor is the same
either way. MOG2 is refused, as the tracker node refuses it.

Both passes are repeated ``--rounds`` times (default 3). Figures (ms per frame, all rounds pooled):
``tracker``, ``floor`` and one per step (:data:`tracker.pipeline.STEPS`); counts: frames timed, found,
full-frame fallbacks and their share, the p99 ratio, the warm medians, and both ratios round by round
(``tracker/floor_by_round``, ``tracker_warm/floor_warm_by_round``: their spread is the machine's noise);
ratios: ``tracker/floor`` (p50) and ``tracker_warm/floor_warm``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from rig.benchreport import BenchReport
from rig.cli import frame_size, positive
from rig.config import FishConfig, load_config
from rig.errors import CommandError
from rig.nodes import check_nodes
from tracker import video
from tracker.config import TrackerConfig
from tracker.pipeline import STEPS, Tracker, to_uint8


def synth_clip(path, n, width, height, seed=1, fish_length_px=200.0):
    """Write a clip of ``n`` frames with ``vfish synth`` (the sim's default preset), as a separate command:
    the tracker does not import the sim, so it cannot see the truth."""
    truth = Path(path).with_suffix(".truth.csv")
    cmd = [sys.executable, "-m", "rig.cli", "synth", "-o", str(path), "--truth", str(truth), "--size", f"{width}x{height}",
           "--fps", "200", "--seconds", f"{n / 200.0:.6f}", "--seed", str(int(seed)), "--length", f"{float(fish_length_px):g}",
           "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise CommandError(f"vfish synth failed: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    return path


def clip_frames(path, n=None):
    """The first ``n`` frames (all without ``n``) of a video, decoded beforehand, grey uint8 or uint16."""
    frames = []
    with video.FrameReader(path) as reader:
        for item in reader:
            if n is not None and len(frames) >= n:
                break
            if item.pixels is not None:
                frames.append(item.pixels)
    if not frames:
        raise CommandError(f"{path}: no frame could be read")
    return frames


def floor_background(frames):
    """The floor's fixed background: the per-pixel median of frames sampled across the clip. An absdiff
    against the tracker's brightest-value model would start every pixel a few noise sigmas off and
    leave the floor's threshold among the noise, timing findContours on thousands of specks."""
    return np.median(np.stack(frames), axis=0).round().astype(np.uint8)


def floor_pipeline(background, frame, threshold):
    """The floor: absdiff against a fixed background, threshold, outer contours on the full frame."""
    diff = cv2.absdiff(background, frame)
    _, mask = cv2.threshold(diff, threshold, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return contours


def run(frames, config=None, fish=None, warmup=10, background_frames=30, rounds=1, wire_fps=0.0):
    """Time the tracker and the floor on pre-decoded frames.

    Parameters
    ----------
    frames : list of ndarray (h, w) uint8
    config : TrackerConfig, optional
    fish : FishConfig, optional
    warmup : int
        Frames tracked before timing starts (also counted in nothing).
    background_frames : int
        Frames sampled across the clip to learn the background (as ``vfish track`` does).
    rounds : int
        Passes over the frames, each interleaved, then in warm blocks (>= 1).
    wire_fps : float
        Rate of the node's pass (:func:`run_wire`, after the rounds); 0: none.

    Returns
    -------
    dict
        ``tracker`` and ``floor`` (lists of ms, all rounds), ``steps`` (step -> list of ms),
        ``tracker_warm`` and ``floor_warm`` (ms), ``found``, ``fallbacks`` (interleaved passes), and
        ``rounds``: per round the p50 of each (ms); with ``wire_fps``, ``wire``: :func:`run_wire`'s result.
    """
    if not frames:
        raise ValueError("frames must not be empty")
    if int(rounds) < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    tracker = Tracker(config or TrackerConfig(), fish or FishConfig(), frames[0].shape)
    pick = np.linspace(0, len(frames) - 1, min(background_frames, len(frames))).astype(int)
    tracker.learn_background([frames[i] for i in pick])
    background = floor_background([frames[i] for i in pick])
    for f in frames[: int(warmup)]:
        tracker.track(f)
    tracker.fallbacks = 0
    out = {"tracker": [], "floor": [], "steps": {s: [] for s in STEPS}, "found": 0, "fallbacks": 0,
           "tracker_warm": [], "floor_warm": [], "rounds": []}
    clock = time.perf_counter
    for _ in range(int(rounds)):
        interleaved = {"tracker": [], "floor": [], "tracker_warm": [], "floor_warm": []}
        for f in frames:
            t0 = clock()
            floor_pipeline(background, f, 25)
            t1 = clock()
            pose = tracker.track(f)
            t2 = clock()
            interleaved["floor"].append((t1 - t0) * 1e3)
            interleaved["tracker"].append((t2 - t1) * 1e3)
            for s in STEPS:
                out["steps"][s].append(tracker.last_timings[s] * 1e3)
            out["found"] += int(pose.found)
            out["fallbacks"] += int(tracker.last_fallback)
        # the same again in alternating blocks of 50 frames, each pipeline on warm caches: what the
        # tracker's own work costs when no full frame has just gone through the caches before it
        for b in range(0, len(frames), 50):
            block = frames[b : b + 50]
            for f in block:
                t0 = clock()
                floor_pipeline(background, f, 25)
                interleaved["floor_warm"].append((clock() - t0) * 1e3)
            for f in block:
                t0 = clock()
                tracker.track(f)
                interleaved["tracker_warm"].append((clock() - t0) * 1e3)
        for key, times in interleaved.items():
            out[key] += times
        out["rounds"].append({key: float(np.median(times)) for key, times in interleaved.items()})
    if wire_fps > 0:
        out["wire"] = run_wire(frames, tracker, background, wire_fps)
    return out


def _send_frames(frames, endpoint, fps, done):
    """Publisher process of :func:`run_wire`: every frame on the ``frame`` topic, ``fps`` a second, once
    the subscriber's subscription has arrived."""
    from rig import wire
    from rig.bench_wire import paced

    context = wire.new_context()
    pub = wire.Publisher(endpoint, hwm=len(frames) + 1, context=context)
    try:
        if not pub.wait_for_subscribers("frame", 1, timeout_s=10.0):
            return
        fields = {"shape": list(frames[0].shape), "dtype": "uint8", "trigger": -1, "source": "bench"}
        for i in paced(len(frames), fps):
            pub.publish("frame", fields, frame=i, t={"captured": time.monotonic_ns()}, pixels=frames[i])
        done.wait(30.0)
    finally:
        pub.close()
        wire.close_context(context)


def run_wire(frames, tracker, background, fps=200.0, block=50, timeout_s=None):
    """Both pipelines on the frames as the tracker node receives them (see the module docstring).

    Parameters
    ----------
    frames : list of ndarray (h, w) uint8
    tracker : Tracker
        Tracks on from its present state.
    background : ndarray (h, w) uint8
        The floor's fixed background.
    fps : float
        Rate of the publisher (Hz, > 0).
    block : int
        Frames per block of one pipeline (at most half the frames, so both get some).

    Returns
    -------
    dict
        ``tracker`` and ``floor`` (lists of ms), ``received``, ``skipped`` (lost on the way: ZeroMQ
        high-water marks) and ``sent`` (frames published).
    """
    from rig import wire

    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    block = max(1, min(int(block), len(frames) // 2))
    timeout_s = timeout_s if timeout_s is not None else 10.0 + 2.0 * len(frames) / fps
    ctx = mp.get_context("fork")  # the publisher shares the rendered frames instead of pickling them
    out = {"tracker": [], "floor": [], "received": 0, "skipped": 0, "sent": len(frames)}
    with tempfile.TemporaryDirectory(prefix="vfish-bench-") as tmp:
        endpoint = f"ipc://{os.path.join(tmp, 'frame')}"
        done = ctx.Event()
        sender = ctx.Process(target=_send_frames, args=(frames, endpoint, float(fps), done), daemon=True)
        sender.start()
        context = wire.new_context()
        sub = wire.Collector([endpoint], ["frame"], hwm=len(frames) + 1, context=context)
        clock = time.perf_counter
        try:
            deadline = time.monotonic() + timeout_s
            last = -1
            while last < len(frames) - 1 and time.monotonic() < deadline:
                received = sub.receive_waiting(timeout_ms=200, limit=len(frames))
                if not received and not sender.is_alive():
                    break  # the publisher has ended (or never started): what did not come is counted as skipped
                for msg in received:
                    last = msg.frame
                    if (msg.frame // block) % 2 == 0:
                        t0 = clock()
                        tracker.track(msg.pixels)
                        out["tracker"].append((clock() - t0) * 1e3)
                    else:
                        t0 = clock()
                        floor_pipeline(background, msg.pixels, 25)
                        out["floor"].append((clock() - t0) * 1e3)
                        tracker.track(msg.pixels)
            out["received"] = sub.received("frame")
            out["skipped"] = len(frames) - out["received"]
        finally:
            done.set()
            sub.close()
            wire.close_context(context)
            sender.join(5.0)
            if sender.is_alive():
                sender.terminate()
    return out


def _changed_settings(tracker_config):
    """The ``[tracker]`` keys that differ from their defaults, key -> value (empty: every default)."""
    default = TrackerConfig()
    return {f.name: getattr(tracker_config, f.name) for f in dataclasses.fields(TrackerConfig)
            if getattr(tracker_config, f.name) != getattr(default, f.name)}


def main(argv=None) -> int:
    """``vfish bench track``: print the table and optionally write the JSON report."""
    parser = argparse.ArgumentParser(prog="vfish bench track", description="Time per frame of the tracker and of the floor pipeline.",
                                     epilog="example: vfish bench track --frames 600 -o /tmp/track.json   "
                                            "(or --clip clip.mkv, a clip from vfish synth --preset adult)")
    parser.add_argument("-o", "--output", help="write the JSON report here")
    parser.add_argument("--clip", help="time the tracker on this video's frames (e.g. one written by vfish synth); "
                                       "default: vfish synth writes one with --frames, --size, --length, --seed")
    parser.add_argument("--frames", type=positive(int), default=600, help="frames to time (decoded beforehand; default 600)")
    parser.add_argument("--size", type=frame_size, default=(1280, 1024), help="frame size WxH of the synthetic clip (default 1280x1024)")
    parser.add_argument("--length", type=positive(float), default=200.0, help="fish length in the synthetic clip (px, default 200)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the synthetic clip (default 1)")
    parser.add_argument("--rounds", type=positive(int), default=3,
                        help="passes over the frames, each interleaved then in warm blocks; the figures pool them and "
                             "the counts give each round's ratio, a measure of the machine's noise (default 3)")
    parser.add_argument("--wire-fps", type=positive(float, zero=True), default=200.0,
                        help="rate (Hz) of the node's pass, the frames sent on the rig's frame topic and timed as the "
                             "tracker node receives them; 0 leaves the pass out (default 200)")
    parser.add_argument("--config", help="rig config TOML whose [tracker] and [fish] sections the tracker runs with "
                                         "(default: every default); the floor is the same either way")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    check_nodes(config, ["tracker"], source=args.config)  # MOG2: the node refuses it, so the bench does
    cv2.setNumThreads(1)
    if args.clip:
        frames, source = clip_frames(args.clip, args.frames), str(args.clip)
    else:
        width, height = args.size
        print(f"vfish synth: {args.frames} frames at {width}x{height} ...", file=sys.stderr)
        with tempfile.TemporaryDirectory(prefix="vfish-bench-track-") as tmp:
            frames = clip_frames(synth_clip(Path(tmp) / "clip.mkv", args.frames, width, height, args.seed, args.length))
        source = "vfish synth (default preset)"
    frames = [to_uint8(f) for f in frames]
    height, width = frames[0].shape
    result = run(frames, config.tracker, config.fish, rounds=args.rounds, wire_fps=args.wire_fps)
    n = len(frames) * args.rounds
    report = BenchReport("track", {"width": width, "height": height, "frames": len(frames), "rounds": args.rounds,
                                   "fish_length_px": args.length, "source": source, "seed": args.seed, "threads": 1,
                                   "decode": "excluded (frames decoded beforehand)", "wire_fps": args.wire_fps,
                                   "config": args.config, "n_bones": config.fish.n_bones,
                                   "tracker_settings": _changed_settings(config.tracker)})
    report.add_figure("tracker", result["tracker"])
    report.add_figure("floor", result["floor"])
    for s in STEPS:
        report.add_figure(s, result["steps"][s])
    report.counts = {"frames": n, "found": result["found"], "fallback_frames": result["fallbacks"],
                     "fallback_share": result["fallbacks"] / n}
    report.add_ratio("tracker", "floor", "p50")
    report.counts["tracker_warm_p50_ms"] = float(np.median(result["tracker_warm"]))
    report.counts["floor_warm_p50_ms"] = float(np.median(result["floor_warm"]))
    report.ratios["tracker_warm/floor_warm"] = report.counts["tracker_warm_p50_ms"] / report.counts["floor_warm_p50_ms"]
    by_round = [r["tracker"] / r["floor"] for r in result["rounds"]]
    report.counts["tracker/floor_by_round"] = [round(v, 4) for v in by_round]
    report.counts["tracker_warm/floor_warm_by_round"] = [round(r["tracker_warm"] / r["floor_warm"], 4) for r in result["rounds"]]
    if "wire" in result:
        w = result["wire"]
        report.counts["wire_frames_sent"] = w["sent"]
        report.counts["wire_frames_received"] = w["received"]
        report.counts["wire_frames_skipped"] = w["skipped"]
        if w["tracker"] and w["floor"]:
            report.counts["tracker_wire_p50_ms"] = float(np.median(w["tracker"]))
            report.counts["floor_wire_p50_ms"] = float(np.median(w["floor"]))
            report.ratios["tracker_wire/floor_wire"] = report.counts["tracker_wire_p50_ms"] / report.counts["floor_wire_p50_ms"]
    p99 = report.figures["floor"]["p99"]
    report.counts["tracker_over_floor_p99"] = report.figures["tracker"]["p99"] / p99 if p99 else None
    total = sum(report.figures[s]["mean"] or 0.0 for s in STEPS)
    report.params["step_share"] = {s: round((report.figures[s]["mean"] or 0.0) / total, 4) if total else None for s in STEPS}
    report.emit(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
