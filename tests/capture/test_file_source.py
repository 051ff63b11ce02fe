"""The file source: videos, image folders and patterns, grey conversion, pacing and replay of recordings."""

import time

import cv2
import numpy as np
import pytest

from capture.file_source import FileSource, read_timestamps, to_grey
from capture.source import EndOfStream, SourceError


def write_video(path, n=8, size=(64, 48), fps=25.0, colour=False):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, size, colour)
    frames = []
    for i in range(n):
        f = np.full((size[1], size[0]), 10 + 20 * i, np.uint8)
        f[5:10, 5 + i:10 + i] = 250
        frames.append(f)
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if colour else f)
    w.release()
    return frames


def read_all(src):
    out = []
    with src:
        while True:
            try:
                out.append(src.read())
            except EndOfStream:
                return out


@pytest.mark.parametrize("colour", [False, True])
def test_video_frames_come_back_grey_and_exact(tmp_path, colour):
    frames = write_video(tmp_path / "clip.avi", colour=colour)
    got = read_all(FileSource(str(tmp_path / "clip.avi"), realtime=False))
    assert [f.index for f in got] == list(range(8))
    for f, want in zip(got, frames):
        assert f.pixels.shape == (48, 64) and f.pixels.dtype == np.uint8
        np.testing.assert_array_equal(f.pixels, want)


def test_image_folder_and_pattern(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"img_{i:03d}.png"), np.full((20, 30), i * 50, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    folder = read_all(FileSource(str(tmp_path), realtime=False))
    pattern = read_all(FileSource(str(tmp_path / "img_*.png"), realtime=False))
    assert [int(f.pixels[0, 0]) for f in folder] == [0, 50, 100] == [int(f.pixels[0, 0]) for f in pattern]


def test_sixteen_bit_images_stay_sixteen_bit(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.full((10, 10), 40000, np.uint16))
    (f,) = read_all(FileSource(str(tmp_path), realtime=False))
    assert f.pixels.dtype == np.uint16 and f.pixels[0, 0] == 40000


def test_to_grey_keeps_true_colour_information():
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 2] = 255  # red
    assert to_grey(bgr)[0, 0] == cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[0, 0]


@pytest.mark.parametrize("path,match", [("", "no file given"), ("/nonexistent/x.avi", "no such file"), ("/nonexistent/*.png", "matches no files")])
def test_missing_input_is_a_one_line_error(path, match):
    with pytest.raises(SourceError, match=match):
        FileSource(path).open()


def test_not_a_video(tmp_path):
    p = tmp_path / "x.avi"
    p.write_bytes(b"this is not a video" * 10)
    with pytest.raises(SourceError, match="x.avi"):
        FileSource(str(p)).open()


def test_realtime_paces_at_the_file_rate(tmp_path):
    write_video(tmp_path / "clip.avi", n=6, fps=50.0)
    t0 = time.monotonic()
    got = read_all(FileSource(str(tmp_path / "clip.avi"), realtime=True))
    assert len(got) == 6 and time.monotonic() - t0 >= 5 / 50 * 0.9
    gaps = np.diff([f.t_exposure_ns for f in got]) / 1e6
    np.testing.assert_allclose(gaps, 20.0, atol=0.5)  # the scheduled exposures, 20 ms apart


def test_loop_keeps_counting(tmp_path):
    write_video(tmp_path / "clip.avi", n=3)
    src = FileSource(str(tmp_path / "clip.avi"), realtime=False, loop=True)
    with src:
        idx = [src.read().index for _ in range(7)]
    assert idx == list(range(7))


def test_a_recording_replays_with_its_own_frame_indices_triggers_and_timestamps(tmp_path):
    write_video(tmp_path / "video_0000.mkv", n=4)
    t = [1_000_000_000, 1_005_000_000, 1_015_000_000, 1_020_000_000]  # a dropped frame between 1 and 3
    (tmp_path / "video_0000.csv").write_text("frame,trigger,t_exposure_ns,t_captured_ns\n" +
                                             "".join(f"{fr},{fr + 100},{te},{te + 1000}\n" for fr, te in zip([10, 11, 13, 14], t)))
    got = read_all(FileSource(str(tmp_path / "video_0000.mkv"), realtime=True))
    assert [f.index for f in got] == [10, 11, 13, 14]
    assert [f.trigger for f in got] == [110, 111, 113, 114]
    np.testing.assert_allclose(np.diff([f.t_exposure_ns for f in got]) / 1e6, [5, 10, 5], atol=0.01)


def test_bad_timestamp_csv(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(SourceError, match="line 1: expected the header"):
        read_timestamps(p)
    p.write_text("frame,trigger,t_exposure_ns,t_captured_ns\n1,2,x,4\n")
    with pytest.raises(SourceError, match="line 2: expected four integers"):
        read_timestamps(p)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_recorded_session_replays_across_segments_bit_exact(tmp_path, codec):
    """What the recorder wrote (rotated into several segments) plays back through the file source as if
    live: same frame indices (with the recording's own gaps), same pixels, same spacing."""
    from capture.recorder import Recorder
    from capture.source import CapturedFrame
    from rig.config import RecordConfig

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (24, 32), dtype=np.uint8) for _ in range(30)]
    indices = [i if i < 10 else i + 3 for i in range(30)]  # the camera dropped 3 frames after frame 9
    rec = Recorder(tmp_path / "rec", RecordConfig(codec=codec, rotate_s=1.0, min_free_mb=0), fps=20.0, shape=(24, 32))
    for px, i in zip(frames, indices):
        t = 5_000_000_000 + i * 50_000_000
        assert rec.submit(CapturedFrame(px, i, t, t + 1_000_000, trigger=1000 + i))
    rec.close()
    assert len(rec.segments) >= 2
    got = read_all(FileSource(str(tmp_path / "rec"), realtime=True))
    assert [f.index for f in got] == indices
    assert [f.trigger for f in got] == [1000 + i for i in indices]
    for f, want in zip(got, frames):
        np.testing.assert_array_equal(f.pixels, want)
    np.testing.assert_allclose(np.diff([f.t_exposure_ns for f in got]) / 1e6, np.diff(indices) * 50.0, atol=0.5)
