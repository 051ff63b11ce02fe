"""Body-wave models and the seeded swim path (sim.swim)."""

import dataclasses
import math

import numpy as np
import pytest

from sim.config import SimConfig
from sim.swim import PAUSE, REST, RUN, TURN, DriftPath, SwimPath, Tank, make_wave, wave_travelling_index


@pytest.mark.parametrize("wave", ["standing", "travelling"])
@pytest.mark.parametrize("amplitude", [0.05, 0.12])
def test_wave_tail_amplitude_is_the_configured_one(wave, amplitude):
    m = make_wave(SimConfig(wave=wave, amplitude=amplitude, freq_hz=2.0))
    t = np.linspace(0, 1.0, 2001)  # two beats
    tail = np.array([m.lateral(np.array([1.0]), ti)[0] for ti in t])
    assert np.abs(tail).max() == pytest.approx(amplitude, rel=1e-3)
    assert m.freq_hz == 2.0


def test_standing_wave_has_travelling_index_zero_and_travelling_wave_near_r():
    assert wave_travelling_index(make_wave(SimConfig(wave="standing"))) == pytest.approx(0.0, abs=1e-6)
    ti = wave_travelling_index(make_wave(SimConfig(wave="travelling", travelling_r=1.0)))
    assert 0.5 < ti <= 1.0  # below r: the envelope A(x) is far from uniform
    low = wave_travelling_index(make_wave(SimConfig(wave="travelling", travelling_r=0.2)))
    assert low < ti


def test_zero_amplitude_wave_has_index_zero():
    assert wave_travelling_index(make_wave(SimConfig(amplitude=0.0))) == 0.0


def test_bad_wave_name():
    with pytest.raises(ValueError, match="wave"):
        make_wave(SimConfig(wave="sideways"))


def tank():
    return Tank.for_frame(1280, 1024, 0.05)


def test_tank_for_frame_is_inset_by_the_margin():
    t = Tank.for_frame(200, 100, 0.1)
    assert t.as_list() == pytest.approx([19.5, 9.5, 179.5, 89.5])


def test_state_is_independent_of_query_order():
    sim = SimConfig(fish_length_px=200.0)
    a, b = SwimPath(sim, tank(), seed=5), SwimPath(sim, tank(), seed=5)
    times = [0.0, 0.013, 3.7, 12.345, 1.0, 25.0]
    forward = [a.state_at(t) for t in times]
    backward = [b.state_at(t) for t in times[::-1]][::-1]
    assert forward == backward


def test_seeds_give_different_paths():
    s1 = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=1).state_at(5.0)
    s2 = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=2).state_at(5.0)
    assert (s1.x, s1.y) != (s2.x, s2.y)


def test_path_has_runs_turns_pauses_and_the_long_rest():
    sim = SimConfig(fish_length_px=200.0)
    path = SwimPath(sim, tank(), seed=3)
    modes = path.modes(0.0, 30.0)
    counts = np.bincount(modes, minlength=4)
    assert counts[RUN] > 0 and counts[TURN] > 0 and counts[PAUSE] > 0
    # the long rest: from rest_at_s for rest_s, standing still by its end
    rest = np.flatnonzero(modes == REST) * 0.01
    assert rest[0] == pytest.approx(sim.rest_at_s, abs=0.5)
    assert rest[-1] - rest[0] == pytest.approx(sim.rest_s, abs=0.05)
    late = path.state_at(rest[-1] - 0.05)
    assert late.speed < 1e-3 * sim.fish_length_px and late.activity < 1e-3
    assert path.n_turns > 5


def test_fish_stays_in_the_tank_and_turns_at_walls():
    sim = SimConfig(fish_length_px=80.0)
    t = Tank.for_frame(480, 360, 0.05)
    path = SwimPath(sim, t, seed=7)
    for time_s in np.arange(0, 60, 0.05):
        s = path.state_at(time_s)
        for frac in (0.35, -0.65):  # snout and tail tip of the straight fish
            x = s.x + frac * sim.fish_length_px * math.cos(s.heading)
            y = s.y + frac * sim.fish_length_px * math.sin(s.heading)
            assert t.x0 <= x <= t.x1 and t.y0 <= y <= t.y1
    assert path.n_wall_turns > 0


def test_speed_follows_the_config():
    sim = SimConfig(fish_length_px=200.0, rest_at_s=-1.0, pause_rate_hz=0.0)
    path = SwimPath(sim, tank(), seed=2)
    speeds = np.array([path.state_at(t).speed for t in np.arange(0, 20, 0.05)])
    mean_bl_s = speeds.mean() / sim.fish_length_px
    assert 0.5 * sim.swim_speed < mean_bl_s < 1.3 * sim.swim_speed


def test_no_rest_when_disabled():
    path = SwimPath(SimConfig(fish_length_px=200.0, rest_at_s=-1.0), tank(), seed=3)
    assert REST not in set(path.modes(0.0, 20.0).tolist())


def test_times_before_zero_give_the_start_and_bad_times_raise():
    path = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=1)
    assert path.state_at(-1.0).x == path.state_at(0.0).x
    with pytest.raises(ValueError, match="t_s"):
        path.state_at(float("nan"))


def test_fish_too_long_for_the_tank():
    with pytest.raises(ValueError, match="too long"):
        SwimPath(SimConfig(fish_length_px=300.0), Tank.for_frame(320, 256, 0.05), seed=1)


def test_drift_path_stays_inside():
    t = tank()
    d = DriftPath(t, radius=40.0, seed=3)
    for time_s in np.linspace(0, 3600, 500):
        x, y, _ = d.at(time_s)
        assert t.x0 + 40 <= x <= t.x1 - 40 and t.y0 + 40 <= y <= t.y1 - 40
    assert d.at(12.5) == d.at(12.5)


def test_shifted_state():
    s = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=1).state_at(1.0)
    m = s.shifted(0.25, -0.5)
    assert (m.x - s.x, m.y - s.y) == pytest.approx((0.25, -0.5))
    assert dataclasses.replace(m, x=s.x, y=s.y) == s


def test_long_runs_keep_bounded_memory_and_replay_forgotten_times(monkeypatch):
    monkeypatch.setattr(SwimPath, "KEEP_CHUNKS", 3)
    path = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=9)
    early = path.state_at(1.234)
    late = path.state_at(20.5)
    assert len(path._chunks) <= 3
    assert path.state_at(1.234) == early  # recomputed from the seed
    fresh = SwimPath(SimConfig(fish_length_px=200.0), tank(), seed=9)
    assert fresh.state_at(20.5) == late
    assert len(path.modes(0.0, 25.0)) == 2501
