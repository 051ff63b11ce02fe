"""vfish learn: Poses CSV -> motion file (+ figures)."""

import json

import pytest

from animator.cli import learn_main
from rig import body
from rig.errors import CommandError, VfishError
from rig.motion import load_motion
from tests.animator.helpers import write_wave_poses


def test_learn_writes_a_motion_file_and_figures(tmp_path, capsys):
    wave = body.TravellingWave(freq_hz=3.0)
    poses = write_wave_poses(tmp_path / "poses.csv", wave, seconds=3.0, fps=100.0, noise_px=0.2)
    out = tmp_path / "motion.json"
    assert learn_main([str(poses), "-o", str(out), "--plots", str(tmp_path / "plots")]) == 0
    m = load_motion(out)
    assert abs(m.freq_hz - 3.0) < 0.06 and m.model == "travelling"
    raw = json.loads(out.read_text())
    assert raw["source"]["poses"].endswith("poses.csv") and raw["source"]["frames"] == 300
    for name in ("surface", "tail", "envelope", "phase", "polynomials", "transition", "cv"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 5000
    text = capsys.readouterr().out
    assert "held-out R^2" in text and "travelling index" in text and "phase lag 0.4 BL to the tail" in text
    sa = raw["parameters"]["stride_amplitude"]
    assert f"stride {sa['s0_bl']:.3f} BL per beat whatever the tail amplitude ({sa['why']})" in text
    assert raw["score"]["freq_hz"] == pytest.approx(m.freq_hz) and set(raw["score"]["envelope_bl"]) == {"0.2", "0.4", "0.6", "0.8", "1.0"}


def test_learn_prints_the_strides_slope(tmp_path, capsys, monkeypatch):
    import animator.extract

    fitted = {"s0_bl": 0.55, "s1_bl_per_bl": 2.25, "amplitude_ref_bl": 0.1, "amplitude_range_bl": [0.07, 0.13],
              "t_value": 12.5, "beats": 30, "sloped": True, "why": ""}
    monkeypatch.setattr(animator.extract, "stride_fit", lambda f, u, a: dict(fitted))
    poses = write_wave_poses(tmp_path / "poses.csv", body.TravellingWave(freq_hz=3.0), seconds=3.0, fps=100.0)
    assert learn_main([str(poses), "-o", str(tmp_path / "m.json")]) == 0
    assert ("stride = 0.550 + 2.250 x (A - 0.100) BL per beat, A the tail amplitude 0.070-0.130 BL "
            "(30 beats, slope 12.5 standard errors from 0)") in capsys.readouterr().out
    assert json.loads((tmp_path / "m.json").read_text())["parameters"]["stride_amplitude"]["s1_bl_per_bl"] == 2.25


def test_config_and_overrides(tmp_path):
    poses = write_wave_poses(tmp_path / "poses.csv", body.TravellingWave(freq_hz=3.0), seconds=3.0, fps=100.0)
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[animator]\ngenerator = \"standing\"\nphases = 32\n")
    out = tmp_path / "m.json"
    assert learn_main([str(poses), "-o", str(out), "--config", str(cfg), "--degree", "2"]) == 0
    m = load_motion(out)
    assert m.model == "standing" and m.phases == 32
    assert m.raw["parameters"]["standing"]["degree"] == 2


def test_errors_are_one_line(tmp_path):
    with pytest.raises(VfishError, match="no such file"):
        learn_main([str(tmp_path / "none.csv"), "-o", str(tmp_path / "m.json")])
    still = write_wave_poses(tmp_path / "still.csv", body.StandingWave(coeffs=(0.0,)), seconds=1.0, fps=100.0)
    with pytest.raises(CommandError, match="still.csv: cannot learn a motion: no tail beats"):
        learn_main([str(still), "-o", str(tmp_path / "m.json")])
    bad = tmp_path / "bad.toml"
    bad.write_text("[animator]\ngenerator = \"wavy\"\n")
    with pytest.raises(VfishError, match=r"bad.toml: \[animator\] generator: expected one of"):
        learn_main([str(still), "-o", str(tmp_path / "m.json"), "--config", str(bad)])
