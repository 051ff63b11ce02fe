"""``vfish learn`` (fit the swimming motion model from a Poses CSV) and ``vfish animate`` (the virtual
fish of a motion file as a Poses CSV)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rig.cli import examples
from rig.errors import CommandError


def build_parser():
    p = argparse.ArgumentParser(prog="vfish learn", description="Fit the swimming motion model (standing and travelling) from a Poses CSV.")
    p.add_argument("poses", help="Poses CSV from `vfish track` (or `vfish synth` truth)")
    p.add_argument("-o", "--output", required=True, help="motion file to write (JSON)")
    p.add_argument("--plots", metavar="DIR", help="folder for the figures (PNG)")
    p.add_argument("--config", metavar="F", help="rig config (TOML); its [animator] section sets the fit")
    p.add_argument("--generator", choices=["auto", "standing", "travelling"], help="override [animator] generator")
    p.add_argument("--degree", type=int, help="override [animator] degree (0: cross-validation)")
    return examples(p, "vfish learn poses.csv -o motion.json --plots figures/   fit, with the figures to check the fit")


def learn_main(argv=None) -> int:
    """Entry point of ``vfish learn`` (see ``vfish learn --help``)."""
    args = build_parser().parse_args(argv)
    from animator.fit import learn
    from rig import version
    from rig.config import load_config
    from rig.motion import save_motion
    from rig.poses import read_poses

    overrides = {}
    if args.generator:
        overrides["generator"] = args.generator
    if args.degree is not None:
        overrides["degree"] = args.degree
    config = load_config(args.config, {"animator": overrides} if overrides else None)
    table = read_poses(args.poses)
    source = {
        "poses": str(Path(args.poses).resolve()),
        "frames": len(table),
        "sidecar_source": table.sidecar.get("source"),
        "n_bones": table.n_bones,
        "software": version.describe() if hasattr(version, "describe") else "",
        "config": config.source,
    }
    for key in ("wave", "freq_hz", "seed", "noise", "travelling_index"):
        if key in table.sidecar:
            source[f"truth_{key}"] = table.sidecar[key]
    res = learn(table, config.animator, source=source)
    if not res:
        raise CommandError(f"{args.poses}: cannot learn a motion: {res.reason}")
    save_motion(args.output, res.motion)
    fit = res.motion["fit"]
    print(f"wrote {args.output}: model {res.motion['model']}, tail beat {res.motion['freq_hz']:.3f} Hz, "
          f"{fit['beats']} beats in {fit['stretches']} swimming stretches ({fit['swum_s']:.1f} s)")
    print(f"  held-out R^2: standing {fit['r2_standing']:.4f} (averaged transition {fit['r2_standing_averaged']:.4f}), "
          f"travelling {fit['r2_travelling']:.4f}; travelling index {fit['travelling_index']:.3f}")
    best = max(fit["r2_standing"], fit["r2_travelling"])
    if not best >= 0.5:
        print(f"  warning: the motion explains held-out beats poorly (best R^2 {best:.2f} < 0.5) from "
              f"{fit['beats']} beats; a longer recording with more swimming gives a better model", file=sys.stderr)
    sc = res.score
    env = ", ".join(f"{v:.3f}" for v in sc["envelope_bl"].values())
    print(f"  the fish: envelope at x = {', '.join(sc['envelope_bl'])} BL: {env} BL; phase lag 0.4 BL to the tail "
          f"{sc['phase_lag_rad']:.2f} rad; stride {sc['stride_bl']:.2f} BL per beat at {sc['speed_bl_s']:.2f} BL/s")
    sa = res.motion["parameters"]["stride_amplitude"]
    if sa["sloped"]:
        print(f"  stride = {sa['s0_bl']:.3f} + {sa['s1_bl_per_bl']:.3f} x (A - {sa['amplitude_ref_bl']:.3f}) BL per beat, "
              f"A the tail amplitude {sa['amplitude_range_bl'][0]:.3f}-{sa['amplitude_range_bl'][1]:.3f} BL "
              f"({sa['beats']} beats, slope {sa['t_value'] or float('inf'):.1f} standard errors from 0)")
    else:
        print(f"  stride {sa['s0_bl']:.3f} BL per beat whatever the tail amplitude ({sa['why']})")
    if args.plots:
        from animator.plots import write_all

        paths = write_all(res, args.plots)
        print(f"  figures: {', '.join(str(p) for p in paths)}")
    return 0


def build_animate_parser():
    from animator.config import BEHAVIOURS
    from rig.cli import positive

    p = argparse.ArgumentParser(prog="vfish animate", description="Write the virtual fish of a motion file as a Poses CSV "
                                "(with its JSON sidecar): its body over time seen from above, in pixels at the motion's "
                                "source scale, swimming at the speed its tail beat gives it, so the tools that score a "
                                "real fish score it too.")
    p.add_argument("motion", help="motion file from `vfish learn`")
    p.add_argument("-o", "--output", required=True, help="Poses CSV to write (sidecar: same name, .json)")
    p.add_argument("--seconds", type=positive(float), default=10.0, help="length (s, default 10)")
    p.add_argument("--fps", type=positive(float), help="frame rate (Hz; default the motion's source rate, else 100)")
    p.add_argument("--behaviour", choices=[b for b in BEHAVIOURS if b != "playback"], default="cruise",
                   help="what the virtual fish does (default cruise: back and forth along the glass)")
    p.add_argument("--seed", type=int, default=1, help="where it starts, which way it faces, its first beat's phase (default 1)")
    p.add_argument("--config", metavar="F", help="rig config (TOML): [fish] (length, bones) and [animator] (limits)")
    return examples(p, "vfish animate motion.json -o virtual.csv --seconds 12   12 s of cruising, scored with `vfish learn virtual.csv`")


def animate_main(argv=None) -> int:
    """Entry point of ``vfish animate`` (see ``vfish animate --help``)."""
    args = build_animate_parser().parse_args(argv)
    from animator.animate import DEFAULT_FPS, animate, sidecar, source_scale
    from rig.config import load_config
    from rig.motion import load_motion
    from rig.poses import PosesWriter

    out = Path(args.output)
    if out.suffix.lower() != ".csv":
        raise CommandError(f"-o {out}: expected a .csv file name")
    config = load_config(args.config)
    motion = load_motion(args.motion)
    fps = args.fps or (motion.raw.get("fit") or {}).get("fps") or DEFAULT_FPS
    rows = animate(motion, config.animator, config.fish, args.seconds, float(fps), args.behaviour, args.seed)
    side = sidecar(motion, Path(args.motion).resolve(), config.fish, args.seconds, fps, args.behaviour, args.seed,
                   source_scale(motion, config.fish.length_mm))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with PosesWriter(out, config.fish.n_bones, sidecar=side, flush_every=1000) as w:
            for frame, t, pose in rows:
                w.write(frame, t, pose)
    except OSError as exc:
        raise CommandError(f"-o {out}: cannot write ({exc.strerror})") from None
    print(f"wrote {len(rows)} frames ({float(fps):g} fps, {args.behaviour}) of the virtual fish to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(learn_main())
