"""animator.fit: learning both motion models from poses built from rig.body wave models."""

import math

import numpy as np
import pytest

from animator import fit
from animator.config import AnimatorConfig
from rig import body
from rig.motion import MotionFile
from tests.animator.helpers import table_from_poses, wave_poses


def truth_grid(wave, n=256):
    """One beat of the truth's lateral at the 21 body positions, shape (n, 21)."""
    return np.array([wave.lateral(fit.X, i / n / wave.freq_hz) for i in range(n)])


WAVES = {
    "standing": body.StandingWave(coeffs=(0.0, -0.02, 0.0, 0.12), freq_hz=3.0),
    "travelling": body.TravellingWave(amp_coeffs=(0.02, -0.08, 0.16), wavelength=1.0, freq_hz=2.5, r=1.0),
    "mixed": body.TravellingWave(amp_coeffs=(0.01, 0.0, 0.09), wavelength=0.8, freq_hz=6.0, r=0.5),
}


@pytest.mark.parametrize("name, fps, noise", [("standing", 100, 0.3), ("travelling", 100, 0.3), ("mixed", 250, 0.5)])
def test_learns_frequency_envelope_and_travelling_index(name, fps, noise):
    wave = WAVES[name]
    table = table_from_poses(wave_poses(wave, seconds=4.0, fps=fps, noise_px=noise, seed=3, speed_bl_s=1.2, facing=2.0))
    res = fit.learn(table, AnimatorConfig())
    assert res, res.reason
    m = res.motion
    assert abs(m["freq_hz"] - wave.freq_hz) / wave.freq_hz < 0.02
    grid = truth_grid(wave)
    learned = MotionFile(m)
    assert np.abs(learned.envelope() - np.abs(grid).max(axis=0)).max() < 0.05
    ti_truth = body.travelling_index(grid)
    f = m["fit"]
    if name == "standing":
        assert ti_truth < 1e-9
        assert f["travelling_index"] < 0.1 and f["travelling_index_travelling"] < 0.1
        assert f["r2_standing"] > 0.95
    else:
        assert m["model"] == "travelling"
        assert f["r2_travelling"] > f["r2_standing"]
        assert abs(f["travelling_index_travelling"] - ti_truth) < 0.1
        assert abs(f["travelling_index"] - ti_truth) < 0.1
    assert f["r2_travelling"] > 0.95
    # the stride: 1.2 body lengths/s swum at f beats/s
    assert m["parameters"]["stride_bl"] == pytest.approx(1.2 / wave.freq_hz, rel=0.03)


def test_two_runs_with_a_turn_and_gaps():
    wave = WAVES["travelling"]
    a = wave_poses(wave, seconds=3.0, fps=100, facing=0.0, start=(100.0, 300.0), lost={120, 121})
    b = wave_poses(wave, seconds=3.0, fps=100, facing=1.8, start=(400.0, 300.0))
    rows = a + [(len(a) + f, 3.0 + t, p) for f, t, p in b]
    res = fit.learn(table_from_poses(rows), AnimatorConfig())
    assert res, res.reason
    # the gap at frames 120-121 splits the first leg; the turn at frame 300 ends it
    runs = [(r.start, r.stop) for r in res.data.runs]
    assert len(runs) == 3 and runs[0] == (0, 120) and runs[1][0] == 122 and runs[2][1] == 600
    # the one-beat heading smoothing blurs the turn by up to a beat (40 frames)
    assert abs(runs[1][1] - 300) <= 40 and abs(runs[2][0] - 300) <= 40
    assert abs(res.motion["freq_hz"] - 2.5) / 2.5 < 0.02


@pytest.mark.parametrize("body_frame, turn_rate", [("local", 0.1), ("run", 0.0)])
def test_body_frames(body_frame, turn_rate):
    # the local frame follows a slowly curving path; one frame per run needs a straight one
    wave = WAVES["travelling"]
    rows = wave_poses(wave, seconds=4.0, fps=100, facing=0.5, turn_rate=turn_rate, noise_px=0.2)
    res = fit.learn(table_from_poses(rows), AnimatorConfig(body_frame=body_frame))
    assert res, res.reason
    assert abs(res.motion["freq_hz"] - 2.5) / 2.5 < 0.02
    grid = truth_grid(wave)
    assert np.abs(MotionFile(res.motion).envelope() - np.abs(grid).max(axis=0)).max() < 0.05
    assert abs(res.motion["fit"]["travelling_index_travelling"] - body.travelling_index(grid)) < 0.1


def test_generator_choice_and_fixed_degree():
    table = table_from_poses(wave_poses(WAVES["travelling"], seconds=3.0, fps=100))
    res = fit.learn(table, AnimatorConfig(generator="standing", degree=3))
    assert res.motion["model"] == "standing"
    assert res.motion["parameters"]["standing"]["degree"] == 3
    assert list(res.cv["travelling"]) == [3]
    np.testing.assert_allclose(res.motion["table"]["lateral"], np.round(res.tables["standing"], 7))


