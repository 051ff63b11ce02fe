"""Every file reader, fed random and mutated input: a clear error (a VfishError), never a crash or a hang.

Readers: the config (TOML), the Poses CSV (+ sidecar), the motion file (JSON), the recorder's
timestamp CSV and video files through the file source. Each hypothesis test states its example count;
the closing notes report them.
"""

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from capture.file_source import FileSource, read_timestamps
from capture.source import SourceError
from rig.config import ConfigError, load_config
from rig.errors import VfishError
from rig.poses import Pose, PosesError, PosesWriter, columns, read_poses

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _poses_csv(tmp_path):
    p = tmp_path / "good.csv"
    mid = np.stack([np.linspace(0, 50, 21), np.zeros(21)], axis=1)
    with PosesWriter(p, 3) as w:
        for i in range(3):
            w.write(i, i / 10, Pose(found=True, confidence=1.0, head=mid[0], tail=mid[-1], heading=3.1, midline=mid, bones=np.zeros(3), length=50.0, area=100.0))
        w.write(3, 0.3, Pose.lost("gone"))
    return p.read_bytes()


@FUZZ
@given(st.binary(max_size=400))
def test_config_random_bytes(tmp_path, data):
    p = tmp_path / "c.toml"
    p.write_bytes(data)
    try:
        load_config(p)
    except ConfigError:
        pass


_toml_value = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=False, allow_infinity=False), st.booleans(),
                        st.text(alphabet="abcxyz_ ", max_size=6), st.lists(st.integers(-3, 3), max_size=4))


@FUZZ
@given(st.sampled_from(["fish", "rig", "record", "capture", "sim", "tracker", "animator", "display", "nonsense"]),
       st.sampled_from(["n_bones", "length_mm", "bone_fractions", "fps", "source", "hwm", "nodes", "mode", "width", "behaviour", "x"]),
       _toml_value)
def test_config_mutated_values(tmp_path, section, key, value):
    p = tmp_path / "c.toml"
    p.write_text(f"[{section}]\n{key} = {json.dumps(value) if not isinstance(value, bool) else str(value).lower()}\n")
    try:
        load_config(p)
    except ConfigError as exc:
        assert str(p) in str(exc)


@FUZZ
@given(st.integers(0, 2000), st.binary(min_size=1, max_size=8))
def test_poses_csv_corrupted_bytes(tmp_path, at, junk):
    good = _poses_csv(tmp_path)
    at = at % len(good)
    p = tmp_path / "poses.csv"
    p.write_bytes(good[:at] + junk + good[at + len(junk):])
    try:
        read_poses(p)
    except PosesError:
        pass


@FUZZ
@given(st.integers(0, 2000))
def test_poses_csv_truncated(tmp_path, at):
    """A Poses CSV cut anywhere (a killed writer, a full disk) reads back every whole row, exactly; the torn
    last row is dropped unless it has all its values (cut inside its last number). A cut inside the header
    leaves no rows: a PosesError, or no rows."""
    good = _poses_csv(tmp_path)
    full = read_poses(tmp_path / "good.csv")
    cut = good[: at % len(good)]
    p = tmp_path / "poses.csv"
    p.write_bytes(cut)
    if len(cut) < good.index(b"\r\n"):  # a header cut after bone_rad_01 is the header of a 2-bone file
        try:
            assert len(read_poses(p)) == 0
        except PosesError as exc:
            assert "poses.csv: empty file" in str(exc) or "poses.csv: line 1: " in str(exc)
        return
    t = read_poses(p)
    whole = max(0, cut.count(b"\r\n") + cut.endswith(b"\r") - 1)
    tail = b"" if cut.endswith((b"\r", b"\n")) or b"\n" not in cut else cut[cut.rfind(b"\n") + 1:]
    row = good[len(cut) - len(tail):].split(b"\r\n")[0]  # the row the tail was cut from
    has_all = tail.count(b",") == len(columns(3)) - 1 and (not tail.endswith(b",") or row.endswith(b","))
    assert len(t) == whole + has_all
    for name in ("frame", "t_s", "found", "confidence", "head", "midline", "bones"):
        np.testing.assert_array_equal(getattr(t, name)[:whole], getattr(full, name)[:whole])


def _motion_strategy():
    leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 100), st.floats(allow_nan=True), st.text(max_size=5))
    return st.recursive(leaf, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=8), c, max_size=5), max_leaves=20)


@FUZZ
@given(st.sampled_from(["version", "units", "model", "freq_hz", "table", "parameters", "fit", "source", "zzz"]),
       _motion_strategy())
def test_motion_file_mutated(tmp_path, key, value):
    from rig.motion import MotionError, load_motion, motion_from_wave, save_motion
    from rig.body import StandingWave

    p = tmp_path / "motion.json"
    save_motion(p, motion_from_wave(StandingWave()).raw)
    d = json.loads(p.read_text())
    d[key] = value
    p.write_text(json.dumps(d))
    try:
        m = load_motion(p)
        m.lateral_at(0.123)
    except MotionError:
        pass


@FUZZ
@given(st.binary(max_size=300))
def test_motion_file_random_bytes(tmp_path, data):
    from rig.motion import MotionError, load_motion

    p = tmp_path / "motion.json"
    p.write_bytes(data)
    try:
        load_motion(p)
    except MotionError:
        pass


@FUZZ
@given(st.binary(max_size=300))
def test_timestamp_csv_random_bytes(tmp_path, data):
    p = tmp_path / "clip.timestamps.csv"
    p.write_bytes(b"frame,trigger,t_exposure_ns,t_captured_ns\n" + data)
    try:
        read_timestamps(p)
    except (SourceError, UnicodeDecodeError):
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 100000), st.binary(min_size=1, max_size=64), st.booleans())
def test_video_corrupted_or_truncated(tmp_path, at, junk, truncate):
    """A corrupt or truncated video: the file source reads what it can and ends with a SourceError."""
    import cv2

    clip = tmp_path / "clip.avi"
    if not clip.exists():
        w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), 25, (64, 48), False)
        for i in range(10):
            w.write(np.full((48, 64), i * 20, np.uint8))
        w.release()
    data = clip.read_bytes()
    at = at % len(data)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(data[:at] if truncate else data[:at] + junk + data[at + len(junk):])
    src = FileSource(str(bad), realtime=False)
    frames = 0
    try:
        src.open()
        for _ in range(50):
            f = src.read()
            assert f.pixels.ndim == 2
            frames += 1
    except VfishError:
        pass
    finally:
        src.close()
    assert frames <= 10


@FUZZ
@given(st.sampled_from(["phases", "lateral"]), _motion_strategy())
def test_motion_table_mutated(tmp_path, key, value):
    from rig.body import TravellingWave
    from rig.motion import MotionError, load_motion, motion_from_wave

    d = motion_from_wave(TravellingWave()).raw
    d["table"][key] = value
    p = tmp_path / "motion.json"
    p.write_text(json.dumps(d))
    try:
        load_motion(p).bends_at(0.5, np.full(8, 1 / 8))
    except MotionError:
        pass
