"""The recorder: bit-exact files with timestamps, roi crops and keyframes, the plan at the start, rotation,
drops and stops counted exactly, disk checks, crashes."""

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

import capture.recorder as recorder_module
from capture.recorder import (
    CSV_HEADER,
    Plan,
    Recorder,
    RecorderError,
    RecordingError,
    estimate,
    estimate_gb_per_hour,
    next_segment_number,
    raw_header,
    raw_record_dtype,
    read_csv,
    read_raw,
)
from capture.recorder.roi import CropFinder
from capture.source import CapturedFrame
from rig.config import RecordConfig
from rig.video import VideoReader

SUFFIX = {"ffv1": "mkv", "raw": "raw"}


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    """Disk rates kept by a recording go to this test's folder, not the user's cache."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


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


def fixed(codec="ffv1", mode="full", shape=(48, 64), roi_px=320, queue=256, allow_drops=False):
    return Plan.fixed(codec, mode, shape, roi_px, queue, allow_drops)


def recorder(tmp_path, codec="ffv1", shape=(48, 64), fps=100.0, dtype=np.uint8, mode="full", roi_px=320, queue=256,
             allow_drops=False, cls=Recorder, **kw):
    config = cfg(codec=codec, mode=mode, roi_px=roi_px, **{k: v for k, v in kw.items() if k in RecordConfig.__dataclass_fields__})
    extra = {k: v for k, v in kw.items() if k not in RecordConfig.__dataclass_fields__}
    return cls(tmp_path, config, fps, shape, dtype, plan=fixed(codec, mode, shape, roi_px, queue, allow_drops), **extra)


def read_back(folder):
    """Every frame of a recording folder as (stamp, pixels, roi)."""
    with VideoReader(folder) as r:
        return [(f.stamp, f.pixels, f.roi) for f in r]


def assert_recording_exact(folder, frames, expect_indices=None, epoch=0):
    """Every written frame in the files, bit-exact and in order, each with its CSV row."""
    got = read_back(folder)
    by_index = {f.index: f for f in frames}
    indices = [stamp[1] for stamp, _, _ in got]
    assert indices == (expect_indices if expect_indices is not None else [f.index for f in frames])
    for stamp, px, roi in got:
        f = by_index[stamp[1]]
        assert stamp == (epoch, f.index, f.trigger, f.t_exposure_ns, f.t_captured_ns)
        assert roi is None and px.dtype == f.pixels.dtype and np.array_equal(px, f.pixels), f"frame {f.index} not bit-exact"


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_every_frame_bit_exact_with_timestamps(tmp_path, codec, dtype):
    frames = frames_for(30, dtype=dtype)
    rec = recorder(tmp_path, codec, dtype=dtype, epoch=7)
    assert all(rec.submit(f) for f in frames)
    stats = rec.close()
    assert (stats["written"], stats["dropped"], stats["segments"], stats["error"]) == (30, 0, 1, "")
    assert rec.segments == [tmp_path / f"video_0000.{SUFFIX[codec]}"]
    assert_recording_exact(tmp_path, frames, epoch=7)
    assert CSV_HEADER == "epoch,frame,trigger,t_exposure_ns,t_captured_ns,roi_x,roi_y\n"  # ARCHITECTURE.md, Files
    assert (tmp_path / "video_0000.csv").read_text().startswith(CSV_HEADER)
    assert stats["bytes"] == sum(p.stat().st_size for p in tmp_path.iterdir())


def test_ffv1_presentation_times_are_the_exposures_in_milliseconds(tmp_path):
    import av

    frames = frames_for(5, fps=30.0)
    rec = recorder(tmp_path, "ffv1", fps=30.0)
    for f in frames:
        rec.submit(f)
    rec.close()
    with av.open(str(rec.segments[0])) as c:
        pts = [p.pts for p in c.demux(c.streams.video[0]) if p.size]
    assert pts == [0, 33, 67, 100, 133]


def test_the_copy_is_taken_at_submit(tmp_path):
    """The capture ring reuses its slots: pixels changed after submit do not reach the recording."""
    frames = frames_for(3)
    rec = recorder(tmp_path, "ffv1")
    want = [f.pixels.copy() for f in frames]
    for f in frames:
        rec.submit(f)
        f.pixels[:] = 0
    rec.close()
    assert [np.array_equal(px, w) for (_, px, _), w in zip(read_back(tmp_path), want)] == [True] * 3


# ---------------------------------------------------------------------------------------------- roi mode


def fish_frames(n, shape=(240, 320), fps=100.0, t0=10**12, start=(40, 60), step=(3, 1), lost=()):
    """A bright tank with a dark 20x12 px fish moving ``step`` px a frame, sensor noise; in the frames
    ``lost`` the fish is gone (the crop is lost)."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        px = np.clip(200 + rng.normal(0, 2, shape), 0, 255).astype(np.uint8)
        if i not in lost:
            x, y = start[0] + step[0] * i, start[1] + step[1] * i
            px[y:y + 12, x:x + 20] = 40
        out.append(CapturedFrame(px, i, t0 + int(i * 1e9 / fps), t0 + int(i * 1e9 / fps) + 3, -1))
    return out


