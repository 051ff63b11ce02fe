"""``vfish trial``: run one trial of a protocol, rescore a trial from its recording, summarise trials.

- ``vfish trial PROTOCOL --trial K [--sim] [--seconds S] [--config F] [--record DIR]``: row K of the
  protocol's schedule, start to end: the rig with a ``trials`` node (:mod:`trials.node`), the camera
  recorded, the session folder holding the protocol, calibration, config, version, ``trials.csv``,
  ``trial.json`` and ``trial.png``. ``--sim`` runs it on the sim camera with headless displays; a sim
  fish that prefers a stimulus (``[sim] prefers`` or ``--prefer``) seeks the wall that shows it.
- ``vfish trial rescore SESSION``: ``vfish track`` of the session's recording (every frame), scored the
  same way: ``rescore_trials.csv``, ``rescore_trial.json``, ``rescore_trial.png``.
- ``vfish trial summary SESSION... -o all.csv``: one table across trials and fish.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from rig import calibration as cal
from rig.cli import examples, frame_size, positive
from rig.config import load_config
from rig.errors import CommandError
from trials import scoring
from trials.protocol import PhaseRun, load_protocol, schedule, timeline
from trials.run import TrialRun

#: FFV1 of a noisy 8-bit frame keeps about this share of its raw bytes (the disk check's estimate)
FFV1_SHARE = 0.6
#: the run is stopped this long after the trial's end if the trials node has not ended it (s)
BACKSTOP_S = 30.0


def recording_bytes(config, seconds: float) -> float:
    """What the trial's recording may take on disk: every frame whole, FFV1 (an upper bound for roi mode)."""
    cap = config.capture
    per_px = 1 if getattr(cap, "bits", 8) <= 8 else 2
    share = 1.0 if config.record.codec == "raw" else FFV1_SHARE
    return cap.width * cap.height * per_px * share * cap.fps * seconds


def check_disk(config, where: Path, seconds: float) -> None:
    """Refuse (one line) when the disk at ``where`` cannot hold the trial's recording and ``[record] min_free_mb``."""
    probe = where
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    need = recording_bytes(config, seconds) + config.record.min_free_mb * 1e6
    if free < need:
        raise CommandError(f"{probe}: {free / 1e9:.1f} GB free, the trial's recording needs about {need / 1e9:.1f} GB "
                           f"({config.capture.width}x{config.capture.height} at {config.capture.fps:g} fps for {seconds:.0f} s, "
                           f"and [record] min_free_mb): free some space or record elsewhere (--record DIR)")


def prefer_walls(protocol, phases, calibration, stimulus: str, start_s: float = 0.0) -> str:
    """``[sim] prefer_walls`` for a sim fish preferring ``stimulus``: the wall of the display that shows
    it in each phase (``none`` where no display does), in camera time (the trial starts at ``start_s``)."""
    if stimulus not in protocol.stimuli:
        raise CommandError(f"--prefer / [sim] prefers: no stimulus {stimulus!r} in {protocol.source} (known: {', '.join(protocol.stimuli)})")
    parts = []
    for p in phases:
        shows = [d for d, s in p.show.items() if s == stimulus]
        parts.append(f"{p.t0 + start_s:.6g}:{calibration.display(shows[0]).wall if shows else 'none'}")
    return ", ".join(parts)


def trial_config(args, protocol):
    """The effective config of the trial (before the session's own paths are known)."""
    base = load_config(args.config)
    nodes = [n for n in base.rig.nodes if n != "trials"]
    for n in ("capture", "tracker", "animator", "display"):
        if n not in nodes:
            raise CommandError(f"[rig] nodes: a trial needs the {n} node")
    overrides = {"rig": {"nodes": nodes + ["trials"], "displays": list(protocol.displays)},
                 "record": {"enabled": True},
                 "trials": {"trial": args.trial, "seconds": args.seconds}}
    if args.sim:
        w, h = args.size
        overrides["capture"] = {"source": "sim", "fps": args.fps, "width": w, "height": h}
        overrides["display"] = {"mode": "headless", "width_px": args.display_size[0], "height_px": args.display_size[1],
                                "refresh_hz": args.refresh_hz}
        # on a busy machine the sim's recording drops frames (counted) rather than stopping
        overrides["record"]["allow_drops"] = True
    return load_config(args.config, overrides)


