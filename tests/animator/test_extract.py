"""animator.extract: the beat of every swimming stretch, the tail-beat frequency and the stride."""

import dataclasses
import math

import numpy as np
import pytest

from animator import extract
from animator.config import AnimatorConfig
from rig import body
from tests.animator.helpers import table_from_poses, wave_poses

WAVE = body.TravellingWave(amp_coeffs=(0.02, -0.08, 0.16), wavelength=1.0, freq_hz=2.5, r=1.0)


@pytest.mark.parametrize("turn_amp", [0.0, 0.3])
def test_rough_frequency_ignores_slow_turns(turn_amp):
    t = np.arange(0, 6, 0.01)
    rng = np.random.default_rng(4)
    # a beat growing toward the tail plus a turn's uniform C-bend, three times the tail's beat
    beat = np.sin(2 * math.pi * 4.0 * t)[:, None] * np.array([0.02, 0.05, 0.1])
    turn = (turn_amp * np.sin(2 * math.pi * 0.7 * t))[:, None]
    bends = beat + turn + rng.normal(0, 0.02, (t.size, 3))
    bones = np.concatenate([np.zeros((t.size, 1)), np.cumsum(bends, axis=1)], axis=1)
    assert abs(extract.rough_frequency(t, bones, np.ones(t.size, bool)) - 4.0) < 0.1
    assert math.isnan(extract.rough_frequency(t, np.zeros((t.size, 4)), np.ones(t.size, bool)))


def test_bridge_gaps_fills_short_gaps_only():
    mid = np.arange(10, dtype=float)[:, None, None] * np.ones((1, 21, 2))
    valid = np.ones(10, bool)
    valid[[3, 4]] = False  # two frames: bridged
    valid[[7, 8, 9]] = False  # at the end: left alone
    filled, bridged = extract.bridge_gaps(np.where(valid[:, None, None], mid, np.nan), valid, 2)
    np.testing.assert_array_equal(np.flatnonzero(bridged), [3, 4])
    np.testing.assert_allclose(filled[:7, 0, 0], np.arange(7.0))
    assert np.isnan(filled[7:]).all()
    assert not extract.bridge_gaps(mid, valid, 1)[1].any()


def test_a_frame_the_tracker_was_unsure_of_does_not_split_the_stretch():
    rows = wave_poses(WAVE, seconds=4.0, fps=100)
    _, _, p = rows[200]
    rows[200] = (200, rows[200][1], dataclasses.replace(p, confidence=0.1))
    data = extract.extract(table_from_poses(rows), AnimatorConfig())
    assert data, data.reason
    # one stretch across it, and its curve is not learned from
    assert len(data.stretches) == 1 and not np.isclose(data.t, 2.0).any() and np.isclose(data.t, 2.01).any()
