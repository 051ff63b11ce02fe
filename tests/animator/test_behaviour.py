"""animator.behaviour: scripted live-fish trajectories drive the virtual fish."""

import math

import numpy as np
import pytest

from animator.behaviour import Animator, BehaviourError
from animator.config import AnimatorConfig
from rig.config import FishConfig
from rig.poses import Pose

FISH = FishConfig(length_mm=40.0)
RATE = 120.0
T0 = 5_000_000_000


def cfg(**kw):
    # camera pixels are tank mm; the glass runs along tank x through the origin, the tank below it
    base = dict(mm_per_px=1.0, origin_x_px=0.0, origin_y_px=0.0, glass_x_mm=0.0, glass_y_mm=0.0, glass_angle_rad=0.0)
    base.update(kw)
    return AnimatorConfig(**base)


def pose_at(x_along, dist, confidence=1.0):
    head = np.array([x_along, dist], float)
    return Pose(found=True, confidence=confidence, head=head, tail=head + [0.0, 40.0], heading=-math.pi / 2,
                midline=np.zeros((21, 2)), bones=np.zeros(8), length=40.0, area=200.0)


def drive(anim, live, seconds, rate=RATE, t_start=0.0):
    """Run the animator at ``rate``; ``live(t)`` gives (x_along, dist), a Pose, or None (no pose). Each
    result is the stimulus with the virtual fish's course in place of its body's position and heading,
    the stimulus itself under ``body``."""
    out = []
    for i in range(int(seconds * rate)):
        t = t_start + i / rate
        t_ns = T0 + int(round(t * 1e9))
        p = live(t) if live else None
        if isinstance(p, tuple):
            p = pose_at(*p)
        if p is not None:
            anim.on_pose(p, t_ns)
        s = anim.stimulus(t_ns)
        # the course: the stimulus less the beat's yaw and recoil (the limits hold for the course)
        out.append({**s, "x_mm": anim.x_mm, "depth_mm": anim.depth_mm, "heading": anim.heading, "body": s})
    return out


def arrays(stims):
    return {k: np.array([s[k] for s in stims]) for k in ("x_mm", "y_mm", "depth_mm", "heading")}


def assert_within_limits(stims, c, rate=RATE):
    a = arrays(stims)
    step = np.hypot(np.diff(a["x_mm"]), np.diff(a["depth_mm"]))
    assert step.max() <= c.max_speed_bl_s * FISH.length_mm / rate * 1.001 + 1e-9
    dh = np.abs(np.angle(np.exp(1j * np.diff(a["heading"]))))
    assert dh.max() <= c.max_turn_rate_rad_s / rate * 1.001 + 1e-9
    lim = 0.5 * c.screen_width_mm - c.margin_mm
    assert np.abs(a["x_mm"]).max() <= lim + 1e-9
    assert a["depth_mm"].min() >= c.min_depth_mm - 1e-9 and a["depth_mm"].max() <= c.max_depth_mm + 1e-9
    for s in stims:
        assert len(s["bends"]) == FISH.n_bones - 1 and all(math.isfinite(b) for b in s["bends"])


def test_approach_goes_to_the_point_nearest_the_live_fish():
    c = cfg(behaviour="approach")
    a = Animator(c, FISH)
    stims = drive(a, lambda t: (120.0, 60.0), 6.0)
    assert_within_limits(stims, c)
    end = stims[-1]
    assert end["behaviour"] == "approach"
    assert abs(end["x_mm"] - 120.0) < 5.0 and end["depth_mm"] == pytest.approx(c.min_depth_mm, abs=1.0)
    assert end["y_mm"] == c.swim_y_mm


def test_follow_matches_the_live_fish_along_the_glass():
    c = cfg(behaviour="follow")
    a = Animator(c, FISH)
    live = lambda t: (-150.0 + 30.0 * t, 80.0)  # 30 mm/s along the glass
    stims = drive(a, live, 10.0)
    assert_within_limits(stims, c)
    x = arrays(stims)["x_mm"]
    t = np.arange(x.size) / RATE
    late = t > 3.0
    assert np.abs(x[late] - (-150.0 + 30.0 * t[late])).max() < 25.0
    assert np.abs(arrays(stims)["depth_mm"][late] - c.cruise_depth_mm).max() < 5.0


