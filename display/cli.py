"""``vfish render``: render the virtual fish swimming to a video (and/or PNG frames), headless.

The fish plays a motion file (``vfish learn`` output, read by :mod:`rig.motion`) or the built-in
standing wave (``builtin``), swimming along the glass at ``--speed`` (wrapping around the screen) or in
place. Bends from the motion are passed to the display unchanged (see ``tests/display/test_mirror.py``
for what that means for a tracked fish). The picture is what the rig's monitor shows, life-size by the
``[display]`` monitor size; ``--zoom`` magnifies it for looking at.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from rig.cli import examples, frame_size, positive
from rig.errors import CommandError

BUILTIN = "builtin"


#: ``"WxH"`` -> (width, height) in pixels: the frame-size parser every command shares
parse_size = frame_size


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vfish render",
        description="Render the virtual fish swimming to a video, headless (EGL). "
        "Life-size on the [display] monitor unless --zoom says otherwise.",
    )
    p.add_argument("motion", nargs="?", help=f"motion file from `vfish learn`, or {BUILTIN!r} for the built-in standing wave")
    p.add_argument("--motion", dest="motion_opt", metavar="MOTION", help=f"the same as the positional argument (e.g. --motion {BUILTIN})")
    p.add_argument("-o", "--output", type=Path, help="video file to write (.mp4 or .avi)")
    p.add_argument("--frames", type=Path, metavar="DIR", help="also write every frame as a PNG into DIR")
    p.add_argument("--seconds", type=positive(float), default=4.0, help="length of the clip (s, default 4)")
    p.add_argument("--fps", type=positive(float), default=30.0, help="frame rate of the clip (Hz, default 30)")
    p.add_argument("--size", type=parse_size, default=None, help="WxH in pixels (default: the [display] resolution)")
    p.add_argument("--config", type=Path, help="rig config (TOML) for [fish] and [display]")
    p.add_argument("--speed", type=float, default=0.0, help="swimming speed along the glass (body lengths/s, default 0: in place)")
    p.add_argument("--depth", type=float, default=0.0, help="depth behind the glass (mm, default 0)")
    p.add_argument("--heading", type=float, default=0.0, help="heading (rad; 0 swims to the right, default 0)")
    p.add_argument("--zoom", type=positive(float), default=1.0, help="magnification: show the scene as on a monitor ZOOM times smaller (default 1, life-size)")
    return examples(p, "vfish render motion.json -o clip.mp4 --seconds 4     the learned motion, life-size",
                    f"vfish render {BUILTIN} -o clip.mp4 --frames png/      the built-in wave, every frame as a PNG too")


def load_motion_source(name: str):
    """A motion with ``bends_at(t_s, fractions)``: a motion file, or the built-in standing wave."""
    from rig import body, motion

    if name == BUILTIN:
        return motion.motion_from_wave(body.StandingWave(), source={"builtin": "rig.body.StandingWave()"})
    return motion.load_motion(name)


def stimulus_at(t_s: float, motion, fish, screen_w_mm: float, speed_bl_s: float, depth_mm: float, heading: float) -> dict:
    """The stimulus at time ``t_s``: the motion's bends, yaw and recoil about a course along x that wraps
    around (``heading`` is the course's).

    Returns
    -------
    dict
        ``x_mm``, ``y_mm``, ``depth_mm``, ``heading``, ``bends`` (list of N-1 floats), ``t_s``.
    """
    bends, yaw, recoil = motion.pose_at(t_s, fish.fractions)
    length = float(fish.length_mm)
    span = screen_w_mm + 2.0 * length
    travel = speed_bl_s * length * t_s * math.cos(heading)
    x = (travel + 0.5 * span) % span - 0.5 * span if speed_bl_s else 0.0
    # the body frame's y is its x (snout to tail, against the course) turned by +pi/2
    x, depth = x + recoil * length * math.sin(heading), max(0.0, depth_mm - recoil * length * math.cos(heading))
    return {"x_mm": float(x), "y_mm": 0.0, "depth_mm": float(depth), "heading": float(heading + yaw),
            "bends": np.asarray(bends, dtype=float).tolist(), "t_s": float(t_s)}


def _open_writer(path: Path, fps: float, size):
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = {"mp4": "mp4v", "m4v": "mp4v", "mov": "mp4v", "avi": "MJPG", "mkv": "FFV1"}.get(path.suffix.lower().lstrip("."))
    if fourcc is None:
        raise CommandError(f"{path}: unknown video type {path.suffix!r} (use .mp4, .avi or .mkv)")
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps), tuple(size))
    if not writer.isOpened():
        raise CommandError(f"{path}: cannot open a {fourcc} video writer")
    return writer


def render_main(argv=None) -> int:
    """``vfish render MOTION -o CLIP [--seconds S] [--fps F] [--size WxH] [--frames DIR]``."""
    args = build_parser().parse_args(argv)
    name = args.motion_opt or args.motion
    if not name:
        raise CommandError(f"give a motion file, or {BUILTIN!r} for the built-in motion")
    if args.output is None and args.frames is None:
        raise CommandError("nothing to write: give -o CLIP and/or --frames DIR")
    if args.depth < 0:
        raise CommandError(f"--depth must be >= 0 (behind the glass), got {args.depth}")
    import cv2
    from tqdm import tqdm

    from display.context import create_surface
    from display.scene import FishScene
    from rig.config import load_config

    cv2.setNumThreads(1)
    config = load_config(args.config)
    display = config.display
    if args.zoom != 1.0:
        display = dataclasses.replace(display, width_mm=display.width_mm / args.zoom, height_mm=display.height_mm / args.zoom)
    motion = load_motion_source(name)
    size = args.size or display.size
    n_frames = max(int(round(args.seconds * args.fps)), 1)
    writer = _open_writer(args.output, args.fps, size) if args.output else None
    if args.frames:
        args.frames.mkdir(parents=True, exist_ok=True)
    surface = create_surface("headless", size)
    try:
        scene = FishScene(surface, display, config.fish)
        for i in tqdm(range(n_frames), desc="vfish render", unit="frame"):
            stim = stimulus_at(i / args.fps, motion, config.fish, display.width_mm, args.speed, args.depth, args.heading)
            scene.draw(stim)
            surface.swap()
            bgr = surface.read_rgb()[..., ::-1]
            if writer is not None:
                writer.write(np.ascontiguousarray(bgr))
            if args.frames:
                cv2.imwrite(str(args.frames / f"frame_{i:05d}.png"), bgr)
        scene.release()
    finally:
        if writer is not None:
            writer.release()
        surface.close()
    where = ", ".join(str(p) for p in (args.output, args.frames) if p)
    print(f"vfish render: {n_frames} frames {size[0]}x{size[1]} at {args.fps:g} fps -> {where}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(render_main())
