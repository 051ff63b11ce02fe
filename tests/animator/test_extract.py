"""animator.extract: the beat of every swimming stretch, the tail-beat frequency and the stride."""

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