def test_roi_crops_hold_the_fish_bit_exact_and_whole_frames_come_back(tmp_path):
    frames = fish_frames(60)
    rec = recorder(tmp_path, "ffv1", shape=(240, 320), mode="roi", roi_px=64, keyframe_s=0.2)
    for f in frames:
        assert rec.submit(f)
    st = rec.close()
    assert (st["written"], st["mode"], st["error"]) == (60, "roi", "")
    got = read_back(tmp_path)
    assert [s[1] for s, _, _ in got] == list(range(60))
    keys = [s[1] for s, _, roi in got if roi is None]
    assert keys == [0, 20, 40]  # the first frame (no background yet), then every 0.2 s
    assert st["keyframes"] == 3 and st["crops"] == 57
    for (stamp, px, roi), f in zip(got, frames):
        assert px.shape == (240, 320)
        if roi is None:
            np.testing.assert_array_equal(px, f.pixels)
            continue
        x, y, w, h = roi
        assert (w, h) == (64, 64)
        np.testing.assert_array_equal(px[y:y + h, x:x + w], f.pixels[y:y + h, x:x + w])
        fx, fy = 40 + 3 * stamp[1], 60 + stamp[1]
        assert x <= fx and fx + 20 <= x + w and y <= fy and fy + 12 <= y + h  # the fish is in its crop
    rows = read_csv(tmp_path / "video_0000.csv")
    assert [tuple(r[5:]) == (-1, -1) for r in rows] == [i in keys for i in range(60)]


def test_a_lost_crop_brings_a_keyframe_at_most_every_tenth_of_a_second(tmp_path):
    lost = set(range(30, 60))  # the fish leaves for 0.3 s at 100 fps
    frames = fish_frames(80, lost=lost)
    rec = recorder(tmp_path, "ffv1", shape=(240, 320), mode="roi", roi_px=64, keyframe_s=10.0)
    for f in frames:
        rec.submit(f)
    rec.close()
    keys = [s[1] for s, _, roi in read_back(tmp_path) if roi is None]
    assert keys == [0, 30, 40, 50]  # at frame 30 the fish is gone; then every 10 frames while it is


def test_roi_segments_each_start_with_a_whole_frame(tmp_path):
    frames = fish_frames(50, fps=20.0)
    rec = recorder(tmp_path, "ffv1", shape=(240, 320), fps=20.0, mode="roi", roi_px=64, keyframe_s=100.0, rotate_s=1.0)
    for f in frames:
        rec.submit(f)
    rec.close()
    assert len(rec.segments) == 3
    for seg in rec.segments:
        rows = read_csv(seg.with_suffix(".csv"))
        assert tuple(rows[0, 5:]) == (-1, -1) and (rows[1:, 5] >= 0).all()
        with VideoReader(seg) as r:
            assert r.mode == "roi" and len(list(r)) == len(rows)


def test_a_frame_no_larger_than_the_crop_is_recorded_whole(tmp_path):
    rec = recorder(tmp_path, "ffv1", shape=(48, 64), mode="roi", roi_px=320)
    assert rec.plan.mode == "full" and rec.plan.crop is None
    rec.close()


def test_the_crop_finder_follows_a_dark_fish_and_ignores_a_paler_blob():
    frames = fish_frames(20)
    for f in frames:
        f.pixels[180:200, 250:290] = 150  # a larger, paler distractor
    finder = CropFinder((240, 320), (64, 64), 100.0)
    found = [finder.find(f.pixels) for f in frames]
    assert found[0] is None  # no background yet
    for i, xy in enumerate(found[2:], start=2):
        assert xy is not None and xy[0] <= 40 + 3 * i and 40 + 3 * i + 20 <= xy[0] + 64


# ---------------------------------------------------------------------------------------------- the plan


def test_plan_measures_ffv1_and_takes_it_when_it_keeps_up(tmp_path, monkeypatch):
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (2.0, 1000.0))
    monkeypatch.setattr(estimate, "measure_disk", lambda *a: pytest.fail("the disk measured though FFV1 keeps up"))
    p = estimate.plan(cfg(mode="full"), 200.0, (512, 640), np.uint8, None, tmp_path)
    assert (p.codec, p.mode, p.sustained_fps, p.queue_frames) == ("ffv1", "full", 500.0, 250)  # 0.5 s at 500 fps


@pytest.mark.parametrize("cores, threads, expect_ms", [
    (2, 2, 6.0),  # a 2-core rig: one core for the encoder, at its one-thread rate
    (16, 16, 1.0),  # half of 16 cores at the one-thread rate, as fast as the burst
    (16, 4, 2.0),  # 4 slice threads: 4 cores at most
    (2, 1, 6.0),  # one thread is measured once
])
def test_ffv1_rate_counts_the_cores_the_encoder_has_while_the_rig_runs(monkeypatch, cores, threads, expect_ms):
    calls = []

    def measure(image, n, budget_s=0.15):
        calls.append(n)
        return (8.0 if cores == 16 else 6.0) / (min(n, 8) if cores == 16 else n), 1000.0 + n

    monkeypatch.setattr(estimate, "measure_ffv1", measure)
    monkeypatch.setattr(estimate.os, "cpu_count", lambda: cores)
    ms, nbytes = estimate.measure_ffv1_rate(np.zeros((8, 8), np.uint8), threads)
    assert ms == pytest.approx(expect_ms) and nbytes == 1000.0 + threads  # the bytes as the recorder writes them
    assert calls == ([threads, 1] if threads > 1 else [1])


@pytest.mark.parametrize("disk_mb_s, expect", [(1000.0, "raw"), (10.0, None)])
def test_plan_falls_back_to_raw_then_refuses_naming_the_rates(tmp_path, monkeypatch, disk_mb_s, expect):
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (25.0, 1000.0))  # 40 fps
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: disk_mb_s)
    if expect:
        p = estimate.plan(cfg(mode="full"), 200.0, (512, 640), np.uint8, None, tmp_path)
        assert (p.codec, p.mode) == ("raw", "full") and p.queue_frames == int(0.5 * 1000e6 / (512 * 640 + 32))
        return
    with pytest.raises(RecorderError, match=r"^recording 640x512 at 200 fps cannot keep up on this machine: FFV1 \(full\) "
                                            r"holds 40 fps, the disk takes raw frames at 31 fps \(10 MB/s, the start's 16 MB write test "
                                            r"\(fsync included\)\).*allow_drops = true"):
        estimate.plan(cfg(mode="full"), 200.0, (512, 640), np.uint8, None, tmp_path)
    p = estimate.plan(cfg(mode="full", allow_drops=True), 200.0, (512, 640), np.uint8, None, tmp_path)
    assert (p.codec, p.allow_drops, p.queue_frames) == ("ffv1", True, 20)


