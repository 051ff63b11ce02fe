"""rig.video: one reader for videos (PyAV and OpenCV), TIFF stacks, image sequences and recordings."""

import logging

import cv2
import numpy as np
import pytest

from rig import recording
from rig.video import VideoError, VideoReader, av_grey, read_frames, to_grey


def frames(n=6, shape=(24, 32), dtype=np.uint8):
    rng = np.random.default_rng(1)
    hi = 256 if dtype == np.uint8 else 4096
    return [rng.integers(0, hi, shape).astype(dtype) for _ in range(n)]


def write_ffv1(path, imgs, fps=25.0, colour=False):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, imgs[0].shape[::-1], colour)
    for f in imgs:
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if colour else f)
    w.release()


@pytest.mark.parametrize("suffix, colour", [(".avi", False), (".mkv", False), (".mkv", True)])
def test_a_video_reads_back_bit_exact_grey(tmp_path, suffix, colour):
    imgs = frames()
    write_ffv1(tmp_path / f"clip{suffix}", imgs, colour=colour)
    r = VideoReader(tmp_path / f"clip{suffix}")
    assert (r.kind, r.fps, r.count, r.recorded) == ("video", 25.0, 6, False)
    got = list(r)
    assert [f.index for f in got] == list(range(6)) and all(f.stamp is None and f.roi is None for f in got)
    for f, want in zip(got, imgs):
        assert f.pixels.dtype == np.uint8 and np.array_equal(f.pixels, want)


def test_sample_spreads_over_the_video(tmp_path):
    imgs = [np.full((16, 16), 10 * i, np.uint8) for i in range(10)]
    write_ffv1(tmp_path / "clip.mkv", imgs)
    assert [int(s[0, 0]) for s in VideoReader(tmp_path / "clip.mkv").sample(4)] == [0, 30, 60, 90]


def test_a_multi_page_tiff_is_one_frame_a_page_sixteen_bit_kept(tmp_path):
    imgs = frames(4, dtype=np.uint16)
    assert cv2.imwritemulti(str(tmp_path / "stack.tif"), imgs)
    r = VideoReader(tmp_path / "stack.tif")
    assert (r.kind, r.count) == ("tiff", 4)
    got = [f.pixels for f in r]
    assert all(g.dtype == np.uint16 and np.array_equal(g, w) for g, w in zip(got, imgs)) and len(got) == 4
    assert [int(s[0, 0]) for s in r.sample(2)] == [int(imgs[0][0, 0]), int(imgs[3][0, 0])]


@pytest.mark.parametrize("pattern", ["", "img_*.png", "img_%03d.png"])
def test_image_folders_globs_and_printf_patterns(tmp_path, pattern):
    imgs = frames(3)
    for i, f in enumerate(imgs):
        cv2.imwrite(str(tmp_path / f"img_{i:03d}.png"), f)
    (tmp_path / "notes.txt").write_text("not an image")
    r = VideoReader(str(tmp_path / pattern) if pattern else tmp_path)
    assert r.kind == "images" and r.count == 3
    assert [np.array_equal(f.pixels, w) for f, w in zip(r, imgs)] == [True] * 3


def test_an_unreadable_image_is_a_failed_frame_and_reading_goes_on(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"img_{i}.png"), np.full((4, 4), i, np.uint8))
    (tmp_path / "img_1.png").write_bytes(b"corrupt")
    got = list(VideoReader(tmp_path))
    assert [f.pixels is None for f in got] == [False, True, False]
    assert got[1].error.startswith("img_1.png:") and got[1].source.endswith("img_1.png")


@pytest.mark.parametrize("path, match", [("nope.mkv", "no such file"), ("none_*.png", "no file matches"),
                                         ("", "holds no images")])
def test_nothing_to_read_is_a_one_line_error(tmp_path, path, match):
    with pytest.raises(VideoError, match=match):
        VideoReader(tmp_path / path if path else tmp_path)


def test_a_file_that_is_no_video_names_itself(tmp_path):
    p = tmp_path / "x.avi"
    p.write_bytes(b"this is not a video" * 10)
    with pytest.raises(VideoError, match=r"x\.avi"):
        VideoReader(p)


def test_a_truncated_video_yields_what_it_can_then_the_missing_frames(tmp_path):
    write_ffv1(tmp_path / "clip.avi", frames(20, shape=(64, 64)))
    data = (tmp_path / "clip.avi").read_bytes()
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 2])
    got = list(VideoReader(tmp_path / "cut.avi"))
    assert len(got) == 20
    good = [f.pixels is not None for f in got]
    k = good.index(False)
    assert 0 < k < 20 and not any(good[k:]) and got[-1].error == "missing (file ends early)"


def test_to_grey_and_av_grey():
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 2] = 255
    assert to_grey(bgr)[0, 0] == cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[0, 0]
    assert to_grey(np.full((2, 2, 3), 7, np.uint16)).dtype == np.uint16
    import av

    f = av.VideoFrame.from_ndarray(np.full((4, 6), 1000, np.uint16), format="gray16le")
    assert av_grey(f).dtype == np.uint16 and av_grey(f)[0, 0] == 1000


