"""The file source: videos, image folders and patterns, grey conversion, pacing and replay of recordings."""

import logging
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


HEADER = "frame,trigger,t_exposure_ns,t_captured_ns\n"


def write_timestamps(path, frames, t0=1_000_000_000, step=5_000_000):
    """A recorder's timestamp CSV: one row per frame index, trigger = index + 100, exposures ``step`` ns apart."""
    rows = (f"{fr},{fr + 100},{t0 + k * step},{t0 + k * step + 1000}\n" for k, fr in enumerate(frames))
    path.write_text(HEADER + "".join(rows))


def warnings_of(caplog):
    """The messages the file source logged at WARNING or above."""
    return [r.getMessage() for r in caplog.records if r.name in ("capture.file_source", "rig.video") and r.levelno >= logging.WARNING]


def read_all(src):
    out = []
    with src:
        while True:
            try:
                f = src.read()
            except EndOfStream:
                return out
            if f is not None:  # None: not due within READ_WAIT_S (a gap in a realtime recording)
                out.append(f)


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


@pytest.mark.parametrize("path,match", [("", "no file given"), ("/nonexistent/x.avi", "no such file"), ("/nonexistent/*.png", "no file matches")])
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


def test_a_looped_recording_goes_on_without_a_gap_and_keeps_its_own_drops(tmp_path):
    write_video(tmp_path / "video_0000.mkv", n=4)
    write_timestamps(tmp_path / "video_0000.csv", [10, 11, 13, 14])  # the camera dropped frame 12
    src = FileSource(str(tmp_path / "video_0000.mkv"), realtime=False, loop=True)
    with src:
        got = [src.read() for _ in range(10)]
    assert [f.index for f in got] == [10, 11, 13, 14, 15, 16, 18, 19, 20, 21]
    assert [f.trigger for f in got] == [110, 111, 113, 114] * 2 + [110, 111]


@pytest.mark.parametrize("loop", [False, True])
def test_a_timestamp_csv_shorter_than_its_video_counts_on_with_one_warning(tmp_path, caplog, loop):
    write_video(tmp_path / "video_0000.mkv", n=4, fps=25.0)
    write_timestamps(tmp_path / "video_0000.csv", [10, 11, 12])  # the recording was cut before its last row
    src = FileSource(str(tmp_path / "video_0000.mkv"), realtime=True, loop=loop)
    with caplog.at_level(logging.WARNING, logger=None), src:
        got = [src.read() for _ in range(8 if loop else 4)]
        if not loop:
            with pytest.raises(EndOfStream):
                src.read()
    assert [f.index for f in got] == list(range(10, 18 if loop else 14))
    assert [f.trigger for f in got] == [110, 111, 112, -1] * (2 if loop else 1)
    gaps_ms = np.diff([f.t_exposure_ns for f in got]) / 1e6
    np.testing.assert_allclose(gaps_ms[:3], [5, 5, 40], atol=0.01)  # the recorded spacing, then 1/25 s
    (warning,) = warnings_of(caplog)
    assert "video_0000.csv" in warning and "frame 3 " in warning and "served as frame 13" in warning


@pytest.mark.parametrize("layout", ["file", "folder"])
def test_a_csv_that_is_not_the_recorders_is_ignored_with_one_warning(tmp_path, caplog, layout):
    """``vfish track fish.avi -o fish.csv`` leaves a poses CSV beside the video: not its timestamps."""
    frames = write_video(tmp_path / "fish.avi", n=4)
    (tmp_path / "fish.csv").write_text("frame,t_s,found,confidence\n0,0.0,1,0.9\n")
    if layout == "folder":  # a recording folder that also holds the video and its poses
        write_video(tmp_path / "video_0000.mkv", n=3)
        write_timestamps(tmp_path / "video_0000.csv", [5, 6, 7])
    path = tmp_path / "fish.avi" if layout == "file" else tmp_path
    with caplog.at_level(logging.WARNING, logger=None):
        got = read_all(FileSource(str(path), realtime=False))
    if layout == "file":
        assert [f.index for f in got] == [0, 1, 2, 3] and [f.trigger for f in got] == [-1] * 4
        np.testing.assert_array_equal(got[2].pixels, frames[2])
    else:
        assert [f.index for f in got] == [5, 6, 7] and [f.trigger for f in got] == [105, 106, 107]
    (warning,) = warnings_of(caplog)
    assert "fish.csv" in warning and "not a timestamp CSV" in warning


