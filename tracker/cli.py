"""``vfish track VIDEO -o poses.csv [--bones N] [--preview overlay.mp4] [--config F]``: offline tracking.

Reads any OpenCV-readable video or image sequence (see :mod:`tracker.video`), learns the background from
frames sampled across it, tracks every frame with :class:`tracker.pipeline.Tracker` (a progress bar shows
the rate), and writes the Poses CSV and its JSON sidecar (:class:`rig.poses.PosesWriter`). With
``--preview`` it also writes an overlay video (contour, middle curve, joints, head marker). Frames that
fail to decode get a not-found row and are listed at the end and in the sidecar.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import cv2

from rig.cli import examples, positive
from rig.config import FishConfig, load_config
from rig.errors import CommandError
from rig.poses import Pose, PosesWriter
from tracker import video
from tracker.bones import fit_bones
from tracker.pipeline import Tracker


def _parser():
    p = argparse.ArgumentParser(prog="vfish track", description="Track a fish in a video file or image sequence.")
    p.add_argument("video", help="video file, folder of images, glob ('frames/*.png') or printf pattern ('img_%%04d.png')")
    p.add_argument("-o", "--output", required=True, help="Poses CSV to write (its JSON sidecar goes beside it)")
    p.add_argument("--bones", type=int, help="number of bones N (default: [fish] n_bones of the config, 8)")
    p.add_argument("--preview", help="also write an overlay video (contour, midline, joints, head) here, e.g. overlay.mp4")
    p.add_argument("--config", help="rig config TOML ([tracker] and [fish] sections are used)")
    p.add_argument("--fps", type=positive(float), help="frame rate (Hz) for t_s when the file has none (default: the file's, else 1)")
    p.add_argument("--max-frames", type=positive(int), help="stop after this many frames (>= 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return examples(p, "vfish track clip.mkv -o poses.csv                       track a video, sidecar poses.json beside it",
                    "vfish track clip.mkv -o poses.csv --preview overlay.mp4  and an overlay video to check it by eye")


def _fish(config, bones):
    fish = config.fish
    if bones is None or bones == fish.n_bones:
        return fish
    if bones < 1 or bones > 64:
        raise CommandError(f"--bones must be in [1, 64], got {bones}")
    return FishConfig(length_mm=fish.length_mm, n_bones=int(bones))


def track_main(argv=None) -> int:
    """Run ``vfish track``; returns the exit status (0, or 1 when some frames failed to decode)."""
    args = _parser().parse_args(argv)
    config = load_config(args.config)
    fish = _fish(config, args.bones)
    tcfg = config.tracker
    reader = video.FrameReader(args.video)
    fps = args.fps if args.fps else (reader.fps or 1.0)
    try:
        sample = reader.sample(tcfg.background_frames)
        tracker = Tracker(tcfg, fish)
        shape = None
        if sample:
            shape = sample[0].shape
            sample = [s for s in sample if s.shape == shape]
            tracker.learn_background(sample)
        sidecar = {
            "source": str(args.video),
            "kind": reader.kind,
            "fps": fps,
            "fps_from": "file" if (reader.fps and not args.fps) else ("--fps" if args.fps else "assumed 1"),
            "n_bones": fish.n_bones,
            "bone_fractions": [float(f) for f in fish.fractions],
            "tracker": dataclasses.asdict(tcfg),
            "background": f"learned from {len(sample)} frames sampled across the file" if sample else "built while tracking",
        }
        try:
            from rig import version

            sidecar["version"] = version.describe()
        except Exception:  # noqa: BLE001 - a version string is optional
            sidecar["version"] = "unknown"
        failed = {}
        writer_preview = None
        total = reader.count or None
        if args.max_frames:
            total = min(total or args.max_frames, args.max_frames)
        progress = None
        if not args.no_progress:
            from tqdm import tqdm

            progress = tqdm(total=total, unit="frame", desc="tracking", file=sys.stderr, dynamic_ncols=True)
        found = 0
        n = 0
        with PosesWriter(args.output, fish.n_bones, sidecar, flush_every=50) as writer:
            for item in reader:
                if args.max_frames and n >= args.max_frames:
                    break
                n += 1
                if item.pixels is None or (shape is not None and item.pixels.shape != shape):
                    why = item.error or f"shape {None if item.pixels is None else item.pixels.shape}, expected {shape}"
                    failed[item.index] = why
                    pose = Pose.lost(f"frame failed: {why}")
                else:
                    shape = item.pixels.shape
                    pose = tracker.track(item.pixels)
                    found += int(pose.found)
                writer.write(item.index, item.index / fps, pose)
                if args.preview and item.pixels is not None:
                    if writer_preview is None:
                        h, w = item.pixels.shape
                        Path(args.preview).parent.mkdir(parents=True, exist_ok=True)
                        writer_preview = cv2.VideoWriter(str(args.preview), cv2.VideoWriter_fourcc(*"mp4v"), float(fps if fps < 240 else 30), (w, h))
                        if not writer_preview.isOpened():
                            raise CommandError(f"{args.preview}: cannot write a video here")
                    joints = None
                    if pose.found:
                        _, joints = fit_bones(pose.midline, fish.fractions)
                    contour = tracker.last_blob.contour if tracker.last_blob else None
                    writer_preview.write(video.draw_overlay(item.pixels, pose, contour, joints))
                if progress is not None:
                    progress.update(1)
            found -= writer.not_finite["count"]  # found poses the writer had to write as not found (non-finite)
            writer.sidecar["frames_found"] = found
            writer.sidecar["failed_frames"] = sorted(failed)
            writer.sidecar["fallback_frames"] = tracker.fallbacks
        if progress is not None:
            progress.close()
        if writer_preview is not None:
            writer_preview.release()
    finally:
        reader.close()
    if n == 0:
        raise CommandError(f"{args.video}: no frame could be read")
    print(f"{args.output}: {n} frames, fish found in {found} ({100.0 * found / n:.1f} %)")
    if failed:
        print(f"{args.video}: {len(failed)} frames failed to decode: {video.ranges(failed)}", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    return track_main(argv)


if __name__ == "__main__":
    sys.exit(track_main())
