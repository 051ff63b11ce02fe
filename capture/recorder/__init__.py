"""Lossless recording of camera frames inside the capture process, off the capture loop.

The capture node hands every frame to :class:`Recorder` before publishing it. The parts:

- :mod:`~capture.recorder.estimate` — at the start, what this machine holds for this frame size: FFV1
  (through PyAV), else raw if the disk keeps up, else a one-line refusal naming the rates measured; and
  whether a recording of the planned length fits on the disk;
- :mod:`~capture.recorder.disk` — the recording's disk: the write test at a start, and the rate a raw
  recording sustained when the disk (not a busy machine) held it back, kept for the next start;
- :mod:`~capture.recorder.roi` — where the fish is, cheaply, for ``[record] mode = "roi"``;
- :mod:`~capture.recorder.writer` — the queue and the writer thread: keyframes, rotation, disk checks,
  stopping cleanly;
- :mod:`~capture.recorder.segment` — one segment's files (video and timestamp CSV) on disk;
- :mod:`~capture.recorder.bench` — ``vfish bench record``.

The files' layout is :mod:`rig.recording`; every reader reads them through :mod:`rig.video`.
"""

from __future__ import annotations

from capture.recorder import estimate
from capture.recorder.estimate import Plan, RateError, RecorderError, SpaceError, estimate_gb_per_hour
from capture.recorder.writer import Recorder, _disk_free_mb
from rig.recording import (
    CSV_COLUMNS,
    CSV_HEADER,
    RecordingError,
    next_segment_number,
    raw_header,
    raw_record_dtype,
    read_csv,
    read_raw,
)


def read_video(path):
    """Yield the whole frames of one segment (FFV1 or any video), grey, through :mod:`rig.video`."""
    from rig.video import VideoReader

    with VideoReader(path) as reader:
        for f in reader:
            if f.pixels is not None:
                yield f.pixels


def bench_main(argv=None) -> int:
    """``vfish bench record`` (:mod:`capture.recorder.bench`)."""
    from capture.recorder.bench import bench_main as main

    return main(argv)


__all__ = [
    "CSV_COLUMNS",
    "CSV_HEADER",
    "Plan",
    "RateError",
    "Recorder",
    "RecorderError",
    "RecordingError",
    "SpaceError",
    "_disk_free_mb",
    "bench_main",
    "estimate",
    "estimate_gb_per_hour",
    "next_segment_number",
    "raw_header",
    "raw_record_dtype",
    "read_csv",
    "read_raw",
    "read_video",
]
