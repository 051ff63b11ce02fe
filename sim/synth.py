"""``vfish synth``: a synthetic fish video (lossless) and its ground truth.

Writes the clip as FFV1 in .mkv (or .avi) through ``cv2.VideoWriter`` — lossless, so the frames read
back bit-exact (``--verify`` checks it) — and the truth as a Poses CSV (:class:`rig.poses.PosesWriter`)
with its JSON sidecar: source, fps, frame size, N, bone lengths, version and every generator
parameter (:meth:`sim.camera.SimCamera.sidecar`).

The scene's knobs come from the ``[sim]`` and ``[fish]`` sections of ``--config`` (defaults: realistic);
the flags override them. Bad arguments and unwritable paths are one-line errors
(:class:`rig.errors.CommandError`).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import zlib
from pathlib import Path

from rig.cli import examples, frame_size
from rig.errors import CommandError, VfishError

LOSSLESS_SUFFIXES = (".mkv", ".avi")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one-line CommandErrors instead of usage and exit."""

    def error(self, message):
        raise CommandError(message)


def _ranged(kind, lo, hi, what):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected a number, got {text!r}") from None
        if not (lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{what}: expected a value in [{lo}, {hi}], got {text}")
        return v

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vfish synth", description="Write a synthetic top-view fish video (lossless FFV1) and its ground truth "
                "(Poses CSV and JSON sidecar). Defaults are realistic: sensor noise, semi-transparent fins, a "
                "distractor, wall reflections, turns, pauses and one long rest.")
    p.add_argument("-o", "--output", metavar="CLIP", help="video file to write (.mkv or .avi, FFV1)")
    p.add_argument("--truth", metavar="CSV", help="ground-truth Poses CSV to write (sidecar: same name, .json)")
    p.add_argument("--preset", metavar="NAME", default=None,
                   help="what the scene looks like (default: default, the [sim] section as it is); see --list-presets")
    p.add_argument("--list-presets", action="store_true", help="list the presets and what each films, then exit")
    p.add_argument("--config", metavar="F", help="rig config whose [sim], [fish] and [capture] sections set the defaults")
    p.add_argument("--seconds", type=_ranged(float, 0.001, 86400.0, "--seconds"), default=None,
                   help="clip duration in s (default 10)")
    p.add_argument("--fps", type=_ranged(float, 0.1, 5000.0, "--fps"), default=None,
                   help="frame rate in Hz (default [capture] fps: 200)")
    p.add_argument("--size", type=frame_size, default=None, metavar="WxH",
                   help="frame size in px (default [capture] width x height: 1280x1024)")
    p.add_argument("--seed", type=_ranged(int, 0, 2**31 - 1, "--seed"), default=None, help="random seed (default [capture] seed: 1)")
    p.add_argument("--length", type=_ranged(float, 10.0, 4000.0, "--length"), default=None, metavar="PX",
                   help="fish length in px, snout to caudal-fin edge (default [sim] fish_length_px; 0 or unset: 200 px at 1280x1024, scaled with --size)")
    p.add_argument("--wave", choices=["standing", "travelling"], default=None,
                   help="body-wave model: the paper's standing P(x)sin(2 pi f t) or a travelling wave (default travelling)")
    p.add_argument("--freq", type=_ranged(float, 0.1, 60.0, "--freq"), default=None, metavar="HZ",
                   help="tail-beat frequency in Hz (default [sim] freq_hz: 4)")
    p.add_argument("--noise", type=_ranged(float, 0.0, 40.0, "--noise"), default=None, metavar="SIGMA",
                   help="sensor noise sigma in grey levels (default [sim] noise_sigma: 4)")
    p.add_argument("--distractor", action=argparse.BooleanOptionalAction, default=None,
                   help="a drifting distractor blob in the tank (default on)")
    p.add_argument("--verify", action="store_true", help="read the clip back and check every frame is bit-exact")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return examples(p, "vfish synth -o clip.mkv --truth truth.csv --seconds 10   10 s of the realistic defaults",
                    "vfish synth -o clean.mkv --truth clean.csv --noise 0 --no-distractor --seed 1",
                    "vfish synth -o adult.mkv --truth adult.csv --preset adult --size 640x480 --length 70",
                    "vfish synth --list-presets")