def test_plan_in_roi_mode_counts_crops_and_keyframes(tmp_path, monkeypatch):
    times = {(320, 320): (1.0, 100.0), (1024, 1280): (20.0, 5000.0)}
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: times[image.shape])
    monkeypatch.setattr(estimate, "measure_find", lambda finder, image, n=20: 0.5)
    p = estimate.plan(cfg(), 200.0, (1024, 1280), np.uint8, None, tmp_path)
    # a second: 198 crops (1.5 ms) and 2 whole frames (20.5 ms)
    assert (p.codec, p.mode, p.crop) == ("ffv1", "roi", (320, 320))
    assert p.sustained_fps == pytest.approx(200 * 1e3 / (198 * 1.5 + 2 * 20.5))


def test_the_real_measurement_runs(tmp_path):
    p = estimate.plan(cfg(mode="full"), 10.0, (48, 64), np.uint8, frames_for(1)[0].pixels, tmp_path)
    assert p.codec == "ffv1" and p.measured["encode_ms_whole"] > 0 and p.gb_per_hour > 0


# ---------------------------------------------------------------------------------------------- rotation, queue


def test_rotation_by_duration(tmp_path):
    frames = frames_for(25, fps=10.0)
    rec = recorder(tmp_path, "ffv1", fps=10.0, rotate_s=1.0)
    for f in frames:
        rec.submit(f)
    rec.close()
    assert [len(read_csv(p.with_suffix(".csv"))) for p in rec.segments] == [10, 10, 5]
    assert_recording_exact(tmp_path, frames)


def test_rotation_by_size(tmp_path):
    frames = frames_for(10, shape=(512, 512))  # 262 176 bytes a record: the 4th passes 1 MB
    rec = recorder(tmp_path, "raw", shape=(512, 512), rotate_mb=1)
    for f in frames:
        rec.submit(f)
    rec.close()
    assert [len(read_raw(p)) for p in rec.segments] == [4, 4, 2]
    assert_recording_exact(tmp_path, frames)


class GatedRecorder(Recorder):
    """The writer blocks on its first frame until released, so the queue fills deterministically."""

    def __init__(self, *a, **kw):
        self.entered, self.release = threading.Event(), threading.Event()
        super().__init__(*a, **kw)

    def _write_frame(self, seg, item):
        self.entered.set()
        assert self.release.wait(30)
        super()._write_frame(seg, item)


def test_with_allow_drops_a_full_queue_drops_frames_counted_by_index(tmp_path):
    frames = frames_for(12)
    rec = recorder(tmp_path, "ffv1", queue=4, allow_drops=True, cls=GatedRecorder)
    assert rec.submit(frames[0])
    assert rec.entered.wait(30)
    accepted = [rec.submit(f) for f in frames[1:]]
    assert accepted == [True] * 4 + [False] * 7  # never blocks: 4 queued, the rest dropped at once
    rec.release.set()
    stats = rec.close()
    assert stats["dropped"] == 7 and stats["dropped_queue_full"] == 7 and stats["error"] == ""
    assert stats["dropped_frames"] == [[5, 11]]
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2, 3, 4])


def test_a_writer_that_falls_behind_stops_the_recording_cleanly_saying_when_and_why(tmp_path):
    frames = frames_for(12)
    rec = recorder(tmp_path, "ffv1", queue=4, cls=GatedRecorder)
    assert rec.submit(frames[0]) and rec.entered.wait(30)
    accepted = [rec.submit(f) for f in frames[1:]]
    assert accepted == [True] * 4 + [False] * 7
    assert rec.stopped and rec.stopped_at["frame"] == 5
    rec.release.set()
    stats = rec.close()
    assert "the writer fell behind" in stats["error"] and "recording stopped at frame 5, " in stats["error"]
    assert stats["dropped_frames"] == [[5, 11]] and stats["written"] == 5
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2, 3, 4])  # what was queued is written, complete


def stall_window(rec, monkeypatch, cpu_s, wait_s, frames=50, wall_s=1.0):
    """As if, over the last ``wall_s`` before now, the gated writer had written ``frames`` frames, ``cpu_s``
    on a core and ``wait_s`` waiting for one (the rest blocked: the gate stands in for a slow write)."""
    from capture.recorder import disk

    rec._marks.clear()
    rec._marks.append((time.monotonic_ns() - int(wall_s * 1e9), rec.written - frames, (0, 0), rec._idle_ns))
    monkeypatch.setattr(disk, "thread_sched", lambda tid: (int(cpu_s * 1e9), int(wait_s * 1e9)))


def fall_behind(rec, frames):
    assert [rec.submit(f) for f in frames[1:]] == [True] * 4 + [False] * 7
    rec.release.set()
    return rec.close()


