"""Prediction of the live fish to the display's next refresh, on hand-built tracks at 200 fps."""

import math

import numpy as np
import pytest

from animator.prediction import Predictor

FPS = 200.0
NS = 1_000_000_000
T0 = 5 * NS
HORIZON_NS = 18_000_000  # exposure -> the refresh the stimulus is shown at


def times(n):
    return [T0 + int(round(i * NS / FPS)) for i in range(n)]


def feed(pred, track, heading, n, noise=0.0, seed=0):
    """Feed poses of ``track(t_s)`` (head px) and ``heading(t_s)`` at 200 fps; returns the exposure times."""
    rng = np.random.default_rng(seed)
    ts = times(n)
    for t in ts:
        s = (t - T0) / NS
        pred.add(t, np.asarray(track(s)) + rng.normal(0.0, noise, 2), heading(s))
    return ts


def test_straight_swim_is_extrapolated_exactly():
    p = Predictor()
    v = np.array([600.0, -800.0])  # px/s: 1000 px/s, 5 body lengths/s of a 200 px fish
    ts = feed(p, lambda s: np.array([100.0, 900.0]) + v * s, lambda s: math.atan2(-0.8, 0.6), 30)
    r = p.predict(ts[-1] + HORIZON_NS)
    s = (ts[-1] + HORIZON_NS - T0) / NS
    np.testing.assert_allclose(r.head, [100.0 + 600.0 * s, 900.0 - 800.0 * s], atol=1e-6)
    assert r.speed_px_s == pytest.approx(1000.0)
    np.testing.assert_allclose(r.velocity_px_s, v, atol=1e-6)
    assert r.heading == pytest.approx(math.atan2(-0.8, 0.6))
    assert r.horizon_s == pytest.approx(0.018)


def test_constant_acceleration_is_extrapolated_exactly():
    p = Predictor(degree=2)
    a = 4000.0  # px/s^2 from rest: a burst start
    ts = feed(p, lambda s: np.array([0.5 * a * s * s, 200.0]), lambda s: 0.0, 40)
    t = ts[-1] + HORIZON_NS
    s = (t - T0) / NS
    r = p.predict(t)
    np.testing.assert_allclose(r.head, [0.5 * a * s * s, 200.0], atol=1e-6)
    assert r.speed_px_s == pytest.approx(a * s)


def test_a_tight_turn_is_followed_within_a_third_of_a_pixel():
    p = Predictor()
    radius, speed = 200.0, 1000.0  # px, px/s: 5 rad/s, a tight turn
    w = speed / radius

    def track(s):
        return np.array([500.0 + radius * math.sin(w * s), 500.0 + radius * (1 - math.cos(w * s))])

    def heading(s):
        return w * s  # the tangent of the circle, wrapping past pi

    ts = feed(p, track, heading, 200)  # 1 s: the heading wraps round
    t = ts[-1] + HORIZON_NS
    r = p.predict(t)
    truth = track((t - T0) / NS)
    lag = np.hypot(*(track((ts[-1] - T0) / NS) - truth))
    assert lag == pytest.approx(18.0, rel=0.01)  # what holding the newest pose would be off by
    assert np.hypot(*(r.head - truth)) < 0.3  # px; a quadratic over 45 ms of a 5 rad/s circle
    assert r.heading == pytest.approx(math.remainder(w * (t - T0) / NS, 2 * math.pi), abs=1e-6)  # a straight line in heading


def test_noisy_poses_predict_far_better_than_the_newest_pose():
    radius, speed = 300.0, 1000.0
    w = speed / radius

    def track(s):
        return np.array([radius * math.sin(w * s), radius * (1 - math.cos(w * s))])

    errors, lags = [], []
    p = Predictor()
    rng = np.random.default_rng(7)
    for i, t in enumerate(times(300)):
        s = (t - T0) / NS
        p.add(t, track(s) + rng.normal(0.0, 0.3, 2), w * s)  # 0.3 px tracking noise
        if i >= 20:
            truth = track((t + HORIZON_NS - T0) / NS)
            errors.append(np.hypot(*(p.predict(t + HORIZON_NS).head - truth)))
            lags.append(np.hypot(*(track(s) - truth)))
    assert np.percentile(errors, 95) < 2.0  # px: 0.4 mm at 0.2 mm/px
    assert np.percentile(errors, 95) < 0.15 * np.percentile(lags, 95)


