"""animator.bodyframe: the fish's own frame while it swims and turns, and the slow component."""

import math

import numpy as np
import pytest

from animator import bodyframe as bf
from rig import body


def test_box_weights():
    np.testing.assert_allclose(bf.box_weights(1.0), [1.0])
    np.testing.assert_allclose(bf.box_weights(3.0), [1 / 3, 1 / 3, 1 / 3])
    # 2.5 frames: the middle sample whole and three quarters of each neighbour, over 2.5
    np.testing.assert_allclose(bf.box_weights(2.5), [0.75 / 2.5, 1 / 2.5, 0.75 / 2.5])
    np.testing.assert_allclose(bf.box_weights(4.0), [0.125, 0.25, 0.25, 0.25, 0.125])
    with pytest.raises(ValueError, match="width must be >= 1"):
        bf.box_weights(0.5)


@pytest.mark.parametrize("per_beat, passes", [(10.0, 1), (12.7, 1), (12.7, 2), (34.29, 1)])
def test_beat_lowpass_removes_the_beat_and_keeps_a_line(per_beat, passes):
    k = np.arange(400, dtype=float)
    slow = 0.01 * k - 3.0
    sig = slow + np.sin(2 * math.pi * k / per_beat + 0.3) + 0.5 * np.cos(4 * math.pi * k / per_beat)
    out = bf.beat_lowpass(sig, np.ones(k.size, bool), per_beat, passes=passes)
    inside = np.isfinite(out)
    assert inside.sum() >= 400 - passes * (per_beat + 2)
    np.testing.assert_allclose(out[inside], slow[inside], atol=0.01 / per_beat + 2e-3)


def test_beat_lowpass_filters_each_valid_stretch_alone():
    sig = np.arange(30, dtype=float)
    valid = np.ones(30, bool)
    valid[10] = False
    out = bf.beat_lowpass(sig, valid, 3.0, passes=1)
    # a 3-frame box: the ends of each stretch have no whole window
    assert np.isnan(out[[0, 9, 10, 11, 29]]).all()
    np.testing.assert_allclose(out[1:9], sig[1:9])
    np.testing.assert_allclose(out[12:29], sig[12:29])
    with pytest.raises(ValueError, match="one value per row"):
        bf.beat_lowpass(sig, valid[:5], 3.0)


def test_handedness_is_a_rotation():
    # a fish along image +x (snout at the origin) whose tail bends toward image +y has body y > 0
    mid = np.stack([np.linspace(0, 1, 21), np.linspace(0, 1, 21) ** 2 * 0.1], axis=1)[None]
    y = bf.to_body_frame(mid, np.zeros(2), np.array([1.0, 0.0]), 1.0)
    assert y[0, -1] == pytest.approx(0.1)


def test_anterior_direction_points_snout_to_tail():
    mid = np.stack([np.linspace(10, 10, 21), np.linspace(50, 0, 21)], axis=1)[None]
    np.testing.assert_allclose(bf.anterior_direction(mid), [[0.0, -1.0]], atol=1e-12)


@pytest.mark.parametrize("facing, turn_rate", [(0.0, 0.0), (2.5, 0.0), (0.7, 1.2)])
def test_a_travelling_wave_comes_out_clean(facing, turn_rate):
    """A fish swimming a travelling wave along a straight or circling course: the beat in the frame,
    slow component out, is the wave as the body drew it, within a few thousandths of a body length."""
    from tests.animator.helpers import wave_poses

    wave = body.TravellingWave(freq_hz=4.0)
    fps = 100.0
    rows = wave_poses(wave, seconds=3.0, fps=fps, length_px=100.0, speed_bl_s=1.5, facing=facing, turn_rate=turn_rate)
    mids = np.array([p.midline for _, _, p in rows])
    valid = np.ones(len(rows), bool)
    origins, axes = bf.swim_frames(mids, valid, fps / 4.0)
    ok = np.isfinite(origins[:, 0])
    y = bf.to_body_frame(mids[ok], origins[ok], axes[ok], 100.0)
    beat, slow = bf.split_slow(y, np.ones(y.shape[0], bool), fps / 4.0)
    ts = np.array([t for _, t, _ in rows])[ok]
    truth = np.array([body.body_curve(lambda s: wave.lateral(s, t))[:, 1] for t in ts])
    truth -= bf.beat_lowpass(truth, np.ones(truth.shape[0], bool), fps / 4.0)
    good = np.isfinite(beat[:, 0]) & np.isfinite(truth[:, 0])
    assert good.sum() > 150
    assert np.abs(beat[good] - truth[good]).max() < 0.006


def test_turning_marks_a_turn_widened_by_a_beat():
    ang = np.concatenate([np.zeros(50), np.linspace(0, 1.0, 11)[1:], np.ones(50)])  # 1 rad in 10 frames
    axes = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    turn = bf.turning(axes, np.ones(ang.size, bool), fps=100.0, frames_per_beat=5.0)
    np.testing.assert_array_equal(np.flatnonzero(turn), np.arange(45, 65))


def test_curl_part_is_the_quadratic():
    x = bf.body_positions()
    quad = 0.1 - 0.2 * x + 0.3 * x**2
    wiggle = np.sin(6 * math.pi * x) * 0.01
    wiggle -= bf.curl_part(wiggle[None])[0]
    np.testing.assert_allclose(bf.curl_part((quad + wiggle)[None])[0], quad, atol=1e-12)


def test_checks_inputs():
    with pytest.raises(ValueError, match="midlines must have shape"):
        bf.to_body_frame(np.zeros((3, 21)), np.zeros(2), np.array([1.0, 0]), 1.0)
    with pytest.raises(ValueError, match="length must be > 0"):
        bf.to_body_frame(np.zeros((3, 21, 2)), np.zeros(2), np.array([1.0, 0]), 0.0)
    with pytest.raises(ValueError, match="midlines must have shape"):
        bf.swim_frames(np.zeros((3, 21)), np.ones(3, bool), 4.0)
