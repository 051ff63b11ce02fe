"""What a recording will cost, measured at its start: can this machine hold it, which codec, how much disk.

:func:`plan` encodes a few copies of the first frame (and of a crop, in ``roi`` mode) with the settings
the recorder will use and with one thread, on this machine as loaded now, and counts on the rate of the
cores the encoder can have while the rig runs (:func:`measure_ffv1_rate`); when FFV1 cannot hold it, writes raw
frames to the recording's disk (with ``fsync``) for a fraction of a second. The order is that of
ARCHITECTURE.md's Recordings: FFV1 if it keeps up, else raw if the disk keeps up, else a refusal naming
the rates measured, unless ``[record] allow_drops = true`` (then the faster of the two, dropping what
does not fit, counted). A codec named in ``[record] codec`` is measured the same way. A short disk test
can overstate what a disk sustains (the page cache; a virtual disk whose host acknowledges ``fsync``
early): a raw recording that falls behind because of the disk keeps the rate it sustained, per machine
and disk (:mod:`capture.recorder.disk`), and later starts on that disk go by the lower figure. Whose
stall it was is read from the writer thread's scheduler counts (:func:`capture.recorder.disk.disk_stall`):
one that waited for a core (a CPU-starved machine) says nothing about the disk and is not kept.

Space: a recording with a planned length (``[record] planned_s``, which ``vfish sim/run --seconds``
set) that will not fit on its disk at the planned rate is refused at its start (:func:`check_space`);
without one, a start whose free space lasts under :data:`WARN_FREE_MIN` minutes is warned about.

The writer's queue holds what it drains in 0.5 s at the measured rate, so a stop waits at most that long.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from capture.recorder.disk import (  # noqa: F401 - kept here too: callers and tests know them as estimate.*
    cached_disk,
    cached_disk_mb_s,
    disk_cache_path,
    measure_disk,
    remember_disk_mb_s,
)
from rig.errors import VfishError
from rig.recording import raw_record_dtype

log = logging.getLogger(__name__)

MARGIN = 1.2  # a codec must measure this much faster than the camera to be chosen
DRAIN_S = 0.5
LOST_KEYFRAMES_PER_S = 1.0  # allowance in roi mode for whole frames stored when the crop is lost
CSV_ROW_BYTES = 60
WARN_FREE_MIN = 10.0  # a start without a planned length warns when the free space lasts less (minutes)
#: a raw writer's stall is the disk's when it waited for a core less than this share of the time ...


class RecorderError(VfishError):
    """The recorder cannot start (folder, disk space, codec, a rate it cannot hold)."""


class RateError(RecorderError):
    """This machine cannot record at the rate and size asked (:func:`plan` refuses): no restart helps."""


class SpaceError(RateError):
    """The planned recording does not fit on its disk (:func:`check_space` refuses): no restart helps."""


@dataclass
class Plan:
    """How a recording is written and what it is expected to cost.

    Attributes
    ----------
    codec : str
        ``ffv1`` or ``raw``.
    mode : str
        ``roi`` or ``full`` (raw is always ``full``).
    crop : (h, w) or None
        Crop size in ``roi`` mode.
    sustained_fps : float
        Frames a second the writer was measured to hold with this codec and mode.
    queue_frames : int
        The writer's queue: what it drains in 0.5 s.
    gb_per_hour : float
        Disk use of an hour, from the encoded sample.
    allow_drops : bool
        Keep going when the queue is full (drop, counted) instead of stopping the recording.
    measured : dict
        The figures behind the choice (ms per frame, MB/s, fps).
    """

    codec: str
    mode: str
    crop: tuple | None
    sustained_fps: float
    queue_frames: int
    gb_per_hour: float
    allow_drops: bool = False
    measured: dict = field(default_factory=dict)

    @classmethod
    def fixed(cls, codec: str, mode: str, shape: tuple, crop_px: int = 320, queue_frames: int = 256,
              allow_drops: bool = False) -> Plan:
        """A plan chosen without measuring (tests, tools that know what they want)."""
        crop = crop_size(mode if codec == "ffv1" else "full", crop_px, shape)
        return cls(codec, "roi" if crop else "full", crop, float("inf"), int(queue_frames), 0.0, allow_drops)


def threads_for(config) -> int:
    """Encoding threads: ``[record] threads``, 0 meaning one per core."""
    return int(config.threads) if getattr(config, "threads", 0) else (os.cpu_count() or 1)


def crop_size(mode: str, roi_px: int, shape: tuple):
    """The crop (h, w) of ``roi`` mode, None when recording whole frames (``full``, or a frame no larger
    than the crop)."""
    if mode != "roi":
        return None
    h, w = int(shape[0]), int(shape[1])
    crop = (min(int(roi_px), h), min(int(roi_px), w))
    return None if crop == (h, w) else crop


def _encoder(shape: tuple, dtype, threads: int):
    import av

    from capture.recorder.segment import ffv1_slices

    cc = av.CodecContext.create("ffv1", "w")
    cc.width, cc.height = int(shape[1]), int(shape[0])
    cc.pix_fmt = "gray16le" if np.dtype(dtype) == np.uint16 else "gray"
    cc.time_base = Fraction(1, 1000)
    cc.thread_type = "SLICE"
    cc.thread_count = max(1, int(threads))
    cc.options = {"level": "3", "slices": str(ffv1_slices(threads)), "slicecrc": "1", "g": "1"}
    return cc


def encoder_cores(threads: int) -> int:
    """The cores a recording's encoder can count on while the rig runs: half the machine (the loop's
    nodes and the capture thread take the rest), at least one, at most its slice threads."""
    return max(1, min(int(threads), (os.cpu_count() or 1) // 2))


def measure_ffv1_rate(image: np.ndarray, threads: int) -> tuple[float, float]:
    """(ms per frame, bytes per frame) that FFV1 sustains on ``image`` in a running rig.

    A lone burst with every slice thread runs on an idle machine; while recording, the encoder shares
    the cores (and the GIL) with the capture loop and the other nodes. Measured on the 2-core VM at
    640x512: the burst said 316 fps, the recording then wrote 178 fps on 93 % of one core. So the rate
    is that of one thread times :func:`encoder_cores`, and never more than the burst's."""
    burst_ms, nbytes = measure_ffv1(image, threads)
    one_ms = measure_ffv1(image, 1)[0] if threads > 1 else burst_ms
    return max(burst_ms, one_ms / encoder_cores(threads)), nbytes