def test_a_raw_recording_the_disk_held_back_keeps_its_rate_and_the_next_start_goes_by_it(tmp_path, monkeypatch):
    frames = frames_for(12, shape=(512, 640))
    rec = recorder(tmp_path / "rec", "raw", shape=(512, 640), queue=4, cls=GatedRecorder)
    assert rec.submit(frames[0]) and rec.entered.wait(30)
    stall_window(rec, monkeypatch, cpu_s=0.1, wait_s=0.02)  # blocked 88 % of the second: the disk's stall
    stats = fall_behind(rec, frames)
    assert "the disk: the writer blocked 88 %, on a core 10 %, waiting for a core 2 % of 1.0 s" in stats["error"]
    kept = estimate.cached_disk(tmp_path / "rec")
    assert kept["mb_s"] == pytest.approx(50 * (512 * 640 + 32 + 48) / 1e6, abs=0.1)
    assert kept["how"].startswith("640x512 at 100 fps, the writer blocked 88 %")
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (25.0, 1000.0))
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: 2000.0)  # the short test overstates it
    with pytest.raises(RecorderError, match=r"the disk takes raw frames at 50 fps \(16 MB/s, remembered in .*record-disk\.json "
                                            r"from a raw recording that fell behind .*the start's test said 2000 MB/s"):
        estimate.plan(cfg(mode="full"), 200.0, (512, 640), np.uint8, None, tmp_path / "rec")


def test_a_cpu_starved_raw_writer_keeps_no_disk_figure_and_leaves_a_good_one_alone(tmp_path, monkeypatch):
    frames = frames_for(12, shape=(512, 640))
    (tmp_path / "rec").mkdir()
    estimate.remember_disk_mb_s(tmp_path / "rec", 1100.0, "a disk-bound stall")
    rec = recorder(tmp_path / "rec", "raw", shape=(512, 640), queue=4, cls=GatedRecorder)
    assert rec.submit(frames[0]) and rec.entered.wait(30)
    stall_window(rec, monkeypatch, cpu_s=0.3, wait_s=0.6)  # runnable 60 % of the time, no core free
    stats = fall_behind(rec, frames)
    assert ("the writer blocked 10 %, on a core 30 %, waiting for a core 60 % of 1.0 s: the machine was busy, not the disk; "
            "the disk figure is not kept") in stats["error"]
    assert estimate.cached_disk(tmp_path / "rec")["mb_s"] == 1100.0


def test_a_writer_neither_starved_nor_blocked_keeps_no_disk_figure(tmp_path, monkeypatch):
    frames = frames_for(12, shape=(512, 640))
    rec = recorder(tmp_path / "rec", "raw", shape=(512, 640), queue=4, cls=GatedRecorder)
    assert rec.submit(frames[0]) and rec.entered.wait(30)
    stall_window(rec, monkeypatch, cpu_s=0.8, wait_s=0.1)  # busy on its core: the CPU's, not the disk's
    assert "not held back by the disk; the disk figure is not kept" in fall_behind(rec, frames)["error"]
    assert estimate.cached_disk(tmp_path / "rec") is None


@pytest.mark.parametrize("wall, cpu, wait, idle, expect", [
    (1.0, 0.1, 0.05, 0.0, 20.0),  # blocked 85 %: 20 MB in the second
    (2.0, 0.2, 0.1, 0.2, 10.0),  # blocked 75 % of 2 s, some of it waiting for frames (not blocked)
    (1.0, 0.1, 0.3, 0.0, None),  # waited 30 % for a core: a busy machine
    (1.0, 0.4, 0.1, 0.2, None),  # blocked 30 %: not the disk
    (0.0, 0.0, 0.0, 0.0, None),
])
def test_disk_stall_is_the_disks_only_when_the_writer_was_blocked_with_cores_free(wall, cpu, wait, idle, expect):
    from capture.recorder import disk

    mb_s, seen = disk.disk_stall(wall, cpu, wait, idle, 20e6)
    assert mb_s == (pytest.approx(expect) if expect else None) and seen


def test_a_bare_disk_figure_kept_before_whose_stall_was_known_is_not_used(tmp_path, monkeypatch):
    """``{"vm:65024": 62.2}`` was learned from a CPU-starved run and refused every raw start after it."""
    from capture.recorder import disk

    cache = tmp_path / "cache" / "vfish" / "record-disk.json"
    cache.parent.mkdir(parents=True)
    cache.write_text(f'{{"{disk._disk_key(tmp_path)}": 62.2}}')
    assert estimate.cached_disk(tmp_path) is None
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (25.0, 1000.0))
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: 1100.0)
    p = estimate.plan(cfg(mode="full"), 200.0, (512, 640), np.uint8, None, tmp_path)
    assert p.codec == "raw" and p.measured["disk_mb_s"] == 1100.0
    assert disk.disk_figure_note(p.measured) == ("disk figure used: 1100 MB/s, the start's 16 MB write test (fsync included)")


GB = 1e3  # MB


def fake_free(monkeypatch, free_mb):
    """The recording's disk has ``free_mb`` free, as ``shutil.disk_usage`` says."""
    import shutil

    monkeypatch.setattr(shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(500 * GB * 1e6, 0, int(free_mb * 1e6)))


def slow_ffv1_fast_disk(monkeypatch):
    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (25.0, 1000.0))  # 40 fps
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: 1100.0)


def test_a_planned_full_recording_that_will_not_fit_is_refused_naming_rates_sizes_space_and_options(tmp_path, monkeypatch):
    slow_ffv1_fast_disk(monkeypatch)
    fake_free(monkeypatch, 62 * GB)
    with pytest.raises(estimate.SpaceError) as err:
        Recorder(tmp_path, cfg(mode="full", min_free_mb=500), 200.0, (1024, 1280), planned_s=600.0)
    assert str(err.value) == (
        f"recording 1280x1024 at 200 fps as raw (full) for the planned 10 min needs about 157.3 GB (944 GB per hour; "
        f"FFV1 holds 40 fps, the disk takes 1100 MB/s (the start's 64 MB write test (fsync included))), but {tmp_path} has "
        f"61.5 GB free (less [record] min_free_mb = 500), enough for about 4 min: use [record] mode = \"roi\", a smaller "
        f"frame size or rate, fewer minutes or a folder on another disk ([record] dir)")
    assert not list(tmp_path.glob("video_*"))  # nothing started


