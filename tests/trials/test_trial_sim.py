"""vfish trial on the sim, end to end: real nodes, two headless displays, a sim fish that prefers a
stimulus; the session folder, the switches, the figures against the sim's truth, rescore and summary."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from rig.errors import CommandError
from tests.trials.sim_truth import compare
from trials.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "binary_choice.toml"


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    root = tmp_path_factory.mktemp("trial")
    config = root / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{root / "run"}"\n[sim]\nprefers = "courting"\n[trials]\nstart_after_s = 3.0\n')
    out = root / "session"
    try:
        assert main([str(EXAMPLE), "--trial", "2", "--sim", "--seconds", "20", "--config", str(config), "--record", str(out), "--quiet"]) == 0
    except CommandError as exc:  # another node's trouble stopping (it is named) leaves the trial whole
        assert "while stopping" in str(exc), exc
    return out


def test_the_session_holds_what_a_methods_section_needs(session):
    for name in ("protocol.toml", "calibration.toml", "config.toml", "version.txt", "trials.csv", "trial.json", "trial.png",
                 "switches.csv", "summary.json", "poses.csv"):
        assert (session / name).exists(), name
    assert json.loads((session / "summary.json").read_text())["trial"]["trial"] == 2
    assert any((session / "recording").iterdir())


def test_every_switch_reached_its_display(session):
    with open(session / "switches.csv", newline="") as f:
        switches = list(csv.DictReader(f))
    assert [(s["phase"], s["display"]) for s in switches] == [(p, d) for p in ("acclimation", "choice 1", "choice 2") for d in ("left", "right")]
    for s in switches:
        assert s["shown_frame"] != "" and int(s["shown_frame"]) >= int(s["sent_frame"]), s
        assert s["answer"] == "accepted", s
    shows = {(s["phase"], s["display"]): s["stimulus"] for s in switches}
    assert shows[("choice 1", "left")] == shows[("choice 2", "right")] != shows[("choice 1", "right")]
    looks = {"courting": "orange", "still": "plain", "blank": ""}  # the example's stimuli's looks
    for s in switches:  # each stimulus's look reached its display, at the refresh its fish did
        if s["stimulus"] == "blank":
            assert (s["look"], s["look_answer"], s["look_frame"]) == ("", "", ""), s
        else:
            assert s["look"] == looks[s["stimulus"]] and s["look_answer"] == "accepted", s
            # drawn with the first stimulus of its fish that the display took (newest first: it may skip one)
            assert s["look_frame"] != "" and 0 <= int(s["look_frame"]) - int(s["shown_frame"]) <= 3, s


def test_times_match_the_truth_and_the_preference_holds_on_both_sides(session):
    # 1 % of the phase, or three camera frames (0.1 s at 30 fps) for the short phases of this 20 s trial;
    # the 60 s trial of the issue keeps to 1 % (its phases are 24 s)
    rows = compare(session)
    for r in rows:
        assert abs(r["live_s"] - r["truth_s"]) <= max(0.01 * r["phase_s"], 3 / 30.0) + 1e-6, r
    indices = {r["phase"]: float(r["live_index"]) for r in rows if r["live_index"] not in ("", None)}
    assert set(indices) == {"choice 1", "choice 2"} and all(v > 0 for v in indices.values()), indices


def test_rescore_and_summary(session, tmp_path):
    assert main(["rescore", str(session), "--poses", str(session / "poses.csv")]) == 0
    assert (session / "rescore_trials.csv").exists() and (session / "rescore_trial.png").exists()
    out = tmp_path / "all.csv"
    assert main(["summary", str(session), str(session), "-o", str(out), "--rescored"]) == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 9 and rows[0]["fish_id"] == "F02" and rows[0]["source"] == "rescore_trials.csv"
    assert list(rows[0])[:4] == ["session", "protocol", "source", "mirrored"]
