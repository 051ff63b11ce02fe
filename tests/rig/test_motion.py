"""rig.motion: the motion-file format."""

import json
import math

import numpy as np
import pytest

from rig import body
from rig.motion import X_BODY, MotionError, MotionFile, bends_from_lateral, load_motion, motion_from_wave, save_motion


def sine_motion(freq=2.0, phases=32, amp=0.1):
    rows = [(amp * X_BODY * math.sin(2 * math.pi * m / phases)).tolist() for m in range(phases)]
    return {"version": 1, "units": {"length": "body_length", "frequency": "Hz", "time": "s"}, "model": "standing",
            "freq_hz": freq, "table": {"phases": phases, "lateral": rows}, "parameters": {}, "fit": {}, "source": {}}


def test_lateral_at_samples_the_table_and_is_periodic():
    m = MotionFile(sine_motion(freq=2.0))
    assert m.freq_hz == 2.0 and m.model == "standing"
    np.testing.assert_allclose(m.lateral_at(0.0), 0.0, atol=1e-12)
    # a quarter beat (0.125 s at 2 Hz) is a table row: the peak
    np.testing.assert_allclose(m.lateral_at(0.125), 0.1 * X_BODY, atol=1e-12)
    np.testing.assert_allclose(m.lateral_at(0.125 + 3 * 0.5), m.lateral_at(0.125), atol=1e-12)
    assert m.lateral_at(0.3).shape == (21,)


def test_lateral_is_continuous_between_rows():
    m = MotionFile(sine_motion(phases=16))
    t = np.linspace(0, 1, 2001)
    tail = np.array([m.lateral_at(tt)[-1] for tt in t])
    # a smooth sine of amplitude 0.1 at 2 Hz: steps of at most 2*pi*2*0.1*dt (plus spline error)
    assert np.abs(np.diff(tail)).max() <= 2 * math.pi * 2 * 0.1 * (t[1] - t[0]) * 1.02
    np.testing.assert_allclose(tail, 0.1 * np.sin(2 * math.pi * 2 * t), atol=2e-4)


def test_bends_straight_body_are_zero_and_shape():
    m = MotionFile(sine_motion())
    np.testing.assert_allclose(m.bends_at(0.0, body.bone_fractions(8)), np.zeros(7), atol=1e-12)
    assert m.bends_at(0.1, body.bone_fractions(5)).shape == (4,)


def test_bends_from_lateral_constant_slope_is_straight():
    # a straight body at an angle has no bends
    np.testing.assert_allclose(bends_from_lateral(0.2 * X_BODY, body.bone_fractions(6)), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="lateral must have shape"):
        bends_from_lateral(np.zeros(5), body.bone_fractions(6))


def test_save_and_load_round_trip(tmp_path):
    p = save_motion(tmp_path / "sub" / "m.json", sine_motion(freq=3.5))
    m = load_motion(p)
    assert m.freq_hz == 3.5 and m.raw["table"]["phases"] == 32


@pytest.mark.parametrize("key, value, match", [
    ("version", 2, "key 'version': expected 1"),
    ("freq_hz", 0.0, "key 'freq_hz': expected a positive number"),
    ("freq_hz", "3", "key 'freq_hz'"),
    ("model", "wobbly", "key 'model': expected one of standing, travelling"),
    ("units", {"length": "mm", "frequency": "Hz"}, "key 'units.length': expected 'body_length'"),
    ("units", {"length": "body_length", "frequency": "per_frame"}, "key 'units.frequency'"),
    ("table", {"lateral": [[0.0] * 21] * 3}, "key 'table.lateral': expected a list of at least 4 rows"),
    ("table", {"lateral": [[0.0] * 20] * 8}, r"key 'table.lateral\[0\]': expected 21 numbers"),
    ("table", {"lateral": [[0.0] * 21] * 7 + [[float("nan")] * 21]}, r"key 'table.lateral\[7\]': expected finite"),
    ("table", {"phases": 9, "lateral": [[0.0] * 21] * 8}, "key 'table.phases'"),
    ("fit", [], "key 'fit': expected an object"),
])
def test_validation_names_file_and_key(tmp_path, key, value, match):
    d = sine_motion()
    d[key] = value
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(MotionError, match=f"bad.json: {match}"):
        load_motion(p)


def test_missing_key_and_bad_json(tmp_path):
    d = sine_motion()
    del d["freq_hz"]
    (tmp_path / "a.json").write_text(json.dumps(d))
    with pytest.raises(MotionError, match="a.json: key 'freq_hz': missing"):
        load_motion(tmp_path / "a.json")
    (tmp_path / "b.json").write_text("{nope")
    with pytest.raises(MotionError, match="b.json: not valid JSON"):
        load_motion(tmp_path / "b.json")
    with pytest.raises(MotionError, match="no such motion file"):
        load_motion(tmp_path / "c.json")
    with pytest.raises(MotionError, match="expected a JSON object"):
        MotionFile([1, 2])


@pytest.mark.parametrize("wave", [body.StandingWave(freq_hz=2.5), body.TravellingWave(freq_hz=4.0, r=0.7)])
def test_motion_from_wave_reproduces_the_wave(wave):
    m = motion_from_wave(wave, phases=64)
    assert m.model == ("standing" if isinstance(wave, body.StandingWave) else "travelling")
    for t in (0.0, 0.013, 0.21, 1.7):
        np.testing.assert_allclose(m.lateral_at(t), wave.lateral(X_BODY, t), atol=2e-5)


def test_pose_at_gives_bends_yaw_and_recoil():
    # a straight body at a slope of 0.1, 0.02 BL to the side: no bends, yaw asin(0.1), recoil at mid-body
    raw = motion_from_wave(body.TravellingWave()).to_dict()
    raw["table"]["lateral"] = [(0.02 + 0.1 * X_BODY).tolist()] * 4
    raw["table"]["phases"] = 4
    bends, yaw, recoil = MotionFile(raw).pose_at(0.3, body.bone_fractions(6))
    np.testing.assert_allclose(bends, 0.0, atol=1e-9)
    assert yaw == pytest.approx(math.asin(0.1), abs=1e-6) and recoil == pytest.approx(0.07)
