"""trials.run: a trial's clock, its switches and the files it writes; sim.preference: the preferring fish."""

from __future__ import annotations

import csv
import json
import tomllib

import numpy as np
import pytest

from rig.calibration import sim_calibration
from sim.config import SimConfig
from sim.preference import parse_walls, swim_path
from sim.swim import Tank
from trials.protocol import parse_protocol
from trials.run import TrialRun
from trials.scoring import COLUMNS

PROTOCOL = """
[protocol]
displays = ["left", "right"]
trials = 1
[stimulus.a]
kind = "behaviour"
behaviour = "court"
[stimulus.b]
kind = "static"
[[phase]]
name = "acclimation"
seconds = 1
[[phase]]
name = "one"
seconds = 2
show = { left = "a", right = "b" }
"""


def make_run():
    protocol = parse_protocol(tomllib.loads(PROTOCOL), "p.toml")
    cal = sim_calibration(640, 512, (31.5, 25.1, 607.5, 486.3), 0.4, ("left", "right"))  # 230.4 x 184.32 mm
    return TrialRun(protocol, 1, 0.0, cal, 40.0, 0.1)


def test_clock_starts_at_the_first_found_frame_after_the_wait_and_phases_come_due_once():
    run = make_run()
    run.start_s = 0.5
    t0 = 1_000_000_000_000
    assert run.clock(3, t0 + 300_000_000) < 0  # joined at frame 3: frame 0 was 0.3 s before, the wait is 0.5 s
    assert run.clock(6, t0 + 600_000_000, found=False) < 0  # waited, but the fish is not found yet
    assert run.clock(7, t0 + 700_000_000) == 0.0  # the trial starts here
    assert run.camera_start_s == pytest.approx(0.7)
    assert run.clock(10, t0 + 1_000_000_000) == pytest.approx(0.3)
    assert [p.name for p in run.due(0.3)] == ["acclimation"]
    assert run.due(0.9) == []
    assert [p.name for p in run.due(1.0)] == ["one"]
    assert not run.finished(2.9) and run.finished(3.0)


def test_switch_takes_effect_at_the_first_stimulus_showing_it():
    run = make_run()
    run.clock(0, 0)
    (p,) = run.due(0.0)
    run.sent(p, "left", "blank", 0, 0.0)
    run.shown("left", "a", 5, 0.5)  # not the one sent
    run.shown("left", "blank", 7, 0.7)
    run.shown("left", "blank", 9, 0.9)
    assert run.switches == [{"phase": "acclimation", "display": "left", "stimulus": "blank", "due_s": 0.0, "sent_s": 0.0,
                             "sent_frame": 0, "shown_frame": 7, "shown_s": 0.7, "answer": None,
                             "look": None, "look_frame": None, "look_s": None, "look_answer": None}]


def test_a_look_takes_effect_at_the_first_refresh_that_draws_it(tmp_path):
    run = make_run()
    run.clock(0, 0)
    (p,) = run.due(0.0)
    record = run.sent(p, "left", "a", 3, 0.0, look="red")
    run.looked("left", "", 4, 0.4)  # a refresh before the display switched: still its own look
    run.looked("right", "red", 5, 0.5)  # another display's
    run.looked("left", "red", 6, 0.6)
    run.looked("left", "red", 8, 0.8)
    assert (record["look"], record["look_frame"], record["look_s"]) == ("red", 6, 0.6)
    assert run.write(tmp_path)["switches"][0]["look_frame"] == 6
    with open(tmp_path / "switches.csv", newline="") as f:
        (row,) = csv.DictReader(f)
    assert (row["look"], row["look_frame"], row["look_answer"]) == ("red", "6", "")


def test_writes_the_trials_files(tmp_path):
    run = make_run()
    for i in range(30):  # 3 s at 10 fps: head at the left wall (x = 40 px -> 3.4 mm), lost at frame 12
        run.add_pose(i, i * 0.1, None if i == 12 else (40.0, 250.0))
    run.write(tmp_path)
    with open(tmp_path / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    assert [(r["phase"], r["zone"]) for r in rows] == [(p, z) for p in ("acclimation", "one") for z in ("left_choice", "right_choice", "neutral")]
    one = {r["zone"]: r for r in rows if r["phase"] == "one"}
    assert float(one["left_choice"]["time_in_zone_s"]) == pytest.approx(1.9)
    assert float(one["left_choice"]["untracked_s"]) == pytest.approx(0.1)
    assert float(one["left_choice"]["preference_index"]) == pytest.approx(1.0)
    assert one["neutral"]["first_entry_s"] == ""
    info = json.loads((tmp_path / "trial.json").read_text())
    assert info["preference"] == ["a", "b"] and [p["phase"] for p in info["phases"]] == ["acclimation", "one"]
    assert (tmp_path / "trial.png").stat().st_size > 10_000
    assert (tmp_path / "trial_samples.csv").read_text().splitlines()[13] == "12,1.200000,,"


def test_walls_parse_and_refuse():
    assert parse_walls("10:left, 0:none") == [(0.0, "none"), (10.0, "left")]
    with pytest.raises(ValueError, match="prefer_walls: expected T:WALL"):
        parse_walls("10:up")
    with pytest.raises(ValueError, match="prefer_walls"):
        SimConfig(prefer_walls="soon:left")


def test_a_preferring_fish_spends_its_time_in_front_of_the_preferred_wall():
    tank = Tank.for_frame(640, 512, 0.05)
    t = np.arange(0, 60, 0.05)
    near = {}
    for walls in ("", "0:none, 10:left, 35:right"):
        path = swim_path(SimConfig(fish_length_px=100.0, prefer_walls=walls), tank, seed=1)
        x = np.array([path.state_at(ti).x for ti in t])
        near[walls] = [(np.mean(x[(t >= a) & (t < b)] < tank.x0 + 140), np.mean(x[(t >= a) & (t < b)] > tank.x1 - 140))
                       for a, b in ((10, 35), (35, 60))]
    (l1, r1), (l2, r2) = near["0:none, 10:left, 35:right"]
    assert l1 > 0.6 and r1 < 0.1 and r2 > 0.6 and l2 < 0.1
    (n1, m1), (n2, m2) = near[""]
    assert max(n1, m1, n2, m2) < 0.4
    # the same seed and settings, the same path
    a = swim_path(SimConfig(fish_length_px=100.0, prefer_walls="0:left"), tank, seed=2)
    b = swim_path(SimConfig(fish_length_px=100.0, prefer_walls="0:left"), tank, seed=2)
    assert a.state_at(30.0) == b.state_at(30.0)


def test_the_session_keeps_the_images_of_the_looks(tmp_path):
    (tmp_path / "male.png").write_bytes(b"\x89PNG male")
    text = f'[look.male]\ntexture = "{tmp_path / "male.png"}"\n[look.dim]\ntint = [0.5, 0.5, 0.5]\n' + PROTOCOL
    protocol = parse_protocol(tomllib.loads(text), str(tmp_path / "p.toml"))
    cal = sim_calibration(640, 512, (31.5, 25.1, 607.5, 486.3), 0.4, ("left", "right"))
    out = tmp_path / "session"
    summary = TrialRun(protocol, 1, 0.0, cal, 40.0, 0.1).write(out)
    assert summary["looks"]["male"]["copy"] == "looks/male.png" and summary["looks"]["dim"]["copy"] == ""
    assert (out / "looks" / "male.png").read_bytes() == b"\x89PNG male"
    assert json.loads((out / "trial.json").read_text())["looks"]["dim"]["tint"] == [0.5, 0.5, 0.5]
