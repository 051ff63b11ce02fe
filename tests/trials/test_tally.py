"""trials.scoring.PhaseTally and TrialRun's running figures: the same, to the last bit, as score_trial."""

from __future__ import annotations

import csv
import itertools
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.calibration import sim_calibration
from trials.protocol import PhaseRun, parse_protocol
from trials.run import TrialRun
from trials.scoring import ExactSum, PhaseTally, score_phase, score_trial
from trials.zones import Zone, membership

PERIODS = (0.005, 0.01, 1 / 30, 0.1)


@st.composite
def tracks(draw, max_frames=40):
    """Frame times (steps of a period, none, a dropped frame or a long gap, in order), heads on a
    0.5 mm grid (so on zone edges often) or lost, and a period."""
    period = draw(st.sampled_from(PERIODS))
    n = draw(st.integers(0, max_frames))
    steps = draw(st.lists(st.sampled_from((1.0, 1.0, 1.0, 0.0, 2.0, 7.0, 200.0)), min_size=n, max_size=n))
    t0 = draw(st.sampled_from((0.0, 0.1, 1.7)))
    t = [t0 + period * s for s in np.cumsum(steps)] if n else []
    head = draw(st.lists(st.one_of(st.none(), st.tuples(st.integers(0, 200), st.integers(0, 100))), min_size=n, max_size=n))
    return np.array(t, float), [None if h is None else (h[0] / 2, h[1] / 2) for h in head], period


@st.composite
def zones(draw):
    """One to three rectangles with corners on a 1 mm grid (they may overlap) and the rest of a 100 x 50 mm tank."""
    out = []
    for k in range(draw(st.integers(1, 3))):
        x0, x1 = sorted(draw(st.lists(st.integers(0, 100), min_size=2, max_size=2, unique=True)))
        y0, y1 = sorted(draw(st.lists(st.integers(0, 50), min_size=2, max_size=2, unique=True)))
        out.append(Zone(f"z{k}", ((x0, y0), (x1, y0), (x1, y1), (x0, y1)), ("left", "right", "")[k]))
    out.append(Zone("neutral", ((0, 0), (100, 0), (100, 50), (0, 50)), "", rest=True))
    return out


def phases_over(draw, t):
    """Two or three back-to-back phases whose boundaries fall on frame times or between them."""
    marks = sorted(set(draw(st.lists(st.sampled_from(list(t) + [0.0, 0.05, 0.5, 3.0, 40.0]) if len(t) else st.sampled_from((0.0, 0.5, 3.0)),
                                     min_size=3, max_size=4))))
    if len(marks) < 2:
        marks = [marks[0], marks[0] + 1.0]
    shows = ({"left": "A", "right": "B"}, {"left": "B", "right": "A"}, {"left": "A", "right": "blank"})
    return [PhaseRun(i, f"p{i}", a, b, shows[i % 3]) for i, (a, b) in enumerate(itertools.pairwise(marks))]


def as_mm(head):
    return np.array([(math.nan, math.nan) if h is None else h for h in head], float).reshape(-1, 2)


def test_exact_sum_is_fsum():
    values = [0.1] * 10 + [1e16, 1.0, -1e16, 3.3e-5]
    s = ExactSum()
    for v in values:
        s.add(v)
    assert s.value() == math.fsum(values) and s.value(0.7) == math.fsum(values + [0.7])
    assert ExactSum().value() == 0.0


@settings(max_examples=150, deadline=None)
@given(tracks(), zones(), st.data())
def test_a_tally_equals_score_phase_after_every_frame(track, zs, data):
    t, head, period = track
    mm = as_mm(head)
    inside = membership(zs, mm)
    for phase in phases_over(data.draw, t):
        tally = PhaseTally(phase, zs, period)
        assert tally.rows(("A", "B"), 2) == score_phase(t[:0], mm[:0], period, phase, zs, ("A", "B"), 2)
        for i in range(len(t)):
            if phase.t0 <= t[i] < phase.t1:
                found = head[i] is not None
                tally.add(float(t[i]), tuple(mm[i]) if found else None, inside[i].tolist() if found else None)
            assert tally.rows(("A", "B"), 2) == score_phase(t[: i + 1], mm[: i + 1], period, phase, zs, ("A", "B"), 2)