def test_a_planned_recording_that_fits_starts_and_one_without_a_length_warns_when_space_is_short(tmp_path, monkeypatch, caplog):
    slow_ffv1_fast_disk(monkeypatch)
    fake_free(monkeypatch, 62 * GB)
    rec = Recorder(tmp_path / "a", cfg(mode="full"), 200.0, (1024, 1280), planned_s=180.0)  # 47 GB of 62
    assert rec.close()["warning"] == ""
    rec = Recorder(tmp_path / "b", cfg(mode="full", planned_s=0.0), 200.0, (1024, 1280))
    assert rec.close()["warning"].startswith(f"recording 1280x1024 at 200 fps as raw (full): {tmp_path / 'b'} has 62.0 GB "
                                             f"free (less [record] min_free_mb = 0), enough for about 4 min at about 944 GB "
                                             f"per hour")
    assert "it stops cleanly when the disk is full" in caplog.text
    fake_free(monkeypatch, 200 * GB)  # 13 min: no warning
    assert Recorder(tmp_path / "c", cfg(mode="full"), 200.0, (1024, 1280)).close()["warning"] == ""


def test_the_record_config_gives_the_planned_length(tmp_path, monkeypatch):
    slow_ffv1_fast_disk(monkeypatch)
    fake_free(monkeypatch, 62 * GB)
    with pytest.raises(estimate.SpaceError, match="for the planned 10 min needs about 157.3 GB"):
        Recorder(tmp_path, cfg(mode="full", planned_s=600.0), 200.0, (1024, 1280))


@pytest.mark.parametrize("record", [True, False])  # without --record: for a `vfish control record start`
@pytest.mark.parametrize("argv, planned", [(["--seconds", "600"], 600.0), ([], 0.0)])
def test_vfish_sim_with_seconds_plans_the_recordings_length(tmp_path, monkeypatch, record, argv, planned):
    from rig import launch_cli

    seen = []
    monkeypatch.setattr(launch_cli, "_launch_session", lambda config, args: seen.append(config) or 0)
    assert launch_cli.sim_main([*(["--record", str(tmp_path / "s")] if record else []), *argv]) == 0
    assert seen[0].record.enabled == record and seen[0].record.planned_s == planned


def test_bench_record_full_at_1280x1024_200_fps_for_10_minutes_is_refused_at_start_on_a_small_disk(tmp_path, monkeypatch):
    from capture.recorder.bench import bench

    slow_ffv1_fast_disk(monkeypatch)
    fake_free(monkeypatch, 62 * GB)
    c = bench(1280, 1024, 200.0, 600.0, mode="full", directory=tmp_path / "rec").to_dict()["counts"]
    assert c["refused"].startswith("recording 1280x1024 at 200 fps as raw (full) for the planned 10 min needs about 157.3 GB")
    assert c["frames_in"] == 0


def test_refuses_to_start_without_disk(tmp_path):
    with pytest.raises(RecorderError, match="min_free_mb = 500"):
        Recorder(tmp_path, cfg(min_free_mb=500), 100.0, (48, 64), disk_free_mb=lambda: 120.0, plan=fixed())


def test_stops_cleanly_when_the_disk_fills(tmp_path):
    free = iter([1000.0, 1000.0, 1000.0, 1000.0, 10.0])
    frames = frames_for(8)
    rec = Recorder(tmp_path, cfg(min_free_mb=100), 100.0, (48, 64), disk_free_mb=lambda: next(free, 10.0),
                   check_every_s=0.0, plan=fixed())
    for f in frames[:6]:
        rec.submit(f)
    deadline = time.monotonic() + 30
    while not rec.stopped and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.stopped
    assert rec.submit(frames[6]) is False and rec.submit(frames[7]) is False
    stats = rec.close()
    assert "disk nearly full" in stats["error"] and "frame 3" in stats["error"] and stats["stopped_at"]["frame"] == 3
    assert stats["written"] == 3 and stats["dropped_frames"] == [[3, 7]]
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2])


class CrashingRecorder(Recorder):
    def _write_frame(self, seg, item):
        if item.index == 3:
            raise OSError(28, "No space left on device")
        super()._write_frame(seg, item)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_writer_crash_leaves_what_was_written_readable(tmp_path, codec):
    frames = frames_for(6)
    rec = recorder(tmp_path, codec, cls=CrashingRecorder)
    for f in frames:
        rec.submit(f)
    stats = rec.close()
    assert "writer failed" in stats["error"] and "No space left" in stats["error"]
    assert stats["written"] == 3 and stats["dropped"] == 3 and stats["dropped_frames"] == [[3, 5]]
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2])


