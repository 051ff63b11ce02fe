"""animator.fit: learning both motion models from poses built from rig.body wave models."""


import numpy as np
import pytest

from animator import fit
from animator.config import AnimatorConfig
from animator.models import BODY_X
from rig import body
from rig.motion import MotionFile
from tests.animator.helpers import table_from_poses, wave_poses


def truth_grid(wave, n=256):
    """One beat of the truth's lateral at the 21 body positions, shape (n, 21)."""
    return np.array([wave.lateral(BODY_X, i / n / wave.freq_hz) for i in range(n)])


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
    # one amplitude, one speed: no slope in amplitude, the constant stride
    sa = m["parameters"]["stride_amplitude"]
    assert sa["s0_bl"] == pytest.approx(m["parameters"]["stride_bl"], rel=1e-9) and sa["beats"] == res.data.beat_freq_hz.size
    assert not sa["sloped"] and sa["s1_bl_per_bl"] == 0.0 and sa["why"]


def test_every_stretch_is_used_gaps_split_it_turns_do_not():
    wave = WAVES["travelling"]
    # 3.2 s (8 beats) straight with a gap, then 3 s turning at 1.5 rad/s (a quarter turn in a second)
    a = wave_poses(wave, seconds=3.2, fps=100, facing=0.0, start=(100.0, 300.0), lost=set(range(200, 210)))
    b = wave_poses(wave, seconds=3.0, fps=100, facing=0.0, start=tuple(a[-1][2].head + [1.2, 0.0]), turn_rate=1.5)
    rows = a + [(len(a) + f, 3.2 + t, p) for f, t, p in b]
    res = fit.learn(table_from_poses(rows), AnimatorConfig())
    assert res, res.reason
    # the gap splits the clip in two stretches; the turn from frame 320 does not split the second
    assert len(res.data.stretches) == 2
    (a0, b0), (a1, b1) = res.data.stretches
    assert b0 <= 200 and a1 >= 210 and a1 < 320 < b1 and res.data.n_beats >= 9
    assert res.data.turning.any()
    assert abs(res.motion["freq_hz"] - 2.5) / 2.5 < 0.01
    assert res.motion["fit"]["r2_travelling"] > 0.95


@pytest.mark.parametrize("turn_rate", [0.0, 0.5, 2.0])
def test_a_circling_fish(turn_rate):
    # the frame follows a curving course: the beat comes out as on a straight one
    wave = WAVES["travelling"]
    rows = wave_poses(wave, seconds=4.0, fps=100, facing=0.5, turn_rate=turn_rate, noise_px=0.2)
    res = fit.learn(table_from_poses(rows), AnimatorConfig())
    assert res, res.reason
    assert abs(res.motion["freq_hz"] - 2.5) / 2.5 < 0.01
    grid = truth_grid(wave)
    assert np.abs(MotionFile(res.motion).envelope() - np.abs(grid).max(axis=0)).max() < 0.02
    assert abs(res.motion["fit"]["travelling_index_travelling"] - body.travelling_index(grid)) < 0.1
    assert res.motion["fit"]["r2_travelling"] > 0.98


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
