"""The recorder: bit-exact files with timestamps, rotation, drops counted exactly, disk checks, crashes."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import capture.recorder as recorder_module
from capture.recorder import (
    CSV_HEADER,
    Recorder,
    RecorderError,
    estimate_gb_per_hour,
    mkv_frame_count,
    mkv_is_complete,
    next_segment_number,
    raw_header,
    raw_record_dtype,
    read_csv,
    read_raw,
    read_video,
)
from capture.source import CapturedFrame
from rig.config import RecordConfig


def frames_for(n, shape=(48, 64), dtype=np.uint8, seed=0, fps=100.0, t0=10**12):
    rng = np.random.default_rng(seed)
    hi = 256 if dtype == np.uint8 else 65536
    return [
        CapturedFrame(rng.integers(0, hi, shape).astype(dtype), i, t0 + int(i * 1e9 / fps), t0 + int(i * 1e9 / fps) + 7, 1000 + i)
        for i in range(n)
    ]


def cfg(**kw):
    kw.setdefault("min_free_mb", 0)
    return RecordConfig(enabled=True, **kw)


def read_segment(video: Path):
    if video.suffix == ".raw":
        return [np.array(p) for p in read_raw(video).pixels]
    return list(read_video(video))


def assert_recording_exact(rec, frames, expect_indices=None):
    """Every written frame in the files, bit-exact and in order, each with its CSV row."""
    got_px, got_rows = [], []
    for video in rec.segments:
        px = read_segment(video)
        rows = read_csv(video.with_suffix(".csv"))
        assert len(px) == len(rows), f"{video.name}: {len(px)} frames, {len(rows)} CSV rows"
        got_px += px
        got_rows += [tuple(r) for r in rows]
    by_index = {f.index: f for f in frames}
    indices = [r[0] for r in got_rows]
    assert indices == (expect_indices if expect_indices is not None else [f.index for f in frames])
    for px, row in zip(got_px, got_rows):
        f = by_index[row[0]]
        assert px.dtype == f.pixels.dtype and np.array_equal(px, f.pixels), f"frame {row[0]} not bit-exact"
        assert row == (f.index, f.trigger, f.t_exposure_ns, f.t_captured_ns)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_every_frame_bit_exact_with_timestamps(tmp_path, codec, dtype):
    frames = frames_for(30, dtype=dtype)
    rec = Recorder(tmp_path, cfg(codec=codec), 100.0, (48, 64), dtype)
    assert all(rec.submit(f) for f in frames)
    stats = rec.close()
    assert (stats["written"], stats["dropped"], stats["segments"], stats["error"]) == (30, 0, 1, "")
    assert rec.segments == [tmp_path / f"video_0000.{'mkv' if codec == 'ffv1' else 'raw'}"]
    assert_recording_exact(rec, frames)
    assert (tmp_path / "video_0000.csv").read_text().startswith(CSV_HEADER)
    assert CSV_HEADER == "frame,trigger,t_exposure_ns,t_captured_ns\n"  # ARCHITECTURE.md, Files
    assert stats["bytes"] == sum(p.stat().st_size for p in tmp_path.iterdir())


def test_rotation_by_duration(tmp_path):
    frames = frames_for(25, fps=10.0)
    rec = Recorder(tmp_path, cfg(codec="ffv1", rotate_s=1.0), 10.0, (48, 64))
    for f in frames:
        rec.submit(f)
    rec.close()
    assert [len(read_csv(p.with_suffix(".csv"))) for p in rec.segments] == [10, 10, 5]
    assert_recording_exact(rec, frames)


def test_rotation_by_size(tmp_path):
    frames = frames_for(10, shape=(512, 512))  # 262 176 bytes a record: the 4th passes 1 MB
    rec = Recorder(tmp_path, cfg(codec="raw", rotate_mb=1), 100.0, (512, 512))
    for f in frames:
        rec.submit(f)
    rec.close()
    assert [len(read_raw(p)) for p in rec.segments] == [4, 4, 2]
    assert_recording_exact(rec, frames)


class GatedRecorder(Recorder):
    """The writer blocks on its first frame until released, so the queue fills deterministically."""

    def __init__(self, *a, **kw):
        self.entered, self.release = threading.Event(), threading.Event()
        super().__init__(*a, **kw)

    def _write_frame(self, seg, frame):
        self.entered.set()
        assert self.release.wait(30)
        super()._write_frame(seg, frame)


def test_drops_when_the_queue_is_full_are_counted_by_index(tmp_path):
    frames = frames_for(12)
    rec = GatedRecorder(tmp_path, cfg(codec="ffv1", queue_frames=4), 100.0, (48, 64))
    assert rec.submit(frames[0])
    assert rec.entered.wait(30)
    accepted = [rec.submit(f) for f in frames[1:]]
    assert accepted == [True] * 4 + [False] * 7  # never blocks: 4 queued, the rest dropped at once
    rec.release.set()
    stats = rec.close()
    assert stats["dropped"] == 7 and stats["dropped_queue_full"] == 7
    assert stats["dropped_frames"] == [[5, 11]]
    assert_recording_exact(rec, frames, expect_indices=[0, 1, 2, 3, 4])


def test_refuses_to_start_without_disk(tmp_path):
    with pytest.raises(RecorderError, match="min_free_mb = 500"):
        Recorder(tmp_path, cfg(min_free_mb=500), 100.0, (48, 64), disk_free_mb=lambda: 120.0)


def test_stops_cleanly_when_the_disk_fills(tmp_path):
    free = iter([1000.0, 1000.0, 1000.0, 1000.0, 10.0])
    frames = frames_for(8)
    rec = Recorder(tmp_path, cfg(min_free_mb=100), 100.0, (48, 64), disk_free_mb=lambda: next(free, 10.0), check_every_s=0.0)
    for f in frames[:6]:
        rec.submit(f)
    deadline = time.monotonic() + 30
    while not rec.stopped and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.stopped
    assert rec.submit(frames[6]) is False and rec.submit(frames[7]) is False
    stats = rec.close()
    assert "disk nearly full" in stats["error"] and "frame 3" in stats["error"]
    assert stats["written"] == 3 and stats["dropped_frames"] == [[3, 7]]
    assert_recording_exact(rec, frames, expect_indices=[0, 1, 2])


class CrashingRecorder(Recorder):
    def _write_frame(self, seg, frame):
        if frame.index == 3:
            raise OSError(28, "No space left on device")
        super()._write_frame(seg, frame)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_writer_crash_leaves_what_was_written_readable(tmp_path, codec):
    frames = frames_for(6)
    rec = CrashingRecorder(tmp_path, cfg(codec=codec), 100.0, (48, 64))
    for f in frames:
        rec.submit(f)
    stats = rec.close()
    assert "writer failed" in stats["error"] and "No space left" in stats["error"]
    assert stats["written"] == 3 and stats["dropped"] == 3 and stats["dropped_frames"] == [[3, 5]]
    assert_recording_exact(rec, frames, expect_indices=[0, 1, 2])


# ---------------------------------------------------------------------------------------------- restarts


SUFFIX = {"ffv1": "mkv", "raw": "raw"}


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_second_recorder_in_the_folder_numbers_on_and_a_replay_sees_both_runs_in_order(tmp_path, codec):
    """A restarted capture node (or a reused --record DIR): the first run's segments stay as they were,
    the second run's follow them, and the file source replays both, in order, with their own rows."""
    from capture.file_source import FileSource
    from capture.source import EndOfStream

    run1 = frames_for(12, fps=10.0, seed=1)  # rotated after 1 s: video_0000 (10 frames), video_0001 (2)
    rec1 = Recorder(tmp_path, cfg(codec=codec, rotate_s=1.0), 10.0, (48, 64))
    for f in run1:
        assert rec1.submit(f)
    assert rec1.close()["written"] == 12
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    run2 = frames_for(5, fps=10.0, seed=2, t0=2 * 10**12)  # the restarted camera counts from 0 again
    rec2 = Recorder(tmp_path, cfg(codec=codec, rotate_s=1.0), 10.0, (48, 64))
    for f in run2:
        assert rec2.submit(f)
    assert rec2.close()["written"] == 5
    assert rec2.first_segment == 2 and rec2.segments == [tmp_path / f"video_0002.{SUFFIX[codec]}"]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name in before} == before
    assert_recording_exact(rec2, run2)
    src = FileSource(str(tmp_path), realtime=False)
    src.open()
    got = []
    try:
        while True:
            got.append(src.read())
    except EndOfStream:
        pass
    finally:
        src.close()
    want = run1 + run2
    assert [(f.index, f.trigger) for f in got] == [(f.index, f.trigger) for f in want]
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g.pixels, w.pixels)