@pytest.mark.parametrize("rows, reason", [
    (lambda: wave_poses(WAVES["standing"], seconds=0.05, fps=100), "only 5 frames"),
    (lambda: wave_poses(body.StandingWave(coeffs=(0.0,), freq_hz=3.0), seconds=2.0, fps=100), "no tail beats"),
    (lambda: wave_poses(WAVES["standing"], seconds=2.0, fps=100, lost=set(range(195))), "confident pose"),
])
def test_failures_say_why(rows, reason):
    res = fit.learn(table_from_poses(rows()), AnimatorConfig())
    assert not res
    assert reason in res.reason


def test_outgoing_weight_ramps_through_the_averaged_polynomial():
    w = 0.2
    phi = np.array([0.0, 0.1, w, 0.5 * math.pi - w, 0.5 * math.pi, 0.5 * math.pi + w, math.pi - w, math.pi - 1e-9])
    np.testing.assert_allclose(fit.outgoing_weight(phi, w), [0.5, 0.75, 1.0, 1.0, 0.5, 0.0, 0.0, 0.5], atol=1e-8)
    np.testing.assert_array_equal(fit.outgoing_weight(np.array([0.1, 1.6]), 0.0), [1.0, 0.0])


def test_standing_table_is_exact_for_a_standing_wave():
    coeffs = np.array([0.0, 0.01, 0.0, 0.08])
    sp = {"outgoing": coeffs, "returning": coeffs, "averaged": coeffs}
    tab = fit.standing_table(sp, 16, 0.08, mode="averaged")
    phi = 2 * math.pi * np.arange(16) / 16
    np.testing.assert_allclose(tab, np.sin(phi)[:, None] * fit.polyval(coeffs), atol=1e-12)
    with pytest.raises(ValueError, match="mode"):
        fit.standing_table(sp, 16, 0.08, mode="other")
    with pytest.raises(ValueError, match="means and counts"):
        fit.standing_table(sp, 16, 0.08, mode="mean")


def test_complex_mode_fit_is_exact_without_noise():
    a, b = np.array([0.01, 0.02, -0.03]), np.array([0.0, -0.01, 0.09])
    phase = np.linspace(0, 6 * math.pi, 200)
    lat = np.cos(phase)[:, None] * fit.polyval(a) + np.sin(phase)[:, None] * fit.polyval(b)
    p = fit.fit_travelling(lat, phase, 2)
    np.testing.assert_allclose(p["a"], a, atol=1e-10)
    np.testing.assert_allclose(p["b"], b, atol=1e-10)
    assert fit.r_squared(lat, fit.predict(fit.travelling_table(p, 64), phase)) > 1 - 1e-6


def test_phase_means_and_fill():
    phase = 2 * math.pi * np.array([0.0, 0.0, 0.5])
    lat = np.stack([np.full(21, 1.0), np.full(21, 3.0), np.full(21, -1.0)])
    means, counts = fit.phase_means(lat, phase, 4, width=0.2)
    np.testing.assert_allclose(means[0], 2.0)
    np.testing.assert_allclose(means[2], -1.0)
    assert np.isnan(means[1]).all() and counts[1] == 0
    filled = fit.fill_periodic(means)
    np.testing.assert_allclose(filled[1], 0.5)
    np.testing.assert_allclose(filled[3], 0.5)


def test_a_rest_with_pose_noise_adds_no_beats():
    # 2 s swimming, then 4 s resting (no beat, the fish still) with the same pose noise
    swim = wave_poses(WAVES["travelling"], seconds=2.0, fps=100, noise_px=0.5, seed=1)
    rest = wave_poses(body.StandingWave(coeffs=(0.0,), freq_hz=2.5), seconds=4.0, fps=100, noise_px=0.5, seed=2,
                      speed_bl_s=0.0, facing=0.3, start=tuple(swim[-1][2].head))
    rows = swim + [(200 + f, 2.0 + t, p) for f, t, p in rest]
    res = fit.learn(table_from_poses(rows), AnimatorConfig())
    assert res, res.reason
    assert res.data.t.max() < 2.0  # no curve from the rest
    assert abs(res.motion["freq_hz"] - 2.5) / 2.5 < 0.02


@pytest.mark.parametrize("turn_amp", [0.0, 0.3])
def test_rough_frequency_ignores_slow_turns(turn_amp):
    t = np.arange(0, 6, 0.01)
    rng = np.random.default_rng(4)
    # a beat growing toward the tail plus a turn's uniform C-bend, three times the tail's beat
    beat = np.sin(2 * math.pi * 4.0 * t)[:, None] * np.array([0.02, 0.05, 0.1])
    turn = (turn_amp * np.sin(2 * math.pi * 0.7 * t))[:, None]
    bends = beat + turn + rng.normal(0, 0.02, (t.size, 3))
    bones = np.concatenate([np.zeros((t.size, 1)), np.cumsum(bends, axis=1)], axis=1)
    assert abs(fit.rough_frequency(t, bones, np.ones(t.size, bool)) - 4.0) < 0.1
    assert math.isnan(fit.rough_frequency(t, np.zeros((t.size, 4)), np.ones(t.size, bool)))
