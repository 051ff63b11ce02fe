"""``vfish learn``: fit the swimming motion model from a Poses CSV."""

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
          f"{fit['runs']} straight runs, {fit['beats']} beats")
    print(f"  held-out R^2: standing {fit['r2_standing']:.4f} (averaged transition {fit['r2_standing_averaged']:.4f}), "
          f"travelling {fit['r2_travelling']:.4f}; travelling index {fit['travelling_index']:.3f}")
    best = max(fit["r2_standing"], fit["r2_travelling"])
    if not best >= 0.5:
        print(f"  warning: the motion explains held-out beats poorly (best R^2 {best:.2f} < 0.5) from "
              f"{fit['beats']} beats; a longer recording with more straight swimming gives a better model", file=sys.stderr)
    if args.plots:
        from animator.plots import write_all

        paths = write_all(res, args.plots)
        print(f"  figures: {', '.join(str(p) for p in paths)}")
    return 0


if __name__ == "__main__":
    sys.exit(learn_main())