@pytest.mark.parametrize(
    "names, expect",
    [
        ([], 0),
        (["video_0000.mkv", "video_0000.csv"], 1),
        (["video_0002.mkv", "video_0007.csv", "video_12.raw", "other_0099.mkv", "video_x.mkv", "notes.txt"], 13),
        (["video_0003.mkv.part"], 4),
    ],
)
def test_next_segment_number_goes_past_every_file_of_a_segment_name(tmp_path, names, expect):
    for n in names:
        (tmp_path / n).write_bytes(b"")
    assert next_segment_number(tmp_path, "video_") == expect


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
@pytest.mark.parametrize("existing", ["video", "csv"])
def test_a_segment_name_that_exists_is_refused_and_left_as_it_was(tmp_path, monkeypatch, codec, existing):
    """Should the numbering ever pick a taken name (another recorder in the folder), the recorder refuses
    with one line naming the file, and neither the file nor its partner is touched."""
    taken = tmp_path / (f"video_0000.{SUFFIX[codec]}" if existing == "video" else "video_0000.csv")
    taken.write_bytes(b"yesterday's recording")
    monkeypatch.setattr(recorder_module, "next_segment_number", lambda directory, prefix: 0)
    with pytest.raises(RecorderError, match=rf"^{taken}: already exists; the recorder never overwrites"):
        Recorder(tmp_path, cfg(codec=codec), 100.0, (48, 64))
    assert [p.name for p in tmp_path.iterdir()] == [taken.name]
    assert taken.read_bytes() == b"yesterday's recording"