def test_court_approaches_then_displays_broadside_with_stronger_motion():
    c = cfg(behaviour="court")
    a = Animator(c, FISH)
    stims = drive(a, lambda t: (50.0, 40.0), 12.0)
    assert_within_limits(stims, c)
    arr = arrays(stims)
    late = slice(int(5 * RATE), None)
    x = arr["x_mm"][late]
    assert x.min() > 50.0 - c.court_span_mm - c.arrive_mm - 5 and x.max() < 50.0 + c.court_span_mm + c.arrive_mm + 5
    assert x.max() - x.min() > c.court_span_mm  # back and forth
    broadside = np.minimum(np.abs(np.sin(arr["heading"][late])), 1.0) < 0.35
    assert broadside.mean() > 0.55  # the rest is the U-turns at the ends (turn-rate limit)
    assert np.abs(arr["depth_mm"][late] - c.min_depth_mm).max() < c.arrive_mm
    # stronger display motion than plain cruising at the same speed
    court_amp = np.abs(np.array([s["bends"] for s in stims[late]])).max()
    b = Animator(cfg(behaviour="cruise", cruise_depth_mm=c.min_depth_mm), FISH)
    cruise = drive(b, None, 12.0)
    cruise_amp = np.abs(np.array([s["bends"] for s in cruise[late]])).max()
    assert court_amp > 1.2 * cruise_amp


def test_avoid_keeps_away_from_the_live_fish():
    c = cfg(behaviour="avoid")
    a = Animator(c, FISH)
    live = lambda t: (0.0 if t < 4 else 150.0, 30.0)
    stims = drive(a, live, 10.0)
    assert_within_limits(stims, c)
    arr = arrays(stims)
    assert abs(arr["x_mm"][int(3.5 * RATE)]) >= c.avoid_distance_mm - 5
    assert abs(arr["x_mm"][-1] - 150.0) >= c.avoid_distance_mm - 5
    assert arr["depth_mm"][-1] == pytest.approx(c.max_depth_mm, abs=2.0)