def measure_ffv1(image: np.ndarray, threads: int, budget_s: float = 0.15) -> tuple[float, float]:
    """(ms per frame, bytes per frame) of FFV1 on ``image`` with ``threads`` slice threads: one frame to
    warm up, then as many as fit in ``budget_s`` (at least 2, at most 30)."""
    import av

    image = np.ascontiguousarray(image)
    fmt = "gray16le" if image.dtype == np.uint16 else "gray"
    cc = _encoder(image.shape, image.dtype, threads)
    sizes, times = [], []
    t_end = None
    for i in range(31):
        frame = av.VideoFrame.from_ndarray(image, format=fmt)
        frame.pts = i
        t0 = time.perf_counter()
        packets = cc.encode(frame)
        dt = time.perf_counter() - t0
        if i == 0:
            t_end = time.perf_counter() + budget_s
            continue
        times.append(dt)
        sizes.append(sum(p.size for p in packets))
        if len(times) >= 2 and time.perf_counter() > t_end:
            break
    cc.encode(None)
    return 1e3 * float(np.median(times)), float(np.mean(sizes))


def measure_find(finder, image: np.ndarray, n: int = 20) -> float:
    """ms per frame of the roi crop finder on ``image``."""
    finder.find(image)
    t0 = time.perf_counter()
    for _ in range(n):
        finder.find(image)
    ms = 1e3 * (time.perf_counter() - t0) / n
    finder.reset()
    return ms


