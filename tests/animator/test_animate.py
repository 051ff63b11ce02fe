"""animator.animate and vfish animate: the virtual fish as poses, scored like its source."""

import json
import math

import numpy as np
import pytest

from animator.animate import animate, source_scale
from animator.cli import animate_main
from animator.config import AnimatorConfig
from animator.score import compare, score_poses, within_targets
from rig import body
from rig.config import FishConfig
from rig.motion import motion_from_wave, save_motion
from rig.poses import read_poses
from tests.animator.helpers import table_from_poses

FISH = FishConfig(length_mm=40.0)


def learned_like(wave, length_px=100.0, stride=0.5, fps=100.0):
    m = motion_from_wave(wave)
    m.raw["parameters"]["stride_bl"] = stride
    m.raw["fit"] = {"length_px": length_px, "fps": fps, "area_px": 900.0}
    return m


def test_poses_are_at_the_source_scale_and_speed():
    m = learned_like(body.TravellingWave(freq_hz=4.0))
    assert source_scale(m, 40.0) == 2.5
    rows = animate(m, AnimatorConfig(), FISH, seconds=2.0, fps=100.0, behaviour="cruise", seed=1)
    assert len(rows) == 200 and [f for f, _, _ in rows[:3]] == [0, 1, 2]
    poses = [p for _, _, p in rows]
    lengths = [body.cumulative_arc_length(p.midline)[-1] for p in poses]
    np.testing.assert_allclose(lengths, 100.0, rtol=0.02)
    assert all(p.area == 900.0 and p.midline.shape == (21, 2) and p.bones.shape == (8,) for p in poses)
    # speed = stride x frequency: 0.5 BL x 4 Hz = 2 BL/s = 200 px/s at this scale
    centre = np.array([p.midline.mean(axis=0) for p in poses])
    travelled = np.linalg.norm(centre[150] - centre[50])
    assert travelled == pytest.approx(200.0, rel=0.1)


def test_seed_sets_the_start():
    m = learned_like(body.TravellingWave(freq_hz=4.0))
    a = animate(m, AnimatorConfig(), FISH, 0.1, 100.0, seed=1)
    b = animate(m, AnimatorConfig(), FISH, 0.1, 100.0, seed=1)
    c = animate(m, AnimatorConfig(), FISH, 0.1, 100.0, seed=2)
    np.testing.assert_array_equal(a[5][2].midline, b[5][2].midline)
    assert not np.allclose(a[5][2].midline, c[5][2].midline)


@pytest.mark.parametrize("wave", [body.TravellingWave(freq_hz=4.0), body.StandingWave(freq_hz=5.0)])
def test_the_virtual_fish_of_a_wave_scores_as_the_wave(wave):
    # the motion's own fish (the wave along a straight course) against the virtual fish cruising
    from tests.animator.helpers import wave_poses

    cfg = AnimatorConfig()
    src = table_from_poses(wave_poses(wave, seconds=6.0, fps=100.0, speed_bl_s=0.5 * wave.freq_hz))
    virtual = table_from_poses(animate(learned_like(wave), cfg, FISH, seconds=6.0, fps=100.0, seed=4))
    diff = compare(score_poses(src, cfg), score_poses(virtual, cfg))
    assert all(within_targets(diff).values()), diff


def test_animate_cli_writes_a_poses_csv_with_sidecar(tmp_path, capsys):
    m = learned_like(body.TravellingWave(freq_hz=4.0))
    save_motion(tmp_path / "motion.json", m.raw)
    out = tmp_path / "virtual.csv"
    assert animate_main([str(tmp_path / "motion.json"), "-o", str(out), "--seconds", "1.5", "--seed", "3"]) == 0
    table = read_poses(out)
    assert len(table) == 150 and table.found.all() and table.n_bones == 8
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["source"] == "vfish animate" and side["fps"] == 100.0 and side["seed"] == 3
    assert side["length_px"] == pytest.approx(100.0) and side["behaviour"] == "cruise"
    assert "150 frames" in capsys.readouterr().out
    assert animate_main([str(tmp_path / "motion.json"), "-o", str(tmp_path / "h.csv"), "--seconds", "0.5", "--fps", "40",
                         "--behaviour", "hover"]) == 0
    assert len(read_poses(tmp_path / "h.csv")) == 20


def test_animate_cli_errors(tmp_path):
    from rig.errors import CommandError, VfishError

    with pytest.raises(VfishError, match="no such motion file"):
        animate_main([str(tmp_path / "none.json"), "-o", str(tmp_path / "v.csv")])
    save_motion(tmp_path / "m.json", learned_like(body.TravellingWave()).raw)
    with pytest.raises(CommandError, match="expected a .csv file name"):
        animate_main([str(tmp_path / "m.json"), "-o", str(tmp_path / "v.txt")])
    with pytest.raises(SystemExit):
        animate_main([str(tmp_path / "m.json"), "-o", str(tmp_path / "v.csv"), "--seconds", "-1"])
    assert math.isfinite(source_scale(motion_from_wave(body.TravellingWave()), 40.0))