def test_cruise_swims_back_and_forth():
    c = cfg(behaviour="cruise")
    a = Animator(c, FISH)
    stims = drive(a, None, 30.0)
    assert_within_limits(stims, c)
    x = arrays(stims)["x_mm"]
    lim = 0.5 * c.screen_width_mm - c.margin_mm
    assert x.max() > lim - c.arrive_mm - 5 and x.min() < -lim + c.arrive_mm + 5
    turns = np.sum(np.diff(np.sign(np.diff(x[:: int(RATE // 4)]))) != 0)
    assert turns >= 2


def test_static_and_hover():
    c = cfg(behaviour="static")
    a = Animator(c, FISH)
    stims = drive(a, lambda t: (100.0, 30.0), 1.0)
    assert all(s["bends"] == [0.0] * 7 for s in stims)
    assert len({(s["x_mm"], s["depth_mm"]) for s in stims}) == 1
    c = cfg(behaviour="cruise")
    a = Animator(c, FISH)
    drive(a, None, 2.0)
    a.set_behaviour("hover")
    stims = drive(a, None, 3.0, t_start=2.0)
    assert_within_limits(stims, c)
    x = arrays(stims)["x_mm"]
    assert abs(x[-1] - x[-2]) < 1e-9  # stopped
    assert np.abs(np.array([s["bends"] for s in stims[-120:]])).max() < 0.15


def test_lost_or_unsure_live_fish_carries_on_smoothly():
    c = cfg(behaviour="follow", min_confidence=0.5)
    a = Animator(c, FISH)

    def live(t):
        if t < 2.0:
            return (50.0 + 10 * t, 60.0)
        if t < 3.0:
            return Pose.lost("occluded")
        if t < 4.0:
            return pose_at(-200.0, 60.0, confidence=0.2)  # a wild, low-confidence jump: ignored
        return None

    stims = drive(a, live, 6.0)
    assert_within_limits(stims, c)
    assert abs(stims[-1]["x_mm"] - 70.0) < 10.0  # still at the last confident position


def test_rules_switch_behaviour_on_distance_and_loss():
    c = cfg(rules=True, near_mm=60.0, near_behaviour="court", far_behaviour="approach", lost_behaviour="hover", lost_after_s=0.5)
    a = Animator(c, FISH)

    def live(t):
        if t < 0.3:
            return None
        if t < 1.0:
            return (0.0, 200.0)
        if t < 2.0:
            return (0.0, 20.0)
        return None

    stims = drive(a, live, 3.0)
    names = [s["behaviour"] for s in stims]
    assert names[0] == "hover"  # nobody seen yet: lost
    assert names[int(0.5 * RATE)] == "approach"
    assert names[int(1.8 * RATE)] == "court"
    assert names[-1] == "hover"
    assert_within_limits(stims, c)
    a.set_behaviour("cruise")  # a manual switch turns the rules off
    assert not a.rules and a.behaviour == "cruise"
    a.set_behaviour("auto")
    assert a.rules


def test_set_behaviour_errors():
    a = Animator(cfg(), FISH)
    with pytest.raises(BehaviourError, match="unknown behaviour 'dance'"):
        a.set_behaviour("dance")
    with pytest.raises(BehaviourError, match="playback_session"):
        a.set_behaviour("playback")
    assert a.behaviour == "cruise"


def test_pose_mapping_uses_the_calibration():
    c = cfg(mm_per_px=0.5, origin_x_px=100.0, origin_y_px=0.0, glass_x_mm=10.0, glass_y_mm=-20.0)
    a = Animator(c, FISH)
    a.on_pose(pose_at(300.0, 60.0), T0)  # tank (100, 30): 90 along the glass, 50 in front of it
    assert (a.live.x_mm, a.live.distance_mm) == pytest.approx((90.0, 50.0))


def test_motion_file_from_config(tmp_path):
    from rig.motion import motion_from_wave, save_motion
    from rig import body

    p = save_motion(tmp_path / "m.json", motion_from_wave(body.StandingWave(freq_hz=5.0)).raw)
    a = Animator(cfg(motion_file=str(p)), FISH)
    assert a.motion.freq_hz == 5.0 and a.motion.model == "standing"


def scenario(rate):
    """Switches of behaviour, a live fish that jumps, vanishes and comes back; bends (T, N-1)."""
    c = cfg(behaviour="cruise")
    a = Animator(c, FISH)
    out = []

    def live(t):
        if t < 3.0:
            return (100.0, 30.0)
        if t < 4.0:
            return None
        return (-150.0, 100.0)  # reappears far away

    switches = {1.0: "approach", 2.0: "court", 3.5: "avoid", 4.5: "follow", 5.5: "hover", 6.5: "cruise"}
    for i in range(int(7.5 * rate)):
        t = i / rate
        for ts, name in switches.items():
            if abs(t - ts) < 0.5 / rate:
                a.set_behaviour(name)
        p = live(t)
        t_ns = T0 + int(round(t * 1e9))
        if p is not None:
            a.on_pose(pose_at(*p), t_ns)
        out.append(a.stimulus(t_ns)["bends"])
    return np.array(out)


def test_bends_stay_continuous_through_switches_and_jumps():
    steps = {rate: np.abs(np.diff(scenario(rate), axis=0)).max() for rate in (120.0, 240.0)}
    # a jump would not shrink with the frame interval; continuous bends halve their largest step
    assert steps[240.0] < 0.6 * steps[120.0]
    # and no step beyond what the fastest, strongest steady beat (max speed, court gain) implies
    c = cfg()
    gen = Animator(c, FISH).generator
    t = np.arange(0, 2.0, 1 / 120.0)
    steady = np.array([gen.bends(tt, c.max_speed_bl_s, 0.0, c.court_amplitude) for tt in t])
    assert steps[120.0] <= 1.1 * np.abs(np.diff(steady, axis=0)).max()
