"""``vfish bench render``: frame time of the display, headless.

Figures (ms, ARCHITECTURE.md, Benchmarks): ``1280x720`` and ``1920x1080`` time one frame of the default
fish at life-size on the default monitor (a 24-inch 16:9 at its configured size), swimming with the
built-in motion: draw (background, bone matrices, skinned fish) plus ``glFinish``; ``clear_1920x1080``
is a bare clear plus finish of the same framebuffer, the floor, measured in the same run; these paint
the whole screen at every frame. ``960x540`` and ``partial_960x540`` are the display's own path at its
``vfish sim`` size: the fish swimming across the screen at 2 body lengths/s, one frame per 60 Hz
refresh, painted whole or repainted only in its box now and at the last frame (what the display node
does headless; the share of the pixels repainted is in ``counts``). Readback is
not included. llvmpipe takes every core unless ``LP_NUM_THREADS`` says otherwise: the value and the
machine's load average go into ``params``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from rig.benchreport import BenchReport
from rig.cli import positive

SIZES = ((1280, 720), (1920, 1080))
#: the display's size in ``vfish sim``, its refresh rate and the fish's speed there (body lengths/s)
DISPLAY_SIZE, DISPLAY_HZ, SWIM_BL_S = (960, 540), 60.0, 2.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vfish bench render", description="Frame time (render + finish) of the display, headless.")
    p.add_argument("-o", "--output", help="write the JSON report here")
    p.add_argument("--frames", type=positive(int), default=300, help="timed frames per figure (default 300)")
    p.add_argument("--warmup", type=positive(int, zero=True), default=20, help="untimed frames before each figure (default 20)")
    p.add_argument("--config", help="rig config (TOML) for [fish] and [display] (default: the defaults)")
    return p


def _time_frames(ctx, frames: int, warmup: int, step) -> list[float]:
    out = []
    for i in range(warmup + frames):
        t0 = time.perf_counter_ns()
        step(i)
        ctx.finish()
        dt = time.perf_counter_ns() - t0
        if i >= warmup:
            out.append(dt / 1e6)
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from display.cli import load_motion_source, stimulus_at
    from display.context import create_surface
    from display.scene import FishScene
    from rig.config import load_config

    config = load_config(args.config)
    display, fish = config.display, config.fish
    motion = load_motion_source("builtin")
    fps = 144.0
    load_before = os.getloadavg()
    params = {
        "fish_length_mm": fish.length_mm,
        "n_bones": fish.n_bones,
        "monitor_mm": f"{display.width_mm:g}x{display.height_mm:g}",
        "frames": args.frames,
        "warmup": args.warmup,
        "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "(unset: all cores)"),
        "loadavg_before": [round(v, 2) for v in load_before],
    }
    samples = {}
    surface = create_surface("headless", DISPLAY_SIZE)
    try:
        scene = FishScene(surface, display, fish)
        w, h = DISPLAY_SIZE
        repainted = []

        def swim(i, whole, scene=scene):
            scene.draw(stimulus_at(i / DISPLAY_HZ, motion, fish, display.width_mm, SWIM_BL_S, 0.0, 0.0), whole=whole)
            box = scene.repainted
            repainted.append(0.0 if box is None else (box[2] - box[0]) * (box[3] - box[1]) / (w * h))

        samples[f"{w}x{h}"] = _time_frames(surface.ctx, args.frames, args.warmup, lambda i: swim(i, True))
        scene.draw_empty()
        repainted.clear()
        samples[f"partial_{w}x{h}"] = _time_frames(surface.ctx, args.frames, args.warmup, lambda i: swim(i, False))
        share = sum(repainted[args.warmup:]) / max(1, len(repainted) - args.warmup)
        error = surface.ctx.error
        scene.release()
    finally:
        surface.close()
    if error != "GL_NO_ERROR":
        print(f"vfish bench render: GL error {error} at {w}x{h}", file=sys.stderr)
        return 2
    for w, h in SIZES:
        surface = create_surface("headless", (w, h))
        try:
            scene = FishScene(surface, display, fish)
            params.update({f"mesh_{k}": v for k, v in scene.info().items()})
            params["renderer"] = surface.ctx.info.get("GL_RENDERER", "?")

            def frame(i, scene=scene):
                scene.draw(stimulus_at(i / fps, motion, fish, display.width_mm, 0.0, 0.0, 0.0), whole=True)

            samples[f"{w}x{h}"] = _time_frames(surface.ctx, args.frames, args.warmup, frame)
            if (w, h) == (1920, 1080):

                def clear(i, fbo=surface.fbo):
                    fbo.use()
                    fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)

                samples["clear_1920x1080"] = _time_frames(surface.ctx, args.frames, args.warmup, clear)
            error = surface.ctx.error
            scene.release()
        finally:
            surface.close()
        if error != "GL_NO_ERROR":
            print(f"vfish bench render: GL error {error} at {w}x{h}", file=sys.stderr)
            return 2
    params["loadavg_after"] = [round(v, 2) for v in os.getloadavg()]
    report = BenchReport("render", params)
    for name in ("1280x720", "1920x1080", "clear_1920x1080", "960x540", "partial_960x540"):
        report.add_figure(name, samples[name])
    report.counts["frames_per_figure"] = args.frames
    report.counts["partial_960x540_repainted_share"] = round(share, 4)
    report.add_ratio("1920x1080", "clear_1920x1080")
    report.add_ratio("1920x1080", "1280x720")
    report.add_ratio("partial_960x540", "960x540")
    report.emit(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
