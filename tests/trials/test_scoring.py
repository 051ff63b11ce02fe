"""trials.zones and trials.scoring: which zone the head is in, and the figures of trials.csv."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.calibration import sim_calibration
from trials.protocol import PhaseRun
from trials.scoring import COLUMNS, frame_weights, score_phase
from trials.zones import Zone, default_zones, membership

LEFT = Zone("left_choice", ((0, 0), (10, 0), (10, 50), (0, 50)), "left")
RIGHT = Zone("right_choice", ((90, 0), (100, 0), (100, 50), (90, 50)), "right")
NEUTRAL = Zone("neutral", ((0, 0), (100, 0), (100, 50), (0, 50)), "", rest=True)
ZONES = [LEFT, RIGHT, NEUTRAL]


def test_columns_are_architectures():
    assert COLUMNS == ("trial", "phase", "zone", "display", "stimulus", "time_in_zone_s", "entries", "first_entry_s",
                       "distance_mm", "mean_speed_mm_s", "preference_index", "untracked_s")


def test_membership_edges_and_rest():
    pts = [(0, 0), (10, 25), (10.001, 25), (50, 25), (95, 50), (np.nan, np.nan), (101, 25)]
    m = membership(ZONES, pts)
    assert m.tolist() == [[True, False, False], [True, False, False], [False, False, True], [False, False, True],
                          [False, True, False], [False, False, False], [False, False, False]]


def test_default_zones_one_body_length_in_front_of_each_display():
    cal = sim_calibration(1280, 1024, (63.5, 50.7, 1215.5, 972.3), 0.2, ("left", "right"))
    zones = default_zones(cal, ["left", "right"], 40.0)
    assert [z.name for z in zones] == ["left_choice", "right_choice", "neutral"]
    np.testing.assert_allclose(np.array(zones[0].points).min(axis=0), [0, 0], atol=1e-9)
    np.testing.assert_allclose(np.array(zones[0].points).max(axis=0), [40, 184.32], atol=1e-9)
    np.testing.assert_allclose(np.array(zones[1].points).min(axis=0), [230.4 - 40, 0], atol=1e-9)
    assert zones[2].rest


def test_weights_cap_gaps():
    np.testing.assert_allclose(frame_weights([0.0, 0.1, 0.2, 1.0], 1.05, 0.1), [0.1, 0.1, 0.5, 0.05])


def phase(show=None):
    return PhaseRun(1, "one", 0.0, 1.0, show or {"left": "A", "right": "B"})


def path():
    """Ten frames at 0.1 s: left zone (3), neutral (2), right zone (1), lost (1), left again (3)."""
    t = np.arange(10) * 0.1
    xs = [5, 5, 5, 50, 50, 95, np.nan, 5, 5, 5]
    head = np.c_[xs, np.full(10, 20.0)]
    return t, head


def test_hand_built_phase():
    t, head = path()
    rows = {r["zone"]: r for r in score_phase(t, head, 0.1, phase(), ZONES, ("A", "B"), trial=3)}
    left, right, neutral = rows["left_choice"], rows["right_choice"], rows["neutral"]
    assert left["time_in_zone_s"] == pytest.approx(0.6) and left["entries"] == 2 and left["first_entry_s"] == 0.0
    assert right["time_in_zone_s"] == pytest.approx(0.1) and right["entries"] == 1 and right["first_entry_s"] == pytest.approx(0.5)
    assert neutral["time_in_zone_s"] == pytest.approx(0.2) and neutral["entries"] == 1
    assert left["untracked_s"] == pytest.approx(0.1)
    # path: 5 -> 50 (45), 50 -> 95 (45), 95 -> 5 across the lost frame (90)
    assert left["distance_mm"] == pytest.approx(180.0) and left["mean_speed_mm_s"] == pytest.approx(180.0 / 0.9)
    assert left["preference_index"] == pytest.approx((0.6 - 0.1) / 0.7)
    assert left["stimulus"] == "A" and right["stimulus"] == "B" and neutral["stimulus"] == "" and left["trial"] == 3


def test_index_follows_the_stimulus_not_the_side():
    t, head = path()
    rows = score_phase(t, head, 0.1, phase({"left": "B", "right": "A"}), ZONES, ("A", "B"))
    assert rows[0]["preference_index"] == pytest.approx((0.1 - 0.6) / 0.7)


def test_no_index_without_both_stimuli_or_visits():
    t, head = path()
    assert score_phase(t, head, 0.1, phase({"left": "blank", "right": "blank"}), ZONES, ("A", "B"))[0]["preference_index"] is None
    far = np.c_[np.full(10, 50.0), np.full(10, 20.0)]
    assert score_phase(t, far, 0.1, phase(), ZONES, ("A", "B"))[0]["preference_index"] is None


def test_frames_outside_the_phase_are_not_counted():
    t, head = path()
    rows = score_phase(t + 0.55, head, 0.1, PhaseRun(0, "p", 0.6, 1.0, {}), ZONES)
    assert sum(r["time_in_zone_s"] for r in rows) + rows[0]["untracked_s"] == pytest.approx(0.4)
    assert math.isclose(rows[0]["untracked_s"], 0.05, abs_tol=1e-9)  # from 0.6 to the first frame (0.65)
