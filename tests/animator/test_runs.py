"""animator.runs: straight runs of a head track."""

import math

import numpy as np
import pytest

from animator.runs import find_straight_runs


def track_with_turn(n=200):
    """100 frames along +x, then 100 frames along +y (a right-angle turn)."""
    a = np.stack([np.arange(100.0), np.zeros(100)], axis=1)
    b = np.stack([np.full(100, 99.0), np.arange(1, 101.0)], axis=1)
    head = np.concatenate([a, b])
    heading = np.concatenate([np.zeros(100), np.full(100, math.pi / 2)])
    return head, heading


def test_a_turn_splits_two_runs():
    head, heading = track_with_turn()
    runs = find_straight_runs(head, np.ones(200, bool), heading, max_residual=1.0, min_frames=20, max_turn=0.3)
    assert [(r.start, r.stop) for r in runs] == [(0, 100), (100, 200)]
    assert runs[0].residual < 1e-6 and abs(runs[0].distance - 99.0) < 1e-9


def test_residual_threshold_ends_a_run_on_a_curve():
    # a circle of radius 50: the RMS residual grows with the arc
    s = np.linspace(0, math.pi, 200)
    head = np.stack([50 * np.sin(s), 50 - 50 * np.cos(s)], axis=1)
    runs = find_straight_runs(head, np.ones(200, bool), s, max_residual=2.0, min_frames=10, max_turn=10.0)
    assert len(runs) >= 2
    for r in runs:
        q = head[r.start : r.stop]
        d = q - q.mean(axis=0)
        assert np.linalg.svd(d, compute_uv=False)[-1] / math.sqrt(len(q)) <= 2.0 + 1e-9


def test_invalid_frames_and_distance_threshold():
    head, heading = track_with_turn()
    valid = np.ones(200, bool)
    valid[50] = False
    runs = find_straight_runs(head, valid, heading, max_residual=1.0, min_frames=20, max_turn=0.3)
    assert [(r.start, r.stop) for r in runs] == [(0, 50), (51, 100), (100, 200)]
    still = np.zeros((60, 2))
    assert find_straight_runs(still, np.ones(60, bool), np.zeros(60), 1.0, 10, min_distance=5.0) == []
    assert len(find_straight_runs(still, np.ones(60, bool), np.zeros(60), 1.0, 10, min_distance=0.0)) == 1


@pytest.mark.parametrize("kw, match", [
    (dict(head=np.zeros((5, 3))), "head must have shape"),
    (dict(valid=np.ones(4, bool)), "one value per frame"),
    (dict(max_residual=-1.0), "max_residual"),
    (dict(min_frames=1), "min_frames"),
])
def test_checks_inputs(kw, match):
    args = dict(head=np.zeros((5, 2)), valid=np.ones(5, bool), heading=np.zeros(5), max_residual=1.0, min_frames=2)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        find_straight_runs(**args)