def check_space(plan_: Plan, config, fps: float, shape: tuple, free_mb: float, directory, planned_s: float) -> str:
    """Whether the recording fits on its disk. Raises :class:`SpaceError` (one line: the rates measured, the
    size an hour and planned, the free space, the options) when ``planned_s`` > 0 and it will not; returns
    a warning line when no length is planned and the free space lasts under :data:`WARN_FREE_MIN`
    minutes, else ""."""
    gb_h = plan_.gb_per_hour
    usable_gb = max(0.0, free_mb - config.min_free_mb) / 1e3
    if gb_h <= 0:
        return ""
    w, h = int(shape[1]), int(shape[0])
    what = f"recording {w}x{h} at {fps:g} fps as {plan_.codec} ({plan_.mode})"
    minutes_left = usable_gb / gb_h * 60.0
    options = []
    if plan_.mode == "full":
        options.append('[record] mode = "roi"')
    options += ["a smaller frame size or rate", "fewer minutes" if planned_s else "a shorter recording",
                "a folder on another disk ([record] dir)"]
    where = f"{directory} has {usable_gb:.1f} GB free (less [record] min_free_mb = {config.min_free_mb})"
    if planned_s and planned_s > 0:
        need_gb = gb_h * planned_s / 3600.0
        if need_gb > usable_gb:
            raise SpaceError(f"{what} for the planned {_duration(planned_s)} needs about {need_gb:.1f} GB ({gb_h:.0f} GB "
                             f"per hour; {_rates(plan_)}), but {where}, enough for about {_duration(60 * minutes_left)}: "
                             f"use {', '.join(options[:-1])} or {options[-1]}")
        return ""
    if minutes_left < WARN_FREE_MIN:
        return (f"{what}: {where}, enough for about {_duration(60 * minutes_left)} at about {gb_h:.0f} GB per hour "
                f"({_rates(plan_)}); it stops cleanly when the disk is full. For longer, use {', '.join(options[:-1])} "
                f"or {options[-1]}")
    return ""


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _rates(plan_: Plan) -> str:
    """The rates measured at the start, for a refusal or warning."""
    m = plan_.measured
    said = []
    if "ffv1_fps" in m:
        said.append(f"FFV1 holds {m['ffv1_fps']:.0f} fps")
    if "disk_mb_s" in m:
        said.append(f"the disk takes {m['disk_mb_s']:.0f} MB/s ({m.get('disk_from', 'measured')})")
    return ", ".join(said) or f"the writer holds {plan_.sustained_fps:.0f} fps"