# ---------------------------------------------------------------------------------------------- restarts


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_a_second_recorder_in_the_folder_numbers_on_and_a_replay_sees_both_runs_in_order(tmp_path, codec):
    """A restarted capture node (or a reused --record DIR): the first run's segments stay as they were,
    the second run's follow them, and the file source replays both, in order, with their own rows."""
    from capture.file_source import FileSource
    from capture.source import EndOfStream

    run1 = frames_for(12, fps=10.0, seed=1)  # rotated after 1 s: video_0000 (10 frames), video_0001 (2)
    rec1 = recorder(tmp_path, codec, fps=10.0, rotate_s=1.0)
    for f in run1:
        assert rec1.submit(f)
    assert rec1.close()["written"] == 12
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    run2 = frames_for(5, fps=10.0, seed=2, t0=2 * 10**12)  # the restarted camera counts from 0 again
    rec2 = recorder(tmp_path, codec, fps=10.0, rotate_s=1.0)
    for f in run2:
        assert rec2.submit(f)
    assert rec2.close()["written"] == 5
    assert rec2.first_segment == 2 and rec2.segments == [tmp_path / f"video_0002.{SUFFIX[codec]}"]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name in before} == before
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
    assert [f.trigger for f in got] == [f.trigger for f in want]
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
    from capture.recorder import writer

    taken = tmp_path / (f"video_0000.{SUFFIX[codec]}" if existing == "video" else "video_0000.csv")
    taken.write_bytes(b"yesterday's recording")
    monkeypatch.setattr(writer, "next_segment_number", lambda directory, prefix: 0)
    with pytest.raises(RecorderError, match=rf"^{taken}: already exists; the recorder never overwrites"):
        recorder(tmp_path, codec)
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
    """A stand-in for one of the segment's files: its ``n``-th write (from 1) calls ``fail``; every write
    takes at most ``chunk`` bytes (short writes), and ``close`` may raise. Seeks go to the real file."""

    def __init__(self, f, fail_at=None, fail=None, chunk=None, close_error=None):
        self.f, self.n, self.fail_at, self.fail, self.chunk, self.close_error = f, 0, fail_at, fail, chunk, close_error
        self.name = f.name

    def write(self, data):
        self.n += 1
        if self.fail_at is not None and self.n >= self.fail_at:
            return self.fail(self.f, data)
        if self.chunk is not None:
            data = memoryview(data).cast("B")[: self.chunk]
        return self.f.write(data)

    def seek(self, *a):
        return self.f.seek(*a)

    def tell(self):
        return self.f.tell()

    def close(self):
        self.f.close()
        if self.close_error is not None:
            raise self.close_error


def enospc_after_half(f, data):
    """What the kernel does on a disk that fills during a write: part of it lands, then ENOSPC."""
    f.write(memoryview(data).cast("B")[: len(data) // 2])
    raise OSError(28, "No space left on device")


def takes_nothing(f, data):
    return 0


class PatchedRecorder(Recorder):
    """Wraps the raw segment's video file and/or CSV in :class:`FlakyFile` before its first frame."""

    video_kw = None
    csv_kw = None

    def _write_frame(self, seg, item):
        if self.video_kw is not None and not isinstance(seg.file, FlakyFile):
            seg.file = FlakyFile(seg.file, **self.video_kw)
        if self.csv_kw is not None and not isinstance(seg.csv, FlakyFile):
            seg.csv = FlakyFile(seg.csv, **self.csv_kw)
        super()._write_frame(seg, item)


def record_with(tmp_path, codec, n=6, video_kw=None, csv_kw=None, shape=(8, 8)):
    rec_cls = type("R", (PatchedRecorder,), {"video_kw": video_kw, "csv_kw": csv_kw})
    frames = frames_for(n, shape=shape)
    rec = recorder(tmp_path, codec, shape=shape, cls=rec_cls)
    for f in frames:
        assert rec.submit(f)
    return rec, frames, rec.close()


def test_raw_short_writes_are_completed_so_records_stay_aligned(tmp_path, thread_errors):
    rec, frames, st = record_with(tmp_path, "raw", video_kw={"chunk": 7}, csv_kw={"chunk": 5})
    assert (st["written"], st["dropped"], st["error"]) == (6, 0, "")
    assert read_raw(rec.segments[0]).torn_bytes == 0
    assert_recording_exact(tmp_path, frames)
    assert thread_errors == []


def test_a_write_that_takes_no_byte_fails_the_recording_and_cuts_the_record_back(tmp_path, thread_errors):
    # writes: prefix 0, pixels 0, prefix 1, pixels 1, prefix 2, pixels 2 (the 6th) takes nothing
    rec, frames, st = record_with(tmp_path, "raw", video_kw={"fail_at": 6, "fail": takes_nothing})
    video = rec.segments[0]
    assert st["error"].startswith(f"writer failed at frame 2: {video}: a write took 0 of the 64 bytes left")
    assert (st["written"], st["dropped_frames"]) == (2, [[2, 5]])
    assert read_raw(video).torn_bytes == 0  # frame 2's prefix is cut off again
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1])
    assert thread_errors == []


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_enospc_in_the_middle_of_a_csv_row(tmp_path, codec, thread_errors):
    """The disk fills while frame 3's row is written: the half row is cut off, the video does not get
    frame 3, it is counted as dropped, and the error names the CSV."""
    rec, frames, st = record_with(tmp_path, codec, csv_kw={"fail_at": 4, "fail": enospc_after_half})
    csv = rec.segments[0].with_suffix(".csv")
    assert st["error"] == f"writer failed at frame 3: {csv}: No space left on device; recording stopped"
    assert (st["written"], st["dropped"], st["dropped_frames"]) == (3, 3, [[3, 5]])
    text = csv.read_text()
    assert text.endswith("\n") and text.count("\n") == 4
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2])
    assert thread_errors == []


def test_enospc_in_the_middle_of_a_raw_record_and_again_at_close(tmp_path, thread_errors):
    """The disk fills inside frame 3's pixels, and closing the CSV fails as well (a full disk fails
    flushes): the writer thread survives, frame 3 is counted, the torn record is cut off."""
    rec, frames, st = record_with(tmp_path, "raw", video_kw={"fail_at": 8, "fail": enospc_after_half},
                                  csv_kw={"close_error": OSError(28, "No space left on device")})
    video = rec.segments[0]
    assert st["error"] == f"writer failed at frame 3: {video}: No space left on device; recording stopped"
    assert (st["written"], st["dropped"], st["dropped_frames"]) == (3, 3, [[3, 5]])
    assert read_raw(video).torn_bytes == 0
    assert_recording_exact(tmp_path, frames, expect_indices=[0, 1, 2])
    assert thread_errors == []


