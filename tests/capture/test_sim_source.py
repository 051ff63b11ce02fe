"""The sim camera as a frame source: paced, stamped before rendering, skipping what it falls behind on."""

import time

import numpy as np

from capture.config import CaptureConfig
from capture.sim_source import SimSource


def test_frames_are_paced_and_exposure_is_the_schedule():
    src = SimSource(CaptureConfig(width=320, height=256, fps=100.0))
    with src:
        frames = [src.read() for _ in range(10)]
    assert [f.index for f in frames] == list(range(10))
    exp = np.array([f.t_exposure_ns for f in frames])
    np.testing.assert_array_equal(np.diff(exp), 10_000_000)  # exactly the schedule
    assert all(f.t_captured_ns >= f.t_exposure_ns for f in frames)  # rendering counts against capture
    assert frames[0].pixels.shape == (256, 320) and frames[0].pixels.dtype == np.uint8


def test_a_slow_consumer_makes_the_camera_skip_ahead():
    src = SimSource(CaptureConfig(width=160, height=128, fps=200.0))
    with src:
        first = src.read()
        time.sleep(0.1)  # 20 frame periods
        second = src.read()
    assert second.index - first.index >= 15 and src.dropped == second.index - first.index - 1


def test_frames_are_fresh_buffers():
    src = SimSource(CaptureConfig(width=160, height=128, fps=1000.0), realtime=False)
    with src:
        a, b = src.read(), src.read()
    assert a.pixels is not b.pixels and not np.shares_memory(a.pixels, b.pixels)