# ---------------------------------------------------------------------------------------------- failing writes


@pytest.fixture
def thread_errors(monkeypatch):
    """Exceptions that escape a thread (the writer must never die with a traceback)."""
    seen = []
    monkeypatch.setattr(threading, "excepthook", lambda args: seen.append(args.exc_value))
    return seen


class FlakyFile:
    """A file-like stand-in for one of the segment's files: its ``n``-th write (from 1) calls ``fail``;
    every write takes at most ``chunk`` bytes (short writes), and ``close`` may raise."""

    def __init__(self, f, fail_at=None, fail=None, chunk=None, close_error=None):
        self.f, self.n, self.fail_at, self.fail, self.chunk, self.close_error = f, 0, fail_at, fail, chunk, close_error

    def write(self, data):
        self.n += 1
        if self.n == self.fail_at:
            return self.fail(self.f, data)
        if self.chunk is not None:
            data = memoryview(data).cast("B")[: self.chunk] if not isinstance(data, str) else data[: self.chunk]
        return self.f.write(data)

    def close(self):
        self.f.close()
        if self.close_error is not None:
            raise self.close_error


def enospc_after_half(f, data):
    """What the kernel does on a disk that fills during a write: part of it lands, then ENOSPC."""
    f.write(data[: len(data) // 2])
    raise OSError(28, "No space left on device")


def takes_nothing(f, data):
    return 0


class PatchedRecorder(Recorder):
    """Wraps the segment's raw file and/or CSV in :class:`FlakyFile` before its first frame."""

    video_kw = None
    csv_kw = None

    def _write_frame(self, seg, frame):
        if self.video_kw is not None and not isinstance(seg.file, FlakyFile):
            seg.file = FlakyFile(seg.file, **self.video_kw)
        if self.csv_kw is not None and not isinstance(seg.csv, FlakyFile):
            seg.csv = FlakyFile(seg.csv, **self.csv_kw)
        super()._write_frame(seg, frame)


def record_with(tmp_path, codec, n=6, video_kw=None, csv_kw=None, shape=(8, 8)):
    rec_cls = type("R", (PatchedRecorder,), {"video_kw": video_kw, "csv_kw": csv_kw})
    frames = frames_for(n, shape=shape)
    rec = rec_cls(tmp_path, cfg(codec=codec), 100.0, shape)
    for f in frames:
        assert rec.submit(f)
    return rec, frames, rec.close()


def test_raw_short_writes_are_completed_so_records_stay_aligned(tmp_path, thread_errors):
    rec, frames, st = record_with(tmp_path, "raw", video_kw=dict(chunk=7), csv_kw=dict(chunk=5))
    assert (st["written"], st["dropped"], st["error"]) == (6, 0, "")
    assert read_raw(rec.segments[0]).torn_bytes == 0
    assert_recording_exact(rec, frames)
    assert thread_errors == []


def test_a_write_that_takes_no_byte_fails_the_recording_and_cuts_the_record_back(tmp_path, thread_errors):
    # writes: prefix 0, pixels 0, prefix 1, pixels 1, prefix 2, pixels 2 (the 6th) takes nothing
    rec, frames, st = record_with(tmp_path, "raw", video_kw=dict(fail_at=6, fail=takes_nothing))
    video = rec.segments[0]
    assert st["error"].startswith(f"writer failed at frame 2: {video}: a write took 0 of the 64 bytes left")
    assert (st["written"], st["dropped_frames"]) == (2, [[2, 5]])
    assert read_raw(video).torn_bytes == 0  # frame 2's prefix is cut off again
    assert_recording_exact(rec, frames, expect_indices=[0, 1])
    assert thread_errors == []


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_enospc_in_the_middle_of_a_csv_row(tmp_path, codec, thread_errors):
    """The disk fills while frame 3's row is written: the half row is cut off, the video does not get
    frame 3, it is counted as dropped, and the error names the CSV."""
    rec, frames, st = record_with(tmp_path, codec, csv_kw=dict(fail_at=4, fail=enospc_after_half))
    csv = rec.segments[0].with_suffix(".csv")
    assert st["error"] == f"writer failed at frame 3: {csv}: No space left on device; recording stopped"
    assert (st["written"], st["dropped"], st["dropped_frames"]) == (3, 3, [[3, 5]])
    text = csv.read_text()
    assert text.endswith("\n") and text.count("\n") == 4
    assert_recording_exact(rec, frames, expect_indices=[0, 1, 2])
    assert thread_errors == []


def test_enospc_in_the_middle_of_a_raw_record_and_again_at_close(tmp_path, thread_errors):
    """The disk fills inside frame 3's pixels, and closing the CSV fails as well (a full disk fails
    flushes): the writer thread survives, frame 3 is counted, the torn record is cut off."""
    rec, frames, st = record_with(tmp_path, "raw", video_kw=dict(fail_at=8, fail=enospc_after_half),
                                  csv_kw=dict(close_error=OSError(28, "No space left on device")))
    video = rec.segments[0]
    assert st["error"] == f"writer failed at frame 3: {video}: No space left on device; recording stopped"
    assert (st["written"], st["dropped"], st["dropped_frames"]) == (3, 3, [[3, 5]])
    assert read_raw(video).torn_bytes == 0
    assert_recording_exact(rec, frames, expect_indices=[0, 1, 2])
    assert thread_errors == []


class StoppingWriter:
    """A cv2.VideoWriter whose output failed at frame ``fail_at`` as FFmpeg fails on a full disk: nothing
    reaches the file after that, not even the trailer, and ``write`` reports nothing."""

    def __init__(self, writer, path, fail_at):
        self.writer, self.path, self.fail_at, self.n, self.size_at_failure = writer, path, fail_at, 0, None

    def write(self, img):
        if self.n == self.fail_at:
            self.size_at_failure = self.path.stat().st_size
        if self.size_at_failure is None:
            self.writer.write(img)
        self.n += 1

    def release(self):
        self.writer.release()
        if self.size_at_failure is not None:
            os.truncate(self.path, self.size_at_failure)


@pytest.mark.parametrize("stall_frames", [30, 10**9])
def test_an_ffv1_writer_that_stops_writing_is_a_failure_and_claims_no_frame_it_lacks(tmp_path, monkeypatch, thread_errors,
                                                                                       stall_frames):
    """FFmpeg's output fails at frame 40 of 100. With a stall limit of 30 frames (a healthy file of these
    frames grows every 12) the recorder notices while writing and stops; with none, closing notices (the
    file has no trailer). Either way written, dropped and the CSV match what the video holds."""
    real = recorder_module._ffv1_writer
    monkeypatch.setattr(recorder_module, "_ffv1_writer", lambda path, *a: StoppingWriter(real(path, *a), path, 40))
    frames = frames_for(100, shape=(256, 256))  # noise: ~70 kB a frame
    rec = Recorder(tmp_path, cfg(codec="ffv1", queue_frames=100), 100.0, (256, 256), stall_frames=stall_frames)
    for f in frames:
        assert rec.submit(f)
    st = rec.close()
    video = rec.segments[0]
    n = sum(1 for _ in read_video(video))
    assert 0 < n < 40 and mkv_frame_count(video) == n and not mkv_is_complete(video)
    assert (st["written"], st["dropped"], st["dropped_frames"]) == (n, 100 - n, [[n, 99]])
    assert f"{video} holds {n} of the " in st["error"] and "\n" not in st["error"]
    assert_recording_exact(rec, frames, expect_indices=list(range(n)))
    if stall_frames == 30:
        m = re.match(rf"writer failed at frame (\d+): {video}: the file has not grown over the last 30 frames", st["error"])
        assert m and 40 < int(m.group(1)) <= 70, st["error"]
    else:
        assert st["error"].startswith(f"writer failed: {video} holds {n} of the 100 frames handed to its writer")
    assert thread_errors == []


def test_flat_frames_do_not_trip_the_ffv1_stall_limit(tmp_path):
    """Flat 256x256 frames (~120 bytes each): FFmpeg first writes to the file after ~2 000 of them,
    well past the 64 frames at which the stall limit is worked out and applied."""
    flat = np.full((256, 256), 9, np.uint8)
    rec = Recorder(tmp_path, cfg(codec="ffv1", queue_frames=3000), 100.0, (256, 256))
    for i in range(3000):
        assert rec.submit(CapturedFrame(flat, i, 10**12 + i * 10**7, 10**12 + i * 10**7 + 1, -1))
    st = rec.close(timeout_s=120)
    assert (st["written"], st["dropped"], st["error"]) == (3000, 0, "")
    video = rec.segments[0]
    assert mkv_is_complete(video) and mkv_frame_count(video) == 3000 and len(read_csv(video.with_suffix(".csv"))) == 3000


@pytest.mark.parametrize("keep", [0.0, 0.001, 0.2, 0.5, 0.93, 1.0])
def test_mkv_frame_count_is_what_a_reader_decodes_from_a_torn_file(tmp_path, keep):
    frames = frames_for(12, shape=(128, 128))
    rec = Recorder(tmp_path / "rec", cfg(codec="ffv1"), 100.0, (128, 128))
    for f in frames:
        rec.submit(f)
    rec.close()
    data = rec.segments[0].read_bytes()
    torn = tmp_path / "torn.mkv"
    torn.write_bytes(data[: int(len(data) * keep)])
    n = mkv_frame_count(torn)
    assert n == (sum(1 for _ in read_video(torn)) if keep > 0.01 else 0)
    assert mkv_is_complete(torn) == (keep == 1.0)
    assert n == 12 if keep == 1.0 else n < 12


def test_mkv_checks_on_files_that_are_not_matroska(tmp_path):
    p = tmp_path / "x.mkv"
    p.write_bytes(b"not a video at all")
    assert (mkv_frame_count(p), mkv_is_complete(p)) == (0, False)
    assert (mkv_frame_count(tmp_path / "missing.mkv"), mkv_is_complete(tmp_path / "missing.mkv")) == (0, False)


def test_submit_checks_the_frame(tmp_path):
    rec = Recorder(tmp_path, cfg(), 100.0, (48, 64))
    with pytest.raises(ValueError, match="frame 0: expected"):
        rec.submit(frames_for(1, shape=(10, 10))[0])
    rec.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(fps=0.0), "fps"), (dict(shape=(0, 5)), "shape"), (dict(dtype=np.float32), "dtype")],
)
def test_recorder_validates(tmp_path, kwargs, match):
    args = dict(fps=100.0, shape=(48, 64), dtype=np.uint8) | kwargs
    with pytest.raises(ValueError, match=match):
        Recorder(tmp_path, cfg(), args["fps"], args["shape"], args["dtype"])


