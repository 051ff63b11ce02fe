"""animator.generator: bends at any time, for any speed and turn rate, at any display rate."""

import math

import numpy as np
import pytest

from animator.config import AnimatorConfig
from animator.generator import (
    HOVER_SPEED_BL_S,
    Generator,
    default_motion,
    joint_weights,
)
from rig import body
from rig.motion import motion_from_wave

FR = body.bone_fractions(8)


def make(**kw):
    motion = motion_from_wave(body.TravellingWave(freq_hz=3.0))
    motion.raw["parameters"]["stride_bl"] = 0.6
    return Generator(motion, FR, AnimatorConfig(**kw))


def run(gen, rate_hz, seconds, speed, turn=0.0):
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    sp = np.array([speed(tt) if callable(speed) else speed for tt in t])
    return t, np.array([gen.bends(tt, s, turn) for tt, s in zip(t, sp)])


def test_frequency_and_amplitude_follow_speed():
    g = make()
    assert g.stride_bl == 0.6 and g.full_speed_bl_s == pytest.approx(1.8)
    assert g.targets(1.2) == pytest.approx((2.0, 1.2 / 1.8))
    assert g.targets(3.6) == pytest.approx((6.0, 1.0))
    assert g.targets(0.0) == (1.0, 0.15)  # idle motion
    assert g.targets(HOVER_SPEED_BL_S / 2) == (1.0, 0.15)
    assert make(max_freq_hz=4.0).targets(6.0)[0] == 4.0
    assert make(stride_bl=0.8).targets(1.6)[0] == pytest.approx(2.0)


def test_learned_stride_falls_back_when_unknown():
    g = Generator(motion_from_wave(body.StandingWave()), FR, AnimatorConfig())
    assert g.stride_bl == 0.7


@pytest.mark.parametrize("speed", [1.8, 0.0, lambda t: 0.5 + 2.5 * (t > 1.0)])
def test_bends_are_continuous_at_60_120_240_hz(speed):
    # the largest rate of change of the bends this motion implies, from a fine reference run
    g = make()
    t_ref, ref = run(g, 4000.0, 2.0, speed)
    rate = np.abs(np.diff(ref, axis=0)).max() * 4000.0
    steps = {}
    for hz in (60, 120, 240):
        g = make()
        _, b = run(g, float(hz), 2.0, speed)
        steps[hz] = np.abs(np.diff(b, axis=0)).max()
        assert steps[hz] <= rate / hz * 1.01 + 1e-9
    # continuous: the largest step halves as the rate doubles
    assert steps[120] < 0.6 * steps[60] and steps[240] < 0.6 * steps[120]


def test_same_motion_at_every_display_rate():
    ref = {}
    for hz in (60, 120, 240):
        g = make()
        t, b = run(g, float(hz), 1.0, 1.8)
        ref[hz] = b[:: hz // 60]
    np.testing.assert_allclose(ref[120], ref[60], atol=1e-9)
    np.testing.assert_allclose(ref[240], ref[60], atol=1e-9)


def test_steady_beat_matches_the_motion_mirrored():
    g = make()
    m = g.motion
    t, b = run(g, 100.0, 1.0, 1.8)  # full speed: the model's own frequency and amplitude
    expect = np.array([-m.bends_at(tt, FR) for tt in t])
    np.testing.assert_allclose(b, expect, atol=1e-9)


def test_turn_curls_the_body_toward_the_turn():
    g = make()
    _, straight = run(g, 120.0, 1.0, 1.8, 0.0)
    g = make()
    _, turning = run(g, 120.0, 1.0, 1.8, 2.0)
    extra = turning - straight
    np.testing.assert_allclose(extra, np.broadcast_to(-0.3 * 2.0 * joint_weights(FR), extra.shape), atol=1e-12)
    assert make(max_turn_bend_rad=0.2).turn_bends(100.0).sum() == pytest.approx(-0.2)
    assert make().turn_bends(-1.0).sum() == pytest.approx(0.3)
    # the curl puts snout and tail on the inside of the turn: for a fish facing +x turning toward
    # positive heading (+y), the body bulges toward -y: the middle lies below its ends' chord
    bones = body.bones_from_bends(0.0, make().turn_bends(2.0))
    mid = body.midline_from_bone_angles([0.0, 0.0], bones, 1.0, FR)
    assert 0.5 * (mid[0, 1] + mid[-1, 1]) > mid[10, 1] + 0.01


def test_hover_is_slow_and_small():
    g = make()
    _, swim = run(g, 120.0, 2.0, 1.8)
    g = make()
    _, hover = run(g, 120.0, 2.0, 0.0)
    assert np.abs(hover).max() < 0.2 * np.abs(swim).max()
    assert g.freq_hz == pytest.approx(1.0)


def test_joint_weights_and_checks():
    np.testing.assert_allclose(joint_weights([0.25, 0.25, 0.5]), [0.25 / 0.625, 0.375 / 0.625])
    assert joint_weights([1.0]).size == 0
    with pytest.raises(ValueError, match="t_s must be finite"):
        make().bends(float("nan"), 1.0)


def test_default_motion_is_a_travelling_wave():
    m = default_motion()
    assert m.model == "travelling" and m.freq_hz == 3.0


def test_pose_gives_the_beats_yaw_and_recoil():
    # a body held straight at a slope of 0.1 and 0.02 BL to the side of the course, whatever the phase
    raw = motion_from_wave(body.TravellingWave(freq_hz=3.0)).raw
    raw["table"]["lateral"] = [(0.02 + 0.1 * np.linspace(0, 1, 21)).tolist()] * 8
    raw["table"]["phases"] = 8
    raw["parameters"]["stride_bl"] = 0.6
    from rig.motion import MotionFile

    g = Generator(MotionFile(raw), FR, AnimatorConfig())
    bends, yaw, recoil = g.pose(0.0, 1.8)  # the model's own speed: full amplitude
    np.testing.assert_allclose(bends, 0.0, atol=1e-9)
    # display convention: the image-handed body frame is mirrored, so the yaw is -asin(slope)
    assert yaw == pytest.approx(-math.asin(0.1), abs=1e-6)
    assert recoil == pytest.approx(0.02 + 0.1 * 0.5)


def test_a_travelling_beat_yaws_at_its_frequency():
    g = make()
    t = np.arange(0, 2.0, 0.005)
    yaw = np.array([g.pose(tt, 1.8)[1] for tt in t])
    spec = np.abs(np.fft.rfft(yaw - yaw.mean()))
    f = np.fft.rfftfreq(t.size, 0.005)
    assert f[np.argmax(spec)] == pytest.approx(3.0, abs=0.5)
    assert 0.05 < np.ptp(yaw) < 1.0
