"""``vfish track VIDEO... -o poses.csv|DIR [-j N] [--cluster ADDRESS] [--bones N] [--preview overlay.mp4]``.

Reads videos, TIFF stacks, image sequences and recordings (:mod:`rig.video`), learns the background from
frames sampled across each, tracks every frame with :class:`tracker.pipeline.Tracker` (a progress bar
shows the rate), and writes a Poses CSV and its JSON sidecar (:class:`rig.poses.PosesWriter`) per input.
A recording gives the camera's ``frame`` and ``epoch`` columns and ``t_s`` from its recorded exposure
times (seconds since its first frame, whose ``t_exposure_ns`` the sidecar keeps), so dropped frames
leave gaps in time, not a compressed clock. With ``--preview`` (one input) it also writes an overlay
video (contour, middle curve, joints, head marker). Frames that fail to decode get a not-found row and
are listed at the end and in the sidecar.

Many inputs (or ``-o DIR``): one Poses CSV each in DIR, on every core or on a Dask cluster; see
:mod:`tracker.archive`.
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
from tracker.revise import RevisedWriter


def _parser():
    p = argparse.ArgumentParser(
        prog="vfish track", description="Track a fish in videos, image sequences or recordings. Examples: "
        "vfish track clip.mkv -o poses.csv; vfish track sessions/*/recording -o poses/ -j 2")
    p.add_argument("video", nargs="+", help="video file, recording (folder or segment), TIFF stack, folder of images, "
                   "glob ('frames/*.png') or printf pattern ('img_%%04d.png'); several, or folders of them, with -o DIR")
    p.add_argument("-o", "--output", required=True, help="Poses CSV to write (one input), or a folder for one CSV per input "
                   "(named by its path below the inputs' common folder, / as __); each CSV's JSON sidecar goes beside it")
    p.add_argument("-j", "--jobs", type=positive(int), default=None,
                   help="inputs tracked at once, each decoding with one thread (default: one per core)")
    p.add_argument("--cluster", metavar="ADDRESS", help="send the inputs to this Dask scheduler (tcp://host:8786; "
                   "pip install 'vfish[cluster]'); the output folder must be on a disk the workers share")
    p.add_argument("--bones", type=int, help="number of bones N (default: [fish] n_bones of the config, 8)")
    p.add_argument("--preview", help="also write an overlay video (contour, midline, joints, head) here, e.g. overlay.mp4 (one input)")
    p.add_argument("--config", help="rig config TOML ([tracker] and [fish] sections are used)")
    p.add_argument("--fps", type=positive(float), help="frame rate (Hz) for t_s when the file has none (default: the file's, else 1)")
    p.add_argument("--max-frames", type=positive(int), help="stop after this many frames (>= 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return examples(p, "vfish track clip.mkv -o poses.csv --preview overlay.mp4   one video, an overlay to check it by eye",
                    "vfish track sessions/*/recording -o poses/ -j 2          every recording, two at a time")


def fish_for(config, bones):
    fish = config.fish
    if bones is None or bones == fish.n_bones:
        return fish
    if bones < 1 or bones > 64:
        raise CommandError(f"--bones must be in [1, 64], got {bones}")
    return FishConfig(length_mm=fish.length_mm, n_bones=int(bones))


def track_file(source, output, config, fish, fps=None, preview=None, max_frames=None, threads: int = 0,
               progress=None) -> dict:
    """Track one input into one Poses CSV (and sidecar); the sidecar says ``complete`` once it is whole.

    Parameters
    ----------
    source : str
        What :class:`rig.video.VideoReader` reads.
    output : str or Path
        The Poses CSV.
    config : rig.config.Config
    fish : rig.config.FishConfig
    fps : float, optional
        Rate for ``t_s`` of files without timestamps (default: the file's, else 1).
    preview : str, optional
        Overlay video to write.
    max_frames : int, optional
    threads : int
        Decoding threads (0: FFmpeg's choice).
    progress : callable, optional
        ``progress(n)`` after every ``n`` frames tracked.

    Returns
    -------
    dict
        ``input``, ``output``, ``frames``, ``found``, ``failed`` ({frame: why}).
    """
    # imported here: the parent of `-j N` tracks nothing itself and need not load numba
    from tracker.pipeline import Tracker

    tcfg = config.tracker
    reader = video.VideoReader(source, threads=threads)
    fps_used = fps if fps else (reader.fps or 1.0)
    try:
        sample = reader.sample(tcfg.background_frames)
        tracker = Tracker(tcfg, fish)
        shape = None
        if sample:
            shape = sample[0].shape
            sample = [s for s in sample if s.shape == shape]
            tracker.learn_background(sample)
        sidecar = {
            "source": str(source),
            "kind": reader.kind,
            "fps": fps_used,
            "fps_from": "file" if (reader.fps and not fps) else ("--fps" if fps else "assumed 1"),
            "t_s": "recorded exposure time since the first frame's (t0_exposure_ns)" if reader.recorded else "frame / fps",
            "n_bones": fish.n_bones,
            "bone_fractions": [float(f) for f in fish.fractions],
            "tracker": dataclasses.asdict(tcfg),
            "background": f"learned from {len(sample)} frames sampled across the file" if sample else "built while tracking",
            "complete": False,
        }
        if reader.mode:
            sidecar["record_mode"] = reader.mode
        try:
            from rig import version

            sidecar["version"] = version.describe()
        except Exception:  # noqa: BLE001 - a version string is optional
            sidecar["version"] = "unknown"
        failed = {}
        writer_preview = None
        found = n = pending = 0
        t0 = None
        last = (0, -1, None)  # epoch, camera frame and t_s of the last recorded frame
        # poses wait until their track segment's head/tail is settled (tracker.revise)
        with RevisedWriter(PosesWriter(output, fish.n_bones, sidecar, flush_every=50, epoch=reader.recorded), tracker) as writer:
            for item in reader:
                if max_frames and n >= max_frames:
                    break
                n += 1
                if item.pixels is None or (shape is not None and item.pixels.shape != shape):
                    why = item.error or f"shape {None if item.pixels is None else item.pixels.shape}, expected {shape}"
                    pose = Pose.lost(f"frame failed: {why}")
                    ok = False
                else:
                    shape = item.pixels.shape
                    pose = tracker.track(item.pixels)
                    found += int(pose.found)
                    ok = True
                if reader.recorded:
                    if item.stamp is not None:
                        epoch, frame, t_exp = item.stamp[0], item.stamp[1], item.stamp[3]
                        t0 = t_exp if t0 is None else t0
                        t_s = (t_exp - t0) / 1e9
                    else:  # a video longer than its CSV: the frames after it, at the nominal rate
                        epoch, frame = last[0], last[1] + 1
                        t_s = (last[2] if last[2] is not None else -1.0 / fps_used) + 1.0 / fps_used
                    last = (epoch, frame, t_s)
                    if not ok:
                        failed[frame] = why
                    writer.write(frame, t_s, pose, epoch=epoch)
                else:
                    if not ok:
                        failed[item.index] = why
                    writer.write(item.index, item.index / fps_used, pose)
                if preview and item.pixels is not None:
                    if writer_preview is None:
                        h, w = item.pixels.shape
                        Path(preview).parent.mkdir(parents=True, exist_ok=True)
                        writer_preview = cv2.VideoWriter(str(preview), cv2.VideoWriter_fourcc(*"mp4v"), float(fps_used if fps_used < 240 else 30), (w, h))
                        if not writer_preview.isOpened():
                            raise CommandError(f"{preview}: cannot write a video here")
                    joints = None
                    if pose.found:
                        _, joints = fit_bones(pose.midline, fish.fractions)
                    contour = tracker.last_blob.contour if tracker.last_blob else None
                    writer_preview.write(video.draw_overlay(item.pixels, pose, contour, joints))
                pending += 1
                if progress is not None and pending >= 25:
                    progress(pending)
                    pending = 0
            writer.flush()
            found -= writer.not_finite["count"]  # found poses the writer had to write as not found (non-finite)
            writer.sidecar["frames_found"] = found
            writer.sidecar["failed_frames"] = sorted(failed)
            writer.sidecar["fallback_frames"] = tracker.fallbacks
            if t0 is not None:
                writer.sidecar["t0_exposure_ns"] = int(t0)
            writer.sidecar["complete"] = n > 0
        if progress is not None and pending:
            progress(pending)
        if writer_preview is not None:
            writer_preview.release()
    finally:
        reader.close()
    return {"input": str(source), "output": str(output), "frames": n, "found": found, "failed": failed}


def track_main(argv=None) -> int:
    """Run ``vfish track``; returns the exit status (0, or 1 when some frames failed to decode)."""
    args = _parser().parse_args(argv)
    config = load_config(args.config)
    fish = fish_for(config, args.bones)
    # one input into one CSV is one job, whatever -j says
    single = len(args.video) == 1 and args.output.lower().endswith(".csv") and not args.cluster
    if not single:
        from tracker import archive

        if args.preview:
            raise CommandError("--preview: only with one input and -o poses.csv")
        return archive.track_many(args.video, args.output, args, config, fish)
    source = args.video[0]
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        reader = video.VideoReader(source)
        total = reader.count or None
        reader.close()
        if args.max_frames:
            total = min(total or args.max_frames, args.max_frames)
        progress = tqdm(total=total, unit="frame", desc="tracking", file=sys.stderr, dynamic_ncols=True)
    try:
        result = track_file(source, args.output, config, fish, args.fps, args.preview, args.max_frames,
                            progress=progress.update if progress is not None else None)
    finally:
        if progress is not None:
            progress.close()
    n, found, failed = result["frames"], result["found"], result["failed"]
    if n == 0:
        raise CommandError(f"{source}: no frame could be read")
    print(f"{args.output}: {n} frames, fish found in {found} ({100.0 * found / n:.1f} %)")
    if failed:
        print(f"{source}: {len(failed)} frames failed to decode: {video.ranges(failed)}", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    return track_main(argv)


if __name__ == "__main__":
    sys.exit(track_main())