def test_estimates():
    rec_bytes = raw_record_dtype((512, 640), np.uint8).itemsize
    assert rec_bytes == 512 * 640 + 32
    assert estimate_gb_per_hour(200.0, (512, 640), np.uint8, "raw") == pytest.approx((rec_bytes + 48) * 200 * 3600 / 1e9)
    flat = np.full((512, 640), 77, np.uint8)  # FFV1 compresses a flat frame to almost nothing
    assert estimate_gb_per_hour(200.0, (512, 640), np.uint8, "ffv1", sample=flat) < 0.1 * estimate_gb_per_hour(200.0, (512, 640), np.uint8, "raw")


def test_read_raw_rejects_other_files(tmp_path):
    p = tmp_path / "x.raw"
    p.write_bytes(b"not a recording")
    with pytest.raises(RecorderError, match="not a vfish raw"):
        read_raw(p)
    p.write_bytes(raw_header((4, 4), np.uint8, 30.0) + bytes(10))  # a torn first record
    r = read_raw(p)
    assert len(r) == 0 and r.torn_bytes == 10 and r.shape == (4, 4) and r.fps == 30.0


# ---------------------------------------------------------------------------------------------- killed mid-run

WRITER = textwrap.dedent(
    """
    import signal, sys, time
    import numpy as np
    from capture.recorder import Recorder
    from capture.source import CapturedFrame
    from rig.config import RecordConfig
    codec, folder, handle_term = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
    if handle_term:
        signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    rec = Recorder(folder, RecordConfig(codec=codec, min_free_mb=0), 100.0, (96, 128), np.uint8)
    try:
        i = 0
        while True:
            px = np.random.default_rng(i).integers(0, 256, (96, 128)).astype(np.uint8)
            rec.submit(CapturedFrame(px, i, 10**12 + i, 10**12 + i + 5, i))
            i += 1
            time.sleep(0.004)
    finally:
        rec.close()
    """
)