def run_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish trial", description="Run one trial of a protocol (row K of its "
                                         "schedule) from start to end, recording it; or rescore or summarise trials "
                                         "(vfish trial rescore --help, vfish trial summary --help)."),
                 "vfish trial examples/binary_choice.toml --sim --seconds 60",
                 "vfish trial protocol.toml --trial 3 --config rig.toml",
                 "vfish trial rescore sessions/2026-12-20_16-00-00",
                 "vfish trial summary sessions/* -o all.csv")
    p.add_argument("protocol", help="the protocol file (protocol.toml)")
    p.add_argument("--trial", type=positive(int), default=1, help="row K of the protocol's schedule (default 1)")
    p.add_argument("--seconds", type=positive(float, zero=True), default=0.0, help="scale every phase so the trial takes S (default: as written)")
    p.add_argument("--config", help="rig config TOML (default: every default)")
    p.add_argument("--record", metavar="DIR", help="the session folder (new or empty; default ./sessions/<date-time>/)")
    p.add_argument("--sessions", metavar="DIR", default="sessions", help="where session folders go (default ./sessions)")
    p.add_argument("--sim", action="store_true", help="on the sim camera, with headless displays and the sim's own calibration")
    p.add_argument("--prefer", metavar="STIMULUS", help="--sim: the stimulus the sim fish prefers (default [sim] prefers)")
    p.add_argument("--fps", type=positive(float), default=30.0, help="--sim: camera rate (default 30 Hz)")
    p.add_argument("--refresh-hz", type=positive(float), default=30.0, help="--sim: refresh rate of the headless displays (default 30 Hz)")
    p.add_argument("--size", type=frame_size, default=(640, 512), help="--sim: camera frame size (default 640x512)")
    p.add_argument("--display-size", type=frame_size, default=(480, 270), help="--sim: pixels of each headless display (default 480x270)")
    p.add_argument("--quiet", action="store_true", help="no live summary line")
    p.add_argument("--console", action="store_true",
                   help="start the operator's page with the rig and print its URL (also: [console] enabled = true)")
    args = p.parse_args(argv)
    protocol = load_protocol(args.protocol)
    phases = timeline(protocol, args.trial, args.seconds)
    config = trial_config(args, protocol)
    if args.console:
        config = config.replace("console", enabled=True)
    calibration = cal.for_config(config)  # without one: exit 2, naming vfish calibrate
    for d in protocol.displays:
        calibration.display(d)
    prefers = args.prefer or (config.sim.prefers if args.sim else "")
    if prefers:
        config = config.replace("sim", prefers=prefers, prefer_walls=prefer_walls(protocol, phases, calibration, prefers,
                                                                                  config.trials.start_after_s))
    duration = phases[-1].t1
    from rig.launcher import launch
    from rig.nodes import check_nodes
    from rig.riglock import claim_rig
    from rig.session import claim_session_dir, new_session_dir

    session_root = Path(args.record) if args.record else Path(args.sessions)
    check_disk(config, session_root, duration)
    check_nodes(config.replace("trials", protocol=str(Path(args.protocol).resolve())), source=args.config)
    rig_lock = claim_rig(config)
    try:
        session_dir = claim_session_dir(args.record) if args.record else new_session_dir(args.sessions)
        session_dir = Path(session_dir)
        shutil.copyfile(args.protocol, session_dir / "protocol.toml")
    except BaseException:
        os.close(rig_lock)
        raise
    config = config.replace("trials", protocol=str(session_dir / "protocol.toml"), out_dir=str(session_dir))
    row = schedule(protocol)[args.trial - 1]
    print(f"vfish trial: {protocol.name}, trial {args.trial} of {protocol.trials}{' (sides mirrored)' if row['mirrored'] else ''}: "
          + "; ".join(f"{ph.name} {ph.seconds:.1f} s [{', '.join(f'{d}: {s}' for d, s in ph.show.items())}]" for ph in phases), flush=True)
    error = None
    try:
        status = launch(config, session_dir, config.trials.start_after_s + duration + BACKSTOP_S, live=not args.quiet,
                        rig_lock=rig_lock).status
    except CommandError as exc:  # a node that failed, or had to be killed while stopping: the trial may be whole
        error, status = exc, 2
    trial_json = session_dir / "trial.json"
    if not trial_json.exists():
        raise error or CommandError(f"{session_dir}: the trial did not finish (no trial.json; see logs/trials.log)")
    summary = json.loads(trial_json.read_text())
    _merge_summary(session_dir, summary)
    print(format_phases(summary))
    if error is not None:
        raise error
    return status


