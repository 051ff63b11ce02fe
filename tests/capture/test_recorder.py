"""The recorder: bit-exact files with timestamps, rotation, drops counted exactly, disk checks, crashes."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from capture.recorder import (
    CSV_HEADER,
    Recorder,
    RecorderError,
    estimate_gb_per_hour,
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