def start_writer(tmp_path, codec, handle_term):
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    folder = tmp_path / "rec"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    proc = subprocess.Popen([sys.executable, str(script), codec, str(folder), "1" if handle_term else "0"], env=env)
    csv = folder / "video_0000.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for frames on disk, not a fixed time
        if csv.exists() and csv.read_text().count("\n") > 150:
            return proc, folder
        assert proc.poll() is None, "writer exited early"
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("writer wrote nothing")


def check_prefix_exact(folder, codec):
    video = folder / f"video_0000.{'mkv' if codec == 'ffv1' else 'raw'}"
    rows = read_csv(video.with_suffix(".csv"))
    px = read_segment(video)
    assert len(px) > 0 and len(px) <= len(rows)
    for p, row in zip(px, rows):
        assert np.array_equal(p, np.random.default_rng(int(row[0])).integers(0, 256, (96, 128)).astype(np.uint8))
    return len(px), len(rows)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_sigterm_leaves_complete_files(tmp_path, codec):
    proc, folder = start_writer(tmp_path, codec, handle_term=True)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 0
    n_video, n_rows = check_prefix_exact(folder, codec)
    assert n_video == n_rows  # closed cleanly: every frame of the CSV is in the video


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_sigkill_leaves_readable_files(tmp_path, codec):
    proc, folder = start_writer(tmp_path, codec, handle_term=False)
    proc.kill()
    proc.wait(30)
    n_video, n_rows = check_prefix_exact(folder, codec)
    if codec == "raw":
        assert n_rows - n_video <= 1  # unbuffered raw: at most the frame being written is torn