def test_enospc_in_an_ffv1_video_stops_the_recording_and_claims_no_frame_it_lacks(tmp_path, monkeypatch, thread_errors):
    """The Matroska file's disk fills after about 40 frames of noise: PyAV raises, the recording stops,
    and written, dropped and the CSV match what the video holds (whole frames, readable)."""
    from capture.recorder import segment

    budget = {"bytes": 40 * 3000}

    class FillingFile:
        def __init__(self, f):
            self.f, self.name = f, f.name

        def write(self, data):
            n = len(memoryview(data).cast("B"))
            if n > budget["bytes"]:
                raise OSError(28, "No space left on device")
            budget["bytes"] -= n
            return self.f.write(data)

        def seek(self, *a):
            return self.f.seek(*a)

        def tell(self):
            return self.f.tell()

        def close(self):
            self.f.close()

    real_open = open
    monkeypatch.setattr(segment, "open", lambda p, *a, **k: FillingFile(real_open(p, *a, **k)) if str(p).endswith(".mkv")
                        else real_open(p, *a, **k), raising=False)
    frames = frames_for(100, shape=(48, 64))  # noise: about 3 kB a frame
    rec = recorder(tmp_path, "ffv1")
    for f in frames:
        rec.submit(f)
    st = rec.close()
    video = rec.segments[0]
    got = read_back(tmp_path)
    n = len(got)
    assert 0 < n < 40 and "No space left on device" in st["error"] and "\n" not in st["error"]
    assert (st["written"], st["dropped"]) == (n, 100 - n)
    assert len(read_csv(video.with_suffix(".csv"))) == n
    assert_recording_exact(tmp_path, frames, expect_indices=list(range(n)))
    assert thread_errors == []


# ---------------------------------------------------------------------------------------------- checks


def test_submit_checks_the_frame(tmp_path):
    rec = recorder(tmp_path)
    with pytest.raises(ValueError, match="frame 0: expected"):
        rec.submit(frames_for(1, shape=(10, 10))[0])
    rec.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [({"fps": 0.0}, "fps"), ({"shape": (0, 5)}, "shape"), ({"dtype": np.float32}, "dtype")],
)
def test_recorder_validates(tmp_path, kwargs, match):
    args = {"fps": 100.0, "shape": (48, 64), "dtype": np.uint8} | kwargs
    with pytest.raises(ValueError, match=match):
        Recorder(tmp_path, cfg(), args["fps"], args["shape"], args["dtype"], plan=fixed())


def test_estimates():
    rec_bytes = raw_record_dtype((512, 640), np.uint8).itemsize
    assert rec_bytes == 512 * 640 + 32
    assert estimate_gb_per_hour(200.0, (512, 640), np.uint8, "raw") == pytest.approx((rec_bytes + 60) * 200 * 3600 / 1e9)
    flat = np.full((512, 640), 77, np.uint8)  # FFV1 compresses a flat frame to almost nothing
    assert estimate_gb_per_hour(200.0, (512, 640), np.uint8, "ffv1", sample=flat) < 0.1 * estimate_gb_per_hour(200.0, (512, 640), np.uint8, "raw")


def test_read_raw_rejects_other_files(tmp_path):
    p = tmp_path / "x.raw"
    p.write_bytes(b"not a recording")
    with pytest.raises(RecordingError, match="not a vfish raw"):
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
    rec = Recorder(folder, RecordConfig(codec=codec, mode="full", min_free_mb=0), 100.0, (96, 128), np.uint8)
    try:
        i = 0
        while True:
            px = np.random.default_rng(i).integers(0, 256, (96, 128)).astype(np.uint8)
            rec.submit(CapturedFrame(px, i, 10**12 + i * 10**7, 10**12 + i * 10**7 + 5, i))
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
    video = folder / f"video_0000.{SUFFIX[codec]}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for frames in the video, not a fixed time
        if video.exists() and video.stat().st_size > 150 * 96 * 128:
            return proc, folder
        assert proc.poll() is None, "writer exited early"
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("writer wrote nothing")


def check_prefix_exact(folder):
    got = read_back(folder)
    rows = read_csv(folder / "video_0000.csv")
    assert len(got) > 100 and len(got) <= len(rows)
    for stamp, px, _ in got:
        assert np.array_equal(px, np.random.default_rng(stamp[1]).integers(0, 256, (96, 128)).astype(np.uint8))
    return len(got), len(rows)


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_sigterm_leaves_complete_files(tmp_path, codec):
    proc, folder = start_writer(tmp_path, codec, handle_term=True)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 0
    n_video, n_rows = check_prefix_exact(folder)
    assert n_video == n_rows  # closed cleanly: every frame of the CSV is in the video


@pytest.mark.parametrize("codec", ["ffv1", "raw"])
def test_sigkill_leaves_a_recording_readable_to_its_last_complete_frame(tmp_path, codec):
    proc, folder = start_writer(tmp_path, codec, handle_term=False)
    proc.kill()
    proc.wait(30)
    n_video, n_rows = check_prefix_exact(folder)
    if codec == "raw":
        assert n_rows - n_video <= 1  # unbuffered raw: at most the frame being written is torn
    else:  # at most the Matroska cluster in flight (200 ms of frames) and the queue
        assert n_rows - n_video <= 0.2 * 100 + 50


