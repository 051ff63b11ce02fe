"""The stride's dependence on the tail-beat amplitude: fitted from per-beat values (animator.extract),
stored in the motion file (animator.fit) and swum by the virtual fish (animator.generator, animator.animate)."""

import numpy as np
import pytest

from animator.animate import animate, motion_speed_bl_s
from animator.config import AnimatorConfig
from animator.stride import STRIDE_MIN_BEATS, stride_fit
from animator.generator import Generator
from rig import body
from rig.config import FishConfig
from rig.motion import load_motion, motion_from_wave, save_motion

FISH = FishConfig(length_mm=40.0)
FR = body.bone_fractions(8)


def beats(n=20, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(2.0, 6.0, n), rng.uniform(0.06, 0.14, n)


def test_recovers_a_known_line():
    f, a = beats()
    u = f * (0.4 + 2.5 * a)  # stride = 0.4 + 2.5 A
    fit = stride_fit(f, u, a)
    w = f * f
    a_ref = float(w @ a / w.sum())
    assert fit["sloped"] and fit["why"] == "" and fit["beats"] == 20
    assert fit["s1_bl_per_bl"] == pytest.approx(2.5, rel=1e-9)
    assert fit["amplitude_ref_bl"] == pytest.approx(a_ref, rel=1e-12)
    assert fit["s0_bl"] == pytest.approx(0.4 + 2.5 * a_ref, rel=1e-9)
    assert fit["amplitude_range_bl"] == [pytest.approx(a.min()), pytest.approx(a.max())]
    # s0 is the constant stride's least squares
    assert fit["s0_bl"] == pytest.approx(float(f @ u / (f @ f)), rel=1e-12)


def test_noisy_line_is_kept_noise_without_a_line_is_not():
    f, a = beats(n=60, seed=1)
    rng = np.random.default_rng(2)
    noisy = stride_fit(f, f * (0.4 + 2.5 * a) + rng.normal(0, 0.02, f.size), a)
    assert noisy["sloped"] and noisy["s1_bl_per_bl"] == pytest.approx(2.5, abs=0.25) and noisy["t_value"] > 3
    flat = stride_fit(f, f * 0.7 + rng.normal(0, 0.05, f.size), a)
    assert not flat["sloped"] and flat["s1_bl_per_bl"] == 0.0 and "standard errors" in flat["why"]
    assert flat["s0_bl"] == pytest.approx(0.7, abs=0.01)


def test_falls_back_without_amplitude_spread_or_beats():
    f, _ = beats()
    same = np.full(f.size, 0.1)
    fit = stride_fit(f, f * 0.6, same)
    assert not fit["sloped"] and fit["s1_bl_per_bl"] == 0.0 and fit["s0_bl"] == pytest.approx(0.6)
    assert "spread" in fit["why"]
    f, a = beats(n=STRIDE_MIN_BEATS - 1)
    few = stride_fit(f, f * (0.4 + 2.5 * a), a)
    assert not few["sloped"] and few["s1_bl_per_bl"] == 0.0 and "fewer than" in few["why"]
    none = stride_fit([], [], [])
    assert not none["sloped"] and none["s0_bl"] == 0.0 and none["amplitude_ref_bl"] is None
    # NaN beats are left out
    f, a = beats()
    a[:3] = np.nan
    assert stride_fit(f, f * (0.4 + 2.5 * np.nan_to_num(a)), a)["beats"] == 17


def sloped_motion(amplitude_scale=1.0, s1=2.0):
    """A 4 Hz travelling wave (tail amplitude 0.1 BL x scale) whose stride is 0.5 at A = 0.1, + s1 per BL."""
    m = motion_from_wave(body.TravellingWave(freq_hz=4.0))
    m.raw["table"]["lateral"] = (np.asarray(m.raw["table"]["lateral"]) * amplitude_scale).tolist()
    m.raw["parameters"]["stride_bl"] = 0.5
    m.raw["parameters"]["stride_amplitude"] = {"s0_bl": 0.5, "s1_bl_per_bl": s1, "amplitude_ref_bl": 0.1,
                                               "amplitude_range_bl": [0.05, 0.2], "t_value": 10.0, "beats": 30,
                                               "sloped": True, "why": ""}
    m.raw["fit"] = {"length_px": 100.0, "fps": 100.0, "area_px": 900.0}
    return type(m)(m.raw)


def test_a_larger_amplitude_swims_faster_by_the_fitted_amount():
    small, large = sloped_motion(1.0), sloped_motion(1.3)
    g_small, g_large = Generator(small, FR, AnimatorConfig()), Generator(large, FR, AnimatorConfig())
    assert g_small.tail_amplitude_bl == pytest.approx(0.1, rel=1e-3)
    assert g_large.tail_amplitude_bl == pytest.approx(0.13, rel=1e-3)
    # speed = f (s0 + s1 (A - A_ref)): 4 x 0.5 = 2 BL/s; 4 x (0.5 + 2 x 0.03) = 2.24 BL/s
    assert motion_speed_bl_s(small, g_small) == pytest.approx(2.0, rel=1e-3)
    assert motion_speed_bl_s(large, g_large) == pytest.approx(2.24, rel=1e-3)
    # at its own speed the generator beats at the motion's frequency and amplitude
    assert g_large.targets(motion_speed_bl_s(large, g_large)) == pytest.approx((4.0, 1.0))
    # half the amplitude: a shorter stride (0.5 + 2 x (0.065 - 0.1) = 0.43), held at the learned range's ends
    assert g_large.stride_at(0.5) == pytest.approx(0.43, rel=1e-3)
    assert g_large.stride_at(0.1) == pytest.approx(0.5 + 2.0 * (0.05 - 0.1))
    # the config's stride fixes it: no slope
    assert Generator(large, FR, AnimatorConfig(stride_bl=0.6)).stride_at(0.5) == 0.6
    # and the virtual fish swims it: 2.24 BL/s = 224 px/s at 100 px per body length, against 200 px/s
    for motion, px_s in ((small, 200.0), (large, 224.0)):
        poses = [p for _, _, p in animate(motion, AnimatorConfig(), FISH, seconds=2.0, fps=100.0, seed=1)]
        centre = np.array([p.midline.mean(axis=0) for p in poses])
        assert np.linalg.norm(centre[150] - centre[50]) == pytest.approx(px_s, rel=0.03)


def test_an_old_motion_file_without_the_slope_loads_and_plays(tmp_path):
    m = sloped_motion(1.3)
    del m.raw["parameters"]["stride_amplitude"]
    save_motion(tmp_path / "old.json", m.raw)
    old = load_motion(tmp_path / "old.json")
    g = Generator(old, FR, AnimatorConfig())
    assert g.stride_slope == 0.0 and g.stride_at(0.5) == g.stride_bl == 0.5
    assert motion_speed_bl_s(old, g) == pytest.approx(2.0)
    rows = animate(old, AnimatorConfig(), FISH, seconds=1.0, fps=100.0, seed=2)
    assert len(rows) == 100 and all(np.isfinite(p.midline).all() for _, _, p in rows)
    # a malformed or unsupported entry is read as no slope too
    for bad in ({"sloped": False, "s1_bl_per_bl": 3.0, "amplitude_ref_bl": 0.1, "amplitude_range_bl": [0.0, 1.0]},
                {"sloped": True, "s1_bl_per_bl": "x"}, "nonsense"):
        m.raw["parameters"]["stride_amplitude"] = bad
        assert Generator(type(m)(m.raw), FR, AnimatorConfig()).stride_slope == 0.0


def test_learn_finds_the_slope_of_stretches_swum_at_different_amplitudes():
    from animator import fit
    from tests.animator.helpers import table_from_poses, wave_poses

    rows, t0, start = [], 0.0, (100.0, 300.0)
    # four straight stretches at 3 Hz, tail amplitude 0.1 k BL, stride 0.4 + 2 (A - 0.1) BL per beat
    for k in (0.7, 1.0, 1.3, 0.85):
        wave = body.TravellingWave(amp_coeffs=tuple(k * c for c in (0.02, -0.08, 0.16)), freq_hz=3.0)
        speed = 3.0 * (0.4 + 2.0 * (0.1 * k - 0.1))
        seg = wave_poses(wave, seconds=2.0, fps=100, facing=0.0, start=start, speed_bl_s=speed)
        rows += [(len(rows) + f, t0 + t, p) for f, t, p in seg]
        t0, start = t0 + 2.0, tuple(seg[-1][2].head + [speed, 0.0])
    res = fit.learn(table_from_poses(rows), AnimatorConfig())
    assert res, res.reason
    sa = res.motion["parameters"]["stride_amplitude"]
    assert sa["sloped"] and sa["s1_bl_per_bl"] == pytest.approx(2.0, rel=0.05)
    assert sa["s0_bl"] == pytest.approx(0.4 + 2.0 * (sa["amplitude_ref_bl"] - 0.1), rel=0.02)
    assert sa["amplitude_range_bl"][0] == pytest.approx(0.07, abs=0.003)
    assert sa["amplitude_range_bl"][1] == pytest.approx(0.13, abs=0.003)