def _merge_summary(session_dir: Path, trial: dict) -> None:
    path = session_dir / "summary.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data["trial"] = {k: trial[k] for k in ("protocol", "trial", "schedule_row", "preference", "phases", "switches")}
    tmp = path.with_name("summary.json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def format_phases(summary: dict) -> str:
    lines = [f"trial {summary['trial']} of {summary['protocol']} (preference index: {' vs '.join(summary['preference']) or '-'}):"]
    for p in summary["phases"]:
        pi = p["preference_index"]
        zones = ", ".join(f"{z} {t:.1f} s" for z, t in p["time_in_zone_s"].items())
        lines.append(f"  {p['phase']:<14} {p['t1_s'] - p['t0_s']:6.1f} s  index {'   -  ' if pi is None else f'{pi:+.3f}'}  {zones}"
                     f"  untracked {p['untracked_s']:.1f} s")
    return "\n".join(lines)


# -- rescore ------------------------------------------------------------------------------------

def read_exposures(recording: Path) -> dict:
    """frame -> t_exposure_ns from a recording's timestamp CSVs (``epoch, frame, trigger, t_exposure_ns, ...``)."""
    out = {}
    for path in sorted(recording.rglob("*.csv")):
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if not reader.fieldnames or "t_exposure_ns" not in reader.fieldnames:
                continue
            for row in reader:
                try:
                    out[int(row["frame"])] = int(row["t_exposure_ns"])
                except (KeyError, ValueError):
                    continue
    return out


def rescore_session(session: Path, poses_csv: Path) -> dict:
    """Score a session's trial again from a Poses CSV of its recording; writes the ``rescore_`` files."""
    from rig.poses import read_poses

    trial_json = session / "trial.json"
    if not trial_json.exists():
        raise CommandError(f"{session}: not a trial session (no trial.json)")
    saved = json.loads(trial_json.read_text())
    protocol = load_protocol(session / "protocol.toml")
    calibration = cal.load_calibration(session / "calibration.toml")
    config = load_config(session / "config.toml")
    run = TrialRun(protocol, saved["trial"], config.trials.seconds, calibration, config.fish.length_mm, saved["period_s"],
                   saved.get("start_after_s", 0.0))
    run.phases = [PhaseRun(i, p["phase"], p["t0_s"], p["t1_s"], p["show"]) for i, p in enumerate(saved["phases"])]
    table = read_poses(poses_csv)
    exposures = read_exposures(session / "recording")
    t0 = saved.get("t0_ns")
    for i in range(len(table)):
        frame = int(table.frame[i])
        if t0 is not None and frame in exposures:
            t_s = (exposures[frame] - t0) / 1e9
        else:
            t_s = frame * run.period_s
        run.add_pose(frame, t_s, table.head[i] if table.found[i] else None)
    run.switches = saved.get("switches", [])
    return run.write(session, prefix="rescore_")


def rescore_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish trial rescore", description="Score a trial again from its recording: "
                                         "vfish track of every recorded frame, then the same figures as live "
                                         "(rescore_trials.csv, rescore_trial.json, rescore_trial.png in the session)."),
                 "vfish trial rescore sessions/2026-12-20_16-00-00", "vfish trial rescore SESSION --poses tracked.csv")
    p.add_argument("session", help="the trial's session folder")
    p.add_argument("--poses", help="a Poses CSV of the recording already tracked (default: run vfish track now)")
    args = p.parse_args(argv)
    session = Path(args.session)
    if not (session / "trial.json").exists():
        raise CommandError(f"{session}: not a trial session (no trial.json)")
    poses = Path(args.poses) if args.poses else session / "rescore" / "poses.csv"
    if not args.poses:
        recording = session / "recording"
        if not recording.is_dir():
            raise CommandError(f"{session}: no recording/ to rescore from")
        poses.parent.mkdir(exist_ok=True)
        cmd = [sys.executable, "-m", "rig.cli", "track", str(recording), "-o", str(poses), "--config", str(session / "config.toml")]
        code = subprocess.call(cmd)
        if code != 0 or not poses.exists():
            raise CommandError(f"vfish track of {recording} failed (exit status {code})")
    summary = rescore_session(session, poses)
    print(format_phases(summary))
    return 0


# -- summary ------------------------------------------------------------------------------------

def summary_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish trial summary", description="One table across trials and fish: every "
                                         "session's trials.csv rows, with the session, the protocol and the trial's metadata."),
                 "vfish trial summary sessions/* -o all.csv", "vfish trial summary S1 S2 --rescored -o all.csv")
    p.add_argument("sessions", nargs="+", help="trial session folders")
    p.add_argument("-o", "--output", required=True, help="the CSV to write")
    p.add_argument("--rescored", action="store_true", help="take rescore_trials.csv (from the recording) where a session has one")
    args = p.parse_args(argv)
    rows, meta_keys = [], []
    for s in map(Path, args.sessions):
        trial_json = s / "trial.json"
        if not trial_json.exists():
            raise CommandError(f"{s}: not a trial session (no trial.json)")
        info = json.loads(trial_json.read_text())
        table = s / "rescore_trials.csv" if args.rescored and (s / "rescore_trials.csv").exists() else s / "trials.csv"
        meta = {k: v for k, v in (info.get("schedule_row") or {}).items() if k != "trial"}
        meta_keys += [k for k in meta if k not in meta_keys]
        with open(table, newline="") as f:
            for r in csv.DictReader(f):
                rows.append({"session": s.name, "protocol": info["protocol"], "source": table.name, **meta, **r})
    columns = ["session", "protocol", "source", *meta_keys, *scoring.COLUMNS]
    with open(args.output, "w", newline="") as f:
        w = csv.DictWriter(f, columns)
        w.writeheader()
        w.writerows(rows)
    print(f"{args.output}: {len(rows)} rows from {len(args.sessions)} session(s)")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "rescore":
        return rescore_main(argv[1:])
    if argv and argv[0] == "summary":
        return summary_main(argv[1:])
    return run_main(argv)