def test_a_recorders_csv_malformed_further_down_is_a_one_line_error(tmp_path):
    write_video(tmp_path / "clip.avi", n=3)
    (tmp_path / "clip.csv").write_text(HEADER + "0,100,1000,2000\n1,101,x,2001\n")
    with pytest.raises(SourceError, match=r"clip\.csv: line 3: expected four integers$"):
        FileSource(str(tmp_path / "clip.avi"), realtime=False).open()


def test_a_recorders_csv_with_bytes_that_are_not_text_is_a_one_line_error(tmp_path):
    write_video(tmp_path / "clip.avi", n=3)
    (tmp_path / "clip.csv").write_bytes(HEADER.encode() + b"0,100,1000,2000\n" + bytes(range(128, 256)) * 40 + b"\n")
    with pytest.raises(SourceError, match=r"clip\.csv: after line \d+: not a text CSV"):
        FileSource(str(tmp_path / "clip.avi"), realtime=False).open()


@pytest.mark.parametrize("bad", [[1], [0], [0, 2]])
def test_an_unreadable_image_leaves_a_gap_in_the_indices_and_is_named(tmp_path, caplog, bad):
    for i in range(4):
        cv2.imwrite(str(tmp_path / f"img_{i}.png"), np.full((8, 8), i * 50, np.uint8))
    for i in bad:
        (tmp_path / f"img_{i}.png").write_bytes(b"corrupt")
    src = FileSource(str(tmp_path), realtime=False)
    with caplog.at_level(logging.WARNING, logger=None):
        got = read_all(src)
    good = [i for i in range(4) if i not in bad]
    assert [f.index for f in got] == good
    assert [int(f.pixels[0, 0]) for f in got] == [i * 50 for i in good]
    assert src.failed_frames == bad
    warnings = warnings_of(caplog)
    assert len(warnings) == len(bad)
    for i, warning in zip(bad, warnings):
        assert f"img_{i}.png" in warning and f"frame {i} skipped" in warning


def test_a_folder_where_no_image_can_be_read_is_refused_naming_one(tmp_path):
    for i in range(2):
        (tmp_path / f"img_{i}.png").write_bytes(b"corrupt")
    with pytest.raises(SourceError, match=r"none of its 2 images can be read \(e\.g\. .*img_0\.png\)"):
        FileSource(str(tmp_path), realtime=False).open()


@pytest.mark.parametrize("kind", ["video", "images"])
def test_reads_after_the_end_keep_raising_end_of_stream(tmp_path, kind):
    if kind == "video":
        write_video(tmp_path / "clip.avi", n=2)
        path = tmp_path / "clip.avi"
    else:
        for i in range(2):
            cv2.imwrite(str(tmp_path / f"img_{i}.png"), np.full((8, 8), i, np.uint8))
        path = tmp_path
    src = FileSource(str(path), realtime=False)
    with src:
        assert [src.read().index for _ in range(2)] == [0, 1]
        messages = []
        for _ in range(3):
            with pytest.raises(EndOfStream) as err:
                src.read()
            messages.append(str(err.value))
    assert messages == [f"{path}: end of input after 2 frames"] * 3


def test_recording_segments_play_in_number_order_past_9999(tmp_path):
    """The recorder numbers segments video_0000, ...; after 10000 of them a name has five digits."""
    for n, name in enumerate(["video_9998", "video_9999", "video_10000"]):
        write_video(tmp_path / f"{name}.mkv", n=1)
        write_timestamps(tmp_path / f"{name}.csv", [n])
    got = read_all(FileSource(str(tmp_path), realtime=False))
    assert [f.index for f in got] == [0, 1, 2]


def test_an_input_that_stays_unreadable_ends_with_a_one_line_error(tmp_path, monkeypatch):
    """A damaged header can claim any number of frames: past UNREADABLE_IN_A_ROW unreadable frames in a
    row the source gives up, naming where they began, instead of serving gaps for ever."""
    import capture.file_source as file_source

    monkeypatch.setattr(file_source, "UNREADABLE_IN_A_ROW", 3)
    for i in range(7):
        cv2.imwrite(str(tmp_path / f"img_{i}.png"), np.full((8, 8), i * 30, np.uint8))
    for i in (1, 3, 4, 5, 6):  # one gap that is read past, then four in a row
        (tmp_path / f"img_{i}.png").write_bytes(b"corrupt")
    src = FileSource(str(tmp_path), realtime=False)
    src.open()
    assert [src.read().index for _ in range(2)] == [0, 2]
    with pytest.raises(SourceError, match=r": 4 frames in a row cannot be read, from frame 3: the file is damaged$"):
        src.read()
    src.close()
