"""The sim's truth of a sim trial's session: the same figures from the sim fish's true head at every
camera frame (tests and checks only: the trials package never sees the truth)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from rig.calibration import load_calibration
from rig.config import load_config
from sim.camera import SimCamera
from trials.protocol import PhaseRun, load_protocol
from trials.run import TrialRun


def truth_rows(session) -> list[dict]:
    """trials.csv's rows from the truth: the session's config, calibration, protocol and timeline."""
    session = Path(session)
    config = load_config(session / "config.toml")
    saved = json.loads((session / "trial.json").read_text())
    protocol = load_protocol(session / "protocol.toml")
    calibration = load_calibration(session / "calibration.toml")
    cap = config.capture
    camera = SimCamera(cap.width, cap.height, cap.fps, cap.seed, config.fish, config.sim)
    start = saved.get("start_after_s", 0.0)
    run = TrialRun(protocol, saved["trial"], config.trials.seconds, calibration, config.fish.length_mm, 1.0 / cap.fps, start)
    run.phases = [PhaseRun(i, p["phase"], p["t0_s"], p["t1_s"], p["show"]) for i, p in enumerate(saved["phases"])]
    start = saved["camera_start_s"]  # the trial began at this camera time
    for i in range(int(math.ceil((start + run.duration_s) * cap.fps)) + 1):
        run.add_pose(i, i / cap.fps - start, camera.truth(i).head)
    return run.rows()


def live_rows(session) -> list[dict]:
    with open(Path(session) / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


def compare(session) -> list[dict]:
    """Per phase and zone: the live time in zone, the truth's, and their difference as a share of the
    truth's (and of the phase)."""
    truth = {(r["phase"], r["zone"]): r for r in truth_rows(session)}
    saved = {p["phase"]: p for p in json.loads((Path(session) / "trial.json").read_text())["phases"]}
    out = []
    for r in live_rows(session):
        t = truth[(r["phase"], r["zone"])]
        live, true = float(r["time_in_zone_s"]), t["time_in_zone_s"]
        seconds = saved[r["phase"]]["t1_s"] - saved[r["phase"]]["t0_s"]
        out.append({"phase": r["phase"], "zone": r["zone"], "live_s": live, "truth_s": true, "phase_s": seconds,
                    "of_truth": (live - true) / true if true else (0.0 if live == 0 else math.inf),
                    "of_phase": (live - true) / seconds, "untracked_s": float(r["untracked_s"]),
                    "live_index": r["preference_index"], "truth_index": t["preference_index"]})
    return out


if __name__ == "__main__":
    import sys

    for row in compare(sys.argv[1]):
        print(f"{row['phase']:<12} {row['zone']:<13} live {row['live_s']:7.3f} s  truth {row['truth_s']:7.3f} s  "
              f"{100 * row['of_truth']:+6.2f} % of truth  {100 * row['of_phase']:+6.2f} % of the phase  untracked {row['untracked_s']:.2f} s  "
              f"index live {row['live_index'] or '-'} truth {'-' if row['truth_index'] is None else round(row['truth_index'], 4)}")