def test_close_with_a_deadline_finishes_the_file_and_counts_the_rest(tmp_path):
    """A writer far behind (a slow disk) asked to close in 0.6 s: it stops in time, the file it had is
    complete and readable, and every frame it did not write is counted by index."""

    class SlowRecorder(Recorder):
        def _write_frame(self, seg, item):
            time.sleep(0.05)
            super()._write_frame(seg, item)

    rec = recorder(tmp_path, "raw", shape=(32, 32), queue=500, cls=SlowRecorder)
    for i in range(200):
        assert rec.submit(CapturedFrame(np.full((32, 32), i % 256, np.uint8), i, i * 10_000_000, i * 10_000_000 + 1))
    t0 = time.monotonic()
    st = rec.close(timeout_s=0.6)
    assert time.monotonic() - t0 < 1.0
    assert st["written"] + st["dropped"] == 200 and st["dropped"] > 0
    assert st["dropped_frames"][-1][1] == 199
    recording = read_raw(rec.segments[0])
    assert len(recording) == st["written"]
    np.testing.assert_array_equal(recording.pixels[3], np.full((32, 32), 3, np.uint8))


def test_the_package_keeps_the_disk_check_where_the_node_tests_replace_it(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder_module, "_disk_free_mb", lambda path: 50.0)
    with pytest.raises(RecorderError, match="50 MB free"):
        Recorder(tmp_path, cfg(min_free_mb=100), 100.0, (48, 64), plan=fixed())


# ---------------------------------------------------------------------------------------------- bench


def test_bench_record_reports_frames_in_lost_verified_and_gb_per_hour(tmp_path):
    from capture.recorder.bench import bench

    report = bench(320, 256, 50.0, 1.0, mode="roi", directory=tmp_path / "rec", do_verify=True).to_dict()
    c = report["counts"]
    assert (c["frames_in"], c["frames_lost"], c["frames_verified"], c["csv_rows"]) == (50, 0, 50, 50)
    assert c["gb_per_hour"] > 0 and report["figures"]["encode"]["n"] == 50
    assert {"mode": "roi", "size": "320x256", "fps": 50.0}.items() <= report["params"].items()


def test_bench_record_reports_a_refusal_at_start(tmp_path, monkeypatch):
    from capture.recorder.bench import bench

    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (100.0, 1000.0))
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: 1.0)
    c = bench(320, 256, 50.0, 1.0, mode="full", directory=tmp_path / "rec").to_dict()["counts"]
    assert c["refused"].startswith("recording 320x256 at 50 fps cannot keep up") and c["frames_in"] == 0


def test_a_capture_node_whose_recording_cannot_keep_up_stops_as_a_config_error(tmp_path, monkeypatch):
    """A refusal at the start is not worth a restart (the launcher and systemd do not restart exit 78)."""
    from capture.node import CaptureNode
    from capture.source import FrameSource
    from rig.config import ConfigError, load_config

    class Camera(FrameSource):
        name, shape, fps = "pattern", (64, 80), 200.0

        def open(self):
            pass

        def read(self):
            return frames_for(1, shape=(64, 80))[0]

    monkeypatch.setattr(estimate, "measure_ffv1", lambda image, threads, budget_s=0.15: (100.0, 1000.0))
    monkeypatch.setattr(estimate, "measure_disk", lambda directory, nbytes, chunk: 0.1)
    config = load_config(None, {"rig": {"runtime_dir": str(tmp_path / "run")},
                                "record": {"enabled": True, "dir": str(tmp_path / "rec"), "min_free_mb": 0, "mode": "full"}})
    node = CaptureNode(config, install_signals=False, source=Camera())
    try:  # refused as the camera opens, on a first frame, before the run's first exposure
        with pytest.raises(ConfigError, match=r"^recorder: recording 80x64 at 200 fps cannot keep up .* FFV1 \(full\) holds 10 fps"):
            node.open()
    finally:
        node.close()


def test_bench_record_with_the_loop_reports_a_refusal_at_start_where_the_folder_is_there_empty(tmp_path, monkeypatch):
    """The capture node refuses the recording at its first frame (exit 78, the rig fails): the session's
    ``recording/`` is there, empty; the report's ``refused`` is the capture node's line, as without the loop."""
    from capture.recorder import bench as bench_module

    said = "recorder: recording 1280x1024 at 200 fps cannot keep up on this machine: FFV1 (roi) holds 50 fps (needs 1.5x)"

    def sim(cmd, **kwargs):
        session = Path(cmd[cmd.index("--record") + 1])
        (session / "recording").mkdir(parents=True)
        out = f"vfish: not ready yet\ncapture: error: {said}\n"
        err = f"vfish sim: node capture exited with status 78 while starting: capture: error: {said}\n"
        return subprocess.CompletedProcess(cmd, 2, out, err)

    monkeypatch.setattr(bench_module.subprocess, "run", sim)
    c = bench_module.bench(1280, 1024, 200.0, 1.0, mode="roi", with_loop=True, directory=tmp_path / "b", do_verify=True).to_dict()["counts"]
    assert c["refused"] == said and c["frames_in"] == 0


def test_the_refusal_line_of_a_failed_sim_is_the_capture_nodes_error_else_the_last_line():
    from capture.recorder.bench import refusal_line

    assert refusal_line("vfish sim: node capture exited with status 78 while starting: capture: error: recorder: too fast\n",
                        "capture: error: other\n") == "recorder: too fast"
    assert refusal_line("", "tracker: INFO: ready\ncapture: error: recorder: too fast\nvfish: stopping\n") == "recorder: too fast"
    assert refusal_line("vfish sim: node tracker failed\n\n", "a\n") == "vfish sim: node tracker failed"
    assert refusal_line("", "") == ""