# ---------------------------------------------------------------------------------------------- recordings


def write_roi_segment(folder, name, rows_frames, crop=(8, 8), shape=(24, 32), t0=10**12):
    """A roi segment by hand: ``rows_frames`` is [(frame index, roi (x, y) or None, pixels)]."""
    from capture.recorder.segment import Ffv1Segment

    seg = Ffv1Segment(folder / name, 100.0, shape, np.uint8, crop=crop, threads=1)
    for i, roi, px in rows_frames:
        t = t0 + i * 10_000_000
        seg.write(3, i, 100 + i, t, t + 5, px if roi is None else px[roi[1]:roi[1] + crop[0], roi[0]:roi[0] + crop[1]], roi)
    seg.close()


def test_a_roi_recording_reads_back_as_whole_frames_across_segments(tmp_path):
    imgs = frames(8)
    plan = [(0, None), (1, (2, 3)), (2, (20, 10)), (3, None), (4, (0, 0))]
    write_roi_segment(tmp_path, "video_0000", [(i, roi, imgs[i]) for i, roi in plan])
    write_roi_segment(tmp_path, "video_0001", [(i, roi, imgs[i]) for i, roi in [(5, None), (7, (24, 16))]])  # 6 dropped
    r = VideoReader(tmp_path)
    assert (r.kind, r.mode, r.count, len(r.files)) == ("recording", "roi", 7, 2)
    got = list(r)
    assert [f.stamp[1] for f in got] == [0, 1, 2, 3, 4, 5, 7]
    assert got[1].stamp == (3, 1, 101, 10**12 + 10_000_000, 10**12 + 10_000_005)
    last_key = None
    for f in got:
        want = imgs[f.stamp[1]]
        if f.roi is None:
            last_key = want
            np.testing.assert_array_equal(f.pixels, want)
            continue
        x, y, w, h = f.roi
        expect = last_key.copy()
        expect[y:y + h, x:x + w] = want[y:y + h, x:x + w]  # the last keyframe with this frame's crop
        np.testing.assert_array_equal(f.pixels, expect)
    assert len(r.sample(3)) == 3


def test_a_csv_longer_than_its_video_ends_the_segment_with_one_warning(tmp_path, caplog):
    imgs = frames(3)
    write_roi_segment(tmp_path, "video_0000", [(i, None, imgs[i]) for i in range(3)])
    with open(tmp_path / "video_0000.csv", "ab") as f:  # rows of frames the muxer never wrote (a kill)
        f.write(recording.csv_row(3, 3, 103, 1, 2) + recording.csv_row(3, 4, 104, 1, 2) + b"3,5,10")
    with caplog.at_level(logging.WARNING, logger="rig.video"):
        got = list(VideoReader(tmp_path))
    assert [f.stamp[1] for f in got] == [0, 1, 2]
    (w,) = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert "2 frames more than the video holds" in w and "camera frame 2" in w


def test_a_raw_segment_and_its_csv(tmp_path):
    imgs = frames(3, dtype=np.uint16)
    data = recording.raw_header((24, 32), np.uint16, 50.0)
    rows = recording.CSV_HEADER.encode()
    for i, px in enumerate(imgs):
        data += np.array([10 + i, -1, 1000 + i, 2000 + i], "<i8").tobytes() + px.astype("<u2").tobytes()
        rows += recording.csv_row(9, 10 + i, -1, 1000 + i, 2000 + i)
    (tmp_path / "video_0000.raw").write_bytes(data + b"torn")
    (tmp_path / "video_0000.csv").write_bytes(rows)
    r = VideoReader(tmp_path / "video_0000.raw")
    assert (r.kind, r.fps, r.count) == ("recording", 50.0, 3)
    got = list(r)
    assert [f.stamp for f in got] == [(9, 10 + i, -1, 1000 + i, 2000 + i) for i in range(3)]
    assert all(np.array_equal(f.pixels, w) for f, w in zip(got, imgs))


def test_a_legacy_four_column_csv_still_reads(tmp_path):
    imgs = frames(2)
    write_ffv1(tmp_path / "video_0000.mkv", imgs)
    (tmp_path / "video_0000.csv").write_text("frame,trigger,t_exposure_ns,t_captured_ns\n4,7,100,200\n5,8,110,210\n")
    got = list(VideoReader(tmp_path))
    assert [f.stamp for f in got] == [(0, 4, 7, 100, 200), (0, 5, 8, 110, 210)]
    assert read_frames(tmp_path)[1].shape == (24, 32)


@pytest.mark.parametrize("text, match", [
    ("a,b\n", "line 1: expected the header"),
    (recording.CSV_HEADER + "1,2,3\n", "line 2: expected seven integers"),
    ("frame,trigger,t_exposure_ns,t_captured_ns\n1,x,3,4\n", "line 2: expected four integers"),
])
def test_a_bad_timestamp_csv_is_one_line_naming_the_line(tmp_path, text, match):
    p = tmp_path / "t.csv"
    p.write_text(text)
    with pytest.raises(recording.RecordingError, match=match):
        recording.read_csv(p)