def test_one_pose_is_held_and_the_horizon_is_capped():
    p = Predictor(max_horizon_s=0.05)
    assert not p.predict(T0) and p.predict(T0).reason == "no pose yet"
    p.add(T0, (10.0, 20.0), 1.0)
    r = p.predict(T0 + HORIZON_NS)
    np.testing.assert_allclose(r.head, [10.0, 20.0])
    assert r.speed_px_s == 0.0 and r.heading == 1.0
    q = Predictor(max_horizon_s=0.05)
    ts = feed(q, lambda s: np.array([1000.0 * s, 0.0]), lambda s: 0.0, 10)
    far = q.predict(ts[-1] + NS)  # a second on: held at the cap (50 ms past the newest pose)
    assert far.head[0] == pytest.approx(1000.0 * ((ts[-1] - T0) / NS + 0.05))
    assert far.horizon_s == pytest.approx(1.0)


def test_old_late_and_bad_poses():
    p = Predictor(window_s=0.02, max_gap_s=0.1)
    ts = feed(p, lambda s: np.array([1000.0 * s, 0.0]), lambda s: 0.0, 20)
    assert len(p) == 5  # 20 ms at 200 fps: the newest and four before it
    assert not p.add(ts[-1], (0.0, 0.0), 0.0)  # not newer
    assert not p.add(ts[-1] + 1, (float("nan"), 0.0), 0.0)
    assert len(p) == 5
    assert p.add(ts[-1] + NS // 2, (3.0, 4.0), 0.5)  # after a gap: the history starts again
    assert len(p) == 1 and p.newest_ns == ts[-1] + NS // 2
    p.reset()
    assert len(p) == 0 and p.newest_ns is None


@pytest.mark.parametrize("kw, match", [
    (dict(window_s=0.0), "window_s"), (dict(degree=4), "degree"), (dict(degree=1.5), "degree"),
    (dict(max_horizon_s=-1.0), "max_horizon_s"), (dict(max_gap_s=0.0), "max_gap_s"),
])
def test_settings_are_checked(kw, match):
    with pytest.raises(ValueError, match=match):
        Predictor(**kw)


def test_acceleration_is_followed_half_the_window_then_the_velocity_reached_goes_on():
    p = Predictor(degree=2, window_s=0.045)  # the second-order term for 22.5 ms past the newest pose
    a = 4000.0  # px/s^2 from rest: a burst start
    ts = feed(p, lambda s: np.array([0.5 * a * s * s, 200.0]), lambda s: 0.0, 40)
    s_n = (ts[-1] - T0) / NS
    bend = s_n + 0.0225
    r = p.predict(ts[-1] + 40_000_000)  # 40 ms on
    np.testing.assert_allclose(r.head, [0.5 * a * bend * bend + a * bend * 0.0175, 200.0], atol=1e-6)
    assert r.speed_px_s == pytest.approx(a * bend)
    assert r.horizon_s == pytest.approx(0.04)
    near = p.predict(ts[-1] + 10_000_000)  # within the 22.5 ms: the quadratic itself
    assert near.head[0] == pytest.approx(0.5 * a * (s_n + 0.01) ** 2)
    q = Predictor(degree=2, accel_horizon_s=0.1)  # followed as far as asked
    feed(q, lambda s: np.array([0.5 * a * s * s, 200.0]), lambda s: 0.0, 40)
    assert q.predict(ts[-1] + 40_000_000).head[0] == pytest.approx(0.5 * a * (s_n + 0.04) ** 2)


def test_poses_below_min_confidence_are_not_fitted():
    p = Predictor(min_confidence=0.5)
    v = np.array([1000.0, 0.0])
    for i, t in enumerate(times(30)):
        s = (t - T0) / NS
        if i % 5 == 3:  # a reflection taken for the fish, at low confidence
            assert not p.add(t, (400.0, 300.0), 2.0, confidence=0.2)
        else:
            assert p.add(t, v * s, 0.0, confidence=0.9)
    assert p.gated == 6
    t = times(30)[-1] + HORIZON_NS
    np.testing.assert_allclose(p.predict(t).head, v * ((t - T0) / NS), atol=1e-6)
    assert p.predict(t).heading == pytest.approx(0.0)