def _settings(args):
    """Camera arguments (width, height, fps, seed, fish, sim) and seconds from config and flags."""
    from rig.config import load_config

    from sim import presets

    cfg = load_config(args.config)
    sim = cfg.sim
    if args.preset is not None:
        try:
            sim = presets.apply(args.preset, sim)
        except ValueError as exc:
            raise CommandError(f"--preset: {exc}") from None
    overrides = {}
    if args.length is not None:
        overrides["fish_length_px"] = args.length
    if args.wave is not None:
        overrides["wave"] = args.wave
    if args.freq is not None:
        overrides["freq_hz"] = args.freq
    if args.noise is not None:
        overrides["noise_sigma"] = args.noise
    if args.distractor is not None:
        overrides["distractor"] = args.distractor
    sim = dataclasses.replace(sim, **overrides)
    width, height = args.size if args.size else (cfg.capture.width, cfg.capture.height)
    fps = args.fps if args.fps is not None else cfg.capture.fps
    seed = args.seed if args.seed is not None else cfg.capture.seed
    seconds = args.seconds if args.seconds is not None else 10.0
    return dict(width=width, height=height, fps=float(fps), seed=int(seed), fish=cfg.fish, sim=sim), seconds


def _check_writable(path: Path, what: str):
    """Make the file's folder if needed; a CommandError if the file cannot be written there."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise CommandError(f"{what} {path}: is a folder, expected a file name")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"{what} {path}: cannot make folder {parent} ({exc.strerror})") from None
    if not os.access(parent, os.W_OK):
        raise CommandError(f"{what} {path}: folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise CommandError(f"{what} {path}: file is not writable")


def verify_clip(path, crcs, shape) -> int:
    """Read a clip back (:mod:`rig.video`, the reader every tool uses) and compare each frame's CRC-32
    with the one written.

    Returns
    -------
    int
        Frames compared.

    Raises
    ------
    CommandError
        Naming the first frame that differs or is missing.
    """
    from rig.errors import VfishError
    from rig.video import VideoReader

    try:
        reader = VideoReader(path)
    except VfishError:
        raise CommandError(f"{path}: cannot read the clip back") from None
    n = 0
    with reader:
        for f in reader:
            if n >= len(crcs):
                raise CommandError(f"{path}: more frames read back than the {len(crcs)} written")
            if f.pixels is None:
                raise CommandError(f"{path}: frame {n}: cannot be decoded when read back ({f.error})")
            if f.pixels.shape != tuple(shape) or zlib.crc32(f.pixels) != crcs[n]:
                raise CommandError(f"{path}: frame {n}: not bit-exact when read back")
            n += 1
    if n < len(crcs):
        raise CommandError(f"{path}: frame {n}: missing when read back ({len(crcs)} written)")
    return len(crcs)


def main(argv=None) -> int:
    """``vfish synth``: see the module docstring and ``vfish synth --help``."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.list_presets:
        from sim import presets

        for name in presets.names():
            print(f"{name:<14} {presets.describe(name)}")
        return 0
    if not args.output or not args.truth:
        raise CommandError("-o CLIP and --truth CSV are required (or --list-presets)")
    clip, truth = Path(args.output), Path(args.truth)
    if clip.suffix.lower() not in LOSSLESS_SUFFIXES:
        raise CommandError(f"-o {clip}: expected a .mkv or .avi file name (lossless FFV1)")
    if truth.suffix.lower() != ".csv":
        raise CommandError(f"--truth {truth}: expected a .csv file name")
    _check_writable(clip, "-o")
    _check_writable(truth, "--truth")
    kwargs, seconds = _settings(args)

    import cv2
    import numpy as np
    from tqdm import tqdm

    from rig.poses import PosesError, PosesWriter
    from sim.camera import SimCamera

    try:
        cam = SimCamera(**kwargs)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    n = max(1, int(round(seconds * cam.fps)))
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), cam.fps, (cam.width, cam.height), False)
    if not writer.isOpened():
        raise CommandError(f"-o {clip}: cannot open an FFV1 video writer")
    sidecar = cam.sidecar()
    sidecar.update(video=clip.name, codec="FFV1", frames_planned=n, seconds=n / cam.fps, preset=args.preset or "default")
    crcs = []
    frame = np.empty(cam.shape, np.uint8)
    try:
        try:
            poses = PosesWriter(truth, cam.fish.n_bones, sidecar=sidecar, flush_every=100)
        except OSError as exc:
            raise CommandError(f"--truth {truth}: cannot write ({exc.strerror})") from None
        with poses:
            for i in tqdm(range(n), desc="vfish synth", unit="frame", disable=args.no_progress, file=sys.stderr):
                cam.render(i, frame)
                writer.write(frame)
                crcs.append(zlib.crc32(frame))
                poses.write(i, i / cam.fps, cam.truth(i))
    except (OSError, PosesError) as exc:
        raise CommandError(f"writing {clip} / {truth}: {exc}") from None
    finally:
        writer.release()
    if args.verify:
        verify_clip(clip, crcs, cam.shape)
    print(f"wrote {n} frames ({cam.width}x{cam.height}, {cam.fps:g} fps) to {clip} and the truth to {truth}"
          + (" (read back bit-exact)" if args.verify else ""))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except VfishError as exc:
        print(f"vfish synth: {exc}", file=sys.stderr)
        sys.exit(2)