PROTOCOL = """
[protocol]
displays = ["left", "right"]
preference = ["a", "b"]
[stimulus.a]
kind = "behaviour"
behaviour = "court"
[stimulus.b]
kind = "static"
[[phase]]
name = "acclimation"
seconds = 0.3
[[phase]]
name = "one"
seconds = 1
show = { left = "a", right = "b" }
[[phase]]
name = "two"
seconds = 1
show = { left = "b", right = "a" }
"""


def make_run(period, tmp_path=None):
    protocol = parse_protocol(tomllib.loads(PROTOCOL), "p.toml")
    cal = sim_calibration(200, 100, (0.0, 0.0, 200.0, 100.0), 0.5, ("left", "right"))  # px / 2 = mm, exactly
    return TrialRun(protocol, 1, 0.0, cal, 10.0, period, samples_path=None if tmp_path is None else tmp_path / "live.csv")


@settings(max_examples=60, deadline=None)
@given(tracks(max_frames=60), st.integers(1, 7))
def test_a_runs_live_figures_and_files_equal_score_trial(track, batch):
    t, head, period = track
    run = make_run(period)
    run.batch = batch
    px = [None if h is None else (2 * h[0], 2 * h[1]) for h in head]
    for i in range(len(t)):
        run.add_pose(i, float(t[i]), px[i])
        if i % 5 == 0:  # a live update now and then, as the node's
            k = max(0, min(len(run.phases) - 1, int(np.searchsorted([p.t0 for p in run.phases], t[i], "right")) - 1))
            want = score_phase(t[: i + 1], as_mm(head[: i + 1]), period, run.phases[k], run.zones, run.pair, 1)
            assert run.phase_rows(k) == want
    assert run.rows() == score_trial(t, as_mm(head), period, run.phases, run.zones, run.pair, 1)
    got_t, got_head = run.samples()
    kept = t >= 0
    np.testing.assert_array_equal(got_t, np.round(t[kept], 6))
    np.testing.assert_array_equal(got_head, as_mm(head)[kept])  # on a 0.5 mm grid: the CSV's 4 decimals hold them


def test_samples_go_to_the_session_as_they_come_and_the_files_match(tmp_path):
    run = make_run(0.1, tmp_path)
    run.batch = 4
    for i in range(10):
        run.add_pose(i, i * 0.1, None if i == 3 else (20.0 + i, 40.0))
    with open(tmp_path / "live.csv", newline="") as f:  # the first two batches are on disk already
        rows = list(csv.reader(f))
    assert rows[0] == ["frame", "t_s", "head_x_mm", "head_y_mm"] and len(rows) == 9
    assert rows[4] == ["3", "0.300000", "", ""] and rows[5] == ["4", "0.400000", "12.0000", "20.0000"]
    summary = run.write(tmp_path / "out")
    assert summary["frames"] == 10
    assert (tmp_path / "out" / "trial_samples.csv").read_bytes() == (tmp_path / "live.csv").read_bytes()
    assert len((tmp_path / "live.csv").read_text().splitlines()) == 11
    with pytest.raises(RuntimeError, match="after the trial's files were written"):
        run.add_pose(11, 1.1, (1.0, 1.0))


def test_a_run_without_samples_writes_the_header_only(tmp_path):
    run = make_run(0.1)
    run.write(tmp_path)
    assert (tmp_path / "trial_samples.csv").read_bytes() == b"frame,t_s,head_x_mm,head_y_mm\r\n"
    with open(tmp_path / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["untracked_s"] for r in rows if r["zone"] == "neutral"] == ["0.3000", "1.0000", "1.0000"]
