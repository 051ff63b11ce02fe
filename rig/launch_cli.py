"""``vfish sim`` and ``vfish run``: their command lines, the sim's config overrides, and the session
folder a run writes, before :func:`rig.launcher.launch` runs the rig."""

from __future__ import annotations

import argparse
import os

from rig.cli import examples, frame_size, positive
from rig.config import load_config
from rig.launcher import launch
from rig.riglock import claim_rig
from rig.calibration import for_run as calibration_for_run
from rig.node import nodes_in_run
from rig.nodes import check_nodes
from rig.session import claim_session_dir, new_session_dir


def _common_args(parser) -> None:
    parser.add_argument("--record", metavar="DIR", help="session folder for this run (new or empty), with the camera recorded (default: ./sessions/<date-time>/, not recorded)")
    parser.add_argument("--sessions", metavar="DIR", default="sessions", help="where session folders go (default ./sessions)")
    parser.add_argument("--console", action="store_true",
                        help="start the operator's page with the rig and print its URL (also: [console] enabled = true)")
    parser.add_argument("--seconds", type=positive(float, zero=True), default=0.0,
                        help="stop after this many seconds of camera frames (default 0: until Ctrl-C)")
    parser.add_argument("--quiet", action="store_true", help="no live summary line")


def sim_main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish sim", description="Run the whole loop on the simulated camera: "
                                     "capture (sim) -> tracker -> animator -> display (headless), with a live summary.")
    parser.add_argument("--config", help="rig config TOML (default: every default)")
    parser.add_argument("--fps", type=positive(float), help="camera rate (Hz), default [capture] fps (200)")
    parser.add_argument("--size", type=frame_size, help="camera frame size WxH, default [capture] width x height (1280x1024)")
    parser.add_argument("--trigger", choices=["none", "sim"], help="drive exposures from the simulated trigger box")
    parser.add_argument("--display-size", type=frame_size, default=(960, 540),
                        help="pixels of the headless display (default 960x540; the monitor's mm from [display] are kept)")
    _common_args(parser)
    examples(parser, "vfish sim --seconds 10                 10 s of the loop; the session in ./sessions/<date-time>/",
             "vfish sim --seconds 60 --record run1    and the camera recorded into run1/ (report.html there too)")
    args = parser.parse_args(argv)
    overrides = {"capture": {"source": "sim"}}
    if args.fps is not None:
        overrides["capture"]["fps"] = args.fps
    if args.size:
        overrides["capture"]["width"], overrides["capture"]["height"] = args.size
    if args.trigger:
        overrides["capture"]["trigger"] = args.trigger
    overrides["record"] = {"enabled": True, **_planned(args)} if args.record else _planned(args)
    config = load_sim_config(args.config, overrides, args.display_size)
    return _launch_session(config, args)


def load_sim_config(path, overrides, display_size):
    """The config with the sim's overrides: the display runs headless, at a modest size (life-size is
    kept: only the pixel count changes, the monitor's millimetres stay); every named display too."""
    sim_display = {"mode": "headless"}
    if display_size:
        sim_display["width_px"], sim_display["height_px"] = display_size
    overrides["display"] = {**overrides.get("display", {}), **sim_display}
    for name, keys in load_config(path).named_tables("display").items():  # [display.NAME] over the sim's
        overrides["display"][name] = {**keys, **overrides["display"].get(name, {}), **sim_display}
    return load_config(path, overrides)


def run_main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish run", description="Run the whole loop on the configured hardware "
                                     "(camera, trigger box, monitor), recording a session folder.")
    parser.add_argument("--config", required=True, help="rig config TOML")
    _common_args(parser)
    examples(parser, "vfish run --config rig.toml                      until Ctrl-C, the session in ./sessions/<date-time>/",
             "vfish run --config rig.toml --record fish07-day1  the camera recorded too")
    args = parser.parse_args(argv)
    config = load_config(args.config, {"record": {"enabled": True, **_planned(args)} if args.record else _planned(args)})
    return _launch_session(config, args)


def _planned(args) -> dict:
    """``[record] planned_s`` from ``--seconds`` (a recording, from the start or commanded, that will not fit
    on its disk is refused at its start); nothing without it."""
    return {"planned_s": float(args.seconds)} if args.seconds else {}


def _launch_session(config, args) -> int:
    """``vfish sim`` and ``vfish run`` after their config: the nodes' config checks, the rig lock, then the
    session folder, then the run."""
    if args.console:
        config = config.replace("console", enabled=True)
    check_nodes(config, source=args.config)  # refused before anything is written or started
    calibration_for_run(config, nodes_in_run(config))  # vfish run without calibration.toml: one line naming vfish calibrate
    rig_lock = claim_rig(config)
    try:
        session_dir = claim_session_dir(args.record) if args.record else new_session_dir(args.sessions)
    except BaseException:
        os.close(rig_lock)
        raise
    return launch(config, session_dir, args.seconds, live=not args.quiet, rig_lock=rig_lock).status