def plan(config, fps: float, shape: tuple, dtype, sample: np.ndarray | None, directory) -> Plan:
    """Measure and choose how to record (see the module docstring).

    Parameters
    ----------
    config : rig.config.RecordConfig
    fps : float
        The camera's rate.
    shape : (h, w)
    dtype : uint8 or uint16
    sample : ndarray or None
        A frame of the scene (the first one); without it a noise frame stands in (an upper bound on cost).
    directory : path
        Where the recording goes (the disk measured for raw).

    Raises
    ------
    RateError
        Neither codec holds ``fps`` and drops are not allowed: one line naming the rates measured.
    """
    from capture.recorder.roi import CropFinder

    h, w = int(shape[0]), int(shape[1])
    if sample is None:
        hi = 256 if np.dtype(dtype) == np.uint8 else 4096
        sample = np.random.default_rng(0).integers(0, hi, (h, w)).astype(dtype)
    threads = threads_for(config)
    crop = crop_size(config.mode, config.roi_px, shape)
    mode = "roi" if crop else "full"
    measured = {"threads": threads}
    ffv1_fps = raw_fps = 0.0
    ffv1_gb = 0.0
    if config.codec in ("auto", "ffv1"):
        key_ms, key_bytes = measure_ffv1_rate(sample, threads)
        measured.update(encode_ms_whole=round(key_ms, 3), bytes_whole=round(key_bytes))
        if crop:
            y, x = (h - crop[0]) // 2, (w - crop[1]) // 2
            crop_ms, crop_bytes = measure_ffv1_rate(sample[y:y + crop[0], x:x + crop[1]], threads)
            find_ms = measure_find(CropFinder(shape, crop, fps), sample)
            keys = min(fps, 1.0 / config.keyframe_s + LOST_KEYFRAMES_PER_S)
            per_s = (fps - keys) * (crop_ms + find_ms) + keys * (key_ms + find_ms)  # ms of work a second
            ffv1_fps = fps * 1e3 / per_s if per_s > 0 else float("inf")
            ffv1_gb = ((fps - keys) * crop_bytes + keys * key_bytes + fps * CSV_ROW_BYTES) * 3600 / 1e9
            measured.update(encode_ms_crop=round(crop_ms, 3), bytes_crop=round(crop_bytes), find_ms=round(find_ms, 3))
        else:
            ffv1_fps = 1e3 / key_ms if key_ms > 0 else float("inf")
            ffv1_gb = (key_bytes + CSV_ROW_BYTES) * fps * 3600 / 1e9
        measured["ffv1_fps"] = round(ffv1_fps, 1)
    record = raw_record_dtype(shape, dtype).itemsize
    raw_gb = (record + CSV_ROW_BYTES) * fps * 3600 / 1e9
    ffv1_ok = config.codec in ("auto", "ffv1") and ffv1_fps >= MARGIN * fps
    need_disk = config.codec == "raw" or (config.codec == "auto" and not ffv1_ok)
    if need_disk:
        nbytes = int(min(64e6, max(8e6, record * fps * 0.25)))
        disk = measure_disk(directory, nbytes, record)
        measured["disk_from"] = f"the start's {nbytes / 1e6:.0f} MB write test (fsync included)"
        cached = cached_disk(directory)
        if cached is not None and cached["mb_s"] < disk:
            measured["disk_mb_s_test"] = round(disk, 1)
            measured["disk_from"] = (f"remembered in {disk_cache_path()} from a raw recording that fell behind "
                                     f"{cached['learned']} ({cached['how']}); the start's test said {disk:.0f} MB/s; "
                                     f"delete the file to go by the test")
            disk = cached["mb_s"]  # what a recording on this disk sustained before (see remember_disk_mb_s)
        raw_fps = disk * 1e6 / record
        measured.update(disk_mb_s=round(disk, 1), raw_fps=round(raw_fps, 1))
    raw_ok = need_disk and raw_fps >= MARGIN * fps
    if ffv1_ok:
        chosen = ("ffv1", mode, crop, ffv1_fps, ffv1_gb)
    elif raw_ok:
        chosen = ("raw", "full", None, raw_fps, raw_gb)
    elif config.allow_drops:
        chosen = ("ffv1", mode, crop, ffv1_fps, ffv1_gb) if ffv1_fps >= raw_fps else ("raw", "full", None, raw_fps, raw_gb)
        log.warning("recording %dx%d at %g fps: the writer holds about %.0f fps here; [record] allow_drops = true, "
                    "so frames it cannot write are dropped (counted)", w, h, fps, chosen[3])
    else:
        said = []
        if config.codec in ("auto", "ffv1"):
            said.append(f"FFV1 ({mode}) holds {ffv1_fps:.0f} fps")
        if need_disk:
            said.append(f"the disk takes raw frames at {raw_fps:.0f} fps ({measured['disk_mb_s']:.0f} MB/s, {measured['disk_from']})")
        options = ["lower [capture] fps or the frame size"]
        if mode == "full":
            options.append('use [record] mode = "roi"')
        if config.codec != "auto":
            options.append('use [record] codec = "auto"')
        raise RateError(
            f"recording {w}x{h} at {fps:g} fps cannot keep up on this machine: {', '.join(said)} (needs {MARGIN:g}x "
            f"the camera's rate); {', '.join(options)}, or set [record] allow_drops = true to record what it can")
    codec, mode, crop, sustained, gb = chosen
    queue = max(2, int(DRAIN_S * min(sustained, 1e5)))
    if config.queue_frames:
        queue = min(queue, int(config.queue_frames))
    measured["chosen"] = f"{codec} {mode}"
    return Plan(codec, mode, crop, float(sustained), queue, float(gb), bool(config.allow_drops), measured)


def estimate_gb_per_hour(fps: float, shape: tuple, dtype, codec: str, sample: np.ndarray | None = None,
                         threads: int = 1) -> float:
    """Disk use of an hour of whole frames, in GB (1e9 bytes): raw exactly, FFV1 from one sample frame
    encoded (without a sample: the uncompressed size, an upper bound)."""
    if fps <= 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    if codec not in ("ffv1", "raw"):
        raise ValueError(f"codec: expected ffv1 or raw, got {codec!r}")
    record = raw_record_dtype(shape, dtype).itemsize
    if codec == "ffv1" and sample is not None:
        per_frame = measure_ffv1(sample, threads, budget_s=0.0)[1]
    else:
        per_frame = record
    return (per_frame + CSV_ROW_BYTES) * fps * 3600 / 1e9
