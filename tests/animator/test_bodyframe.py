"""animator.bodyframe: midlines in the fish's own frame."""

import math

import numpy as np
import pytest

from animator.bodyframe import run_axis, to_body_frame
from rig import body


@pytest.mark.parametrize("facing", [0.0, 0.7, -2.5, math.pi])
def test_wave_is_recovered_in_the_body_frame(facing):
    from tests.animator.helpers import wave_midline

    wave = body.StandingWave(coeffs=(0.0, 0.0, 0.1), freq_hz=2.0)
    d = np.array([math.cos(facing), math.sin(facing)])
    ts = np.arange(0, 1, 0.02)
    mids = np.array([wave_midline(wave, t, np.array([100.0, 50.0]) + 80 * t * d, facing, 80.0) for t in ts])
    origin, axis = run_axis(mids[:, 0], mids, travelled=True)
    np.testing.assert_allclose(axis, -d, atol=1e-6)
    y = to_body_frame(mids, origin, axis, 80.0)
    truth = np.array([body.body_curve(lambda s: wave.lateral(s, t))[:, 1] for t in ts])
    np.testing.assert_allclose(y, truth, atol=1e-6)


def test_handedness_is_a_rotation():
    # a fish along image +x (snout at the origin) whose tail bends toward image +y has body y > 0
    mid = np.stack([np.linspace(0, 1, 21), np.linspace(0, 1, 21) ** 2 * 0.1], axis=1)[None]
    y = to_body_frame(mid, np.zeros(2), np.array([1.0, 0.0]), 1.0)
    assert y[0, -1] == pytest.approx(0.1)


def test_stationary_fish_uses_the_mean_body_axis():
    mid = np.stack([np.linspace(10, 10, 21), np.linspace(0, 50, 21)], axis=1)
    mids = np.repeat(mid[None], 5, axis=0)
    origin, axis = run_axis(mids[:, 0], mids, travelled=False)
    np.testing.assert_allclose(axis, [0.0, 1.0])
    np.testing.assert_allclose(origin, [10.0, 0.0])


def test_checks_inputs():
    with pytest.raises(ValueError, match="must match"):
        run_axis(np.zeros((3, 2)), np.zeros((4, 21, 2)))
    with pytest.raises(ValueError, match="midlines must have shape"):
        to_body_frame(np.zeros((3, 21)), np.zeros(2), np.array([1.0, 0]))
    with pytest.raises(ValueError, match="length must be > 0"):
        to_body_frame(np.zeros((3, 21, 2)), np.zeros(2), np.array([1.0, 0]), 0.0)