def test_close_with_a_deadline_finishes_the_file_and_counts_the_rest(tmp_path):
    """A writer far behind (a slow disk) asked to close in 0.6 s: it stops in time, the file it had is
    complete and readable, and every frame it did not write is counted by index."""
    import time as _time

    from capture.source import CapturedFrame as _CF
    from rig.config import RecordConfig as _RC

    class SlowRecorder(Recorder):
        def _write_frame(self, seg, frame):
            _time.sleep(0.05)
            super()._write_frame(seg, frame)

    rec = SlowRecorder(tmp_path, _RC(codec="raw", queue_frames=500, min_free_mb=0), fps=100.0, shape=(32, 32))
    for i in range(200):
        assert rec.submit(_CF(np.full((32, 32), i % 256, np.uint8), i, i * 10_000_000, i * 10_000_000 + 1))
    t0 = _time.monotonic()
    st = rec.close(timeout_s=0.6)
    assert _time.monotonic() - t0 < 1.0
    assert st["written"] + st["dropped"] == 200 and st["dropped"] > 0
    assert st["dropped_frames"][-1][1] == 199
    recording = read_raw(rec.segments[0])
    assert len(recording) == st["written"]
    np.testing.assert_array_equal(recording.pixels[3], np.full((32, 32), 3, np.uint8))
