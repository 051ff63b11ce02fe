"""Lossless recording of camera frames, in a writer thread that never blocks capture.

:class:`Recorder` takes frames with :meth:`~Recorder.submit` (never blocks: a bounded queue; a frame that
does not fit is dropped, counted and remembered by index) and writes them in a thread to segments in one
folder::

    video_0000.mkv   FFV1 in Matroska, lossless (grey8 or grey16le), or
    video_0000.raw   the raw format below, for rates an encoder cannot hold;
    video_0000.csv   one row per frame in that segment: frame,trigger,t_exposure_ns,t_captured_ns
                     (written after the frame, flushed at once: always readable)

A segment ends after ``rotate_mb`` MB or ``rotate_s`` seconds of exposures (``[record]``), and then is
complete. Disk space is checked before starting and every ``check_every_s`` while writing; below
``min_free_mb`` the recorder stops cleanly, logs an error and refuses (and counts) further frames. On
``close()`` (also from a SIGTERM handler, or at interpreter exit) every file is finished. If the writer
fails, it closes what it has, so everything written stays readable. After a SIGKILL, a raw segment holds
every whole frame written; an FFV1 segment loses at most the Matroska cluster in flight (a few seconds),
and its CSV may list those last frames: the video's frames are always the first rows of its CSV.

Raw format (``.raw``, little-endian): a 64-byte header ``magic "VFISHRAW"``, ``u32 version (1)``,
``u32 header_bytes (64)``, ``u32 height``, ``u32 width``, ``u32 bytes_per_pixel (1 or 2)``,
``u32 record_bytes``, ``f64 fps``, zero padding; then one record per frame: ``i64 frame``, ``i64 trigger``,
``i64 t_exposure_ns``, ``i64 t_captured_ns``, then ``height*width`` pixels (uint8 or uint16, row-major,
image coordinates: x right, y down). A torn last record (a killed writer) is ignored by :func:`read_raw`.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import queue
import resource
import shutil
import struct
import tempfile
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.source import CapturedFrame
from rig.errors import VfishError

log = logging.getLogger(__name__)

CSV_HEADER = "frame,trigger,t_exposure_ns,t_captured_ns\n"
RAW_MAGIC = b"VFISHRAW"
RAW_VERSION = 1
RAW_HEADER_BYTES = 64
RAW_PREFIX_BYTES = 32
_RAW_HEADER = struct.Struct("<8sIIIIIId")
SUFFIX = {"ffv1": ".mkv", "raw": ".raw"}


class RecorderError(VfishError):
    """The recorder cannot start (folder, disk space, codec)."""


# ---------------------------------------------------------------------------------------------- raw format


def raw_record_dtype(shape: tuple, dtype) -> np.dtype:
    """numpy dtype of one raw record: frame, trigger, t_exposure_ns, t_captured_ns, pixels (h, w)."""
    h, w = _check_shape(shape)
    px = np.dtype(dtype).newbyteorder("<")
    return np.dtype([("frame", "<i8"), ("trigger", "<i8"), ("t_exposure_ns", "<i8"), ("t_captured_ns", "<i8"),
                     ("pixels", px, (h, w))])


def raw_header(shape: tuple, dtype, fps: float) -> bytes:
    """The 64-byte header of a raw segment."""
    h, w = _check_shape(shape)
    rec = raw_record_dtype(shape, dtype)
    head = _RAW_HEADER.pack(RAW_MAGIC, RAW_VERSION, RAW_HEADER_BYTES, h, w, np.dtype(dtype).itemsize, rec.itemsize, float(fps))
    return head + bytes(RAW_HEADER_BYTES - len(head))


@dataclass
class RawRecording:
    """A raw segment, memory-mapped.

    Attributes
    ----------
    records : ndarray, structured
        Fields ``frame``, ``trigger``, ``t_exposure_ns``, ``t_captured_ns`` (int64) and ``pixels`` (h, w).
    fps : float
    shape : (h, w)
    dtype : numpy dtype of the pixels
    torn_bytes : int
        Bytes of an incomplete last record (0 for a file closed cleanly).
    """

    records: np.ndarray
    fps: float
    shape: tuple
    dtype: np.dtype
    torn_bytes: int

    @property
    def pixels(self) -> np.ndarray:
        """Frames, shape (n, h, w)."""
        return self.records["pixels"]

    def __len__(self) -> int:
        return len(self.records)


def read_raw(path) -> RawRecording:
    """Open a raw segment (memory-mapped; whole records only).

    Raises
    ------
    RecorderError
        Not a vfish raw file, or a version this code does not read (naming the file).
    """
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(RAW_HEADER_BYTES)
    if len(head) < _RAW_HEADER.size or head[:8] != RAW_MAGIC:
        raise RecorderError(f"{path}: not a vfish raw recording (no VFISHRAW header)")
    magic, version, header_bytes, h, w, bpp, record_bytes, fps = _RAW_HEADER.unpack(head[: _RAW_HEADER.size])
    if version != RAW_VERSION:
        raise RecorderError(f"{path}: raw format version {version}, this reads version {RAW_VERSION}")
    dtype = {1: np.uint8, 2: np.uint16}.get(bpp)
    if dtype is None:
        raise RecorderError(f"{path}: {bpp} bytes per pixel, expected 1 or 2")
    rec = raw_record_dtype((h, w), dtype)
    if rec.itemsize != record_bytes:
        raise RecorderError(f"{path}: record size {record_bytes} does not match {h}x{w}x{bpp} (+{RAW_PREFIX_BYTES})")
    size = path.stat().st_size - header_bytes
    n, torn = divmod(max(0, size), record_bytes)
    if n == 0:
        records = np.zeros(0, dtype=rec)
    else:
        records = np.memmap(path, dtype=rec, mode="r", offset=header_bytes, shape=(n,))
    return RawRecording(records, float(fps), (h, w), np.dtype(dtype), int(torn))


def read_video(path):
    """Yield the frames of an FFV1 (or any FFmpeg-readable) segment as grey (h, w) uint8/uint16 arrays."""
    import cv2

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_CONVERT_RGB, 0])
    if not cap.isOpened():
        raise RecorderError(f"{path}: cannot open the video")
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            if img.ndim == 3:
                img = img[:, :, 0]
            yield img
    finally:
        cap.release()


def read_csv(path) -> np.ndarray:
    """The rows of a segment's timestamp CSV, shape (n, 4) int64: frame, trigger, t_exposure_ns, t_captured_ns."""
    with open(path) as f:
        header = f.readline()
        if header != CSV_HEADER:
            raise RecorderError(f"{path}: line 1: expected the header {CSV_HEADER.strip()}")
        rows = [line for line in f if line.endswith("\n")]  # a half-written last line is not a row
    if not rows:
        return np.zeros((0, 4), dtype=np.int64)
    return np.array([[int(v) for v in r.split(",")] for r in rows], dtype=np.int64)


# ---------------------------------------------------------------------------------------------- estimates


def frame_bytes(shape: tuple, dtype) -> int:
    h, w = _check_shape(shape)
    return h * w * np.dtype(dtype).itemsize


def estimate_gb_per_hour(fps: float, shape: tuple, dtype, codec: str, sample: np.ndarray | None = None) -> float:
    """Disk use of an hour of recording, in GB (1e9 bytes).

    Raw is exact (records plus CSV). FFV1 is intra-only, so one sample frame of the scene, encoded, gives
    its size per frame; without a sample the uncompressed size is the (upper-bound) estimate.
    """
    if fps <= 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    if codec not in SUFFIX:
        raise ValueError(f"codec: expected one of {', '.join(SUFFIX)}, got {codec!r}")
    csv_row = 48
    if codec == "raw":
        per_frame = raw_record_dtype(shape, dtype).itemsize
    elif sample is not None:
        per_frame = ffv1_frame_bytes(sample)
    else:
        per_frame = frame_bytes(shape, dtype)
    return (per_frame + csv_row) * fps * 3600 / 1e9


def ffv1_frame_bytes(sample: np.ndarray) -> int:
    """Bytes FFV1 takes for one grey frame (encoded 4 times to a temporary file, container overhead shared)."""
    sample = np.ascontiguousarray(sample)
    with tempfile.TemporaryDirectory(prefix="vfish-ffv1-") as d:
        path = Path(d) / "sample.mkv"
        w = _ffv1_writer(path, 30.0, sample.shape, sample.dtype)
        for _ in range(4):
            w.write(sample)
        w.release()
        return path.stat().st_size // 4


def _ffv1_writer(path: Path, fps: float, shape: tuple, dtype):
    import cv2

    h, w = shape
    depth = cv2.CV_16U if np.dtype(dtype) == np.uint16 else cv2.CV_8U
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), float(fps), (w, h),
                             [cv2.VIDEOWRITER_PROP_IS_COLOR, 0, cv2.VIDEOWRITER_PROP_DEPTH, depth])
    if not writer.isOpened():
        raise RecorderError(f"{path}: OpenCV cannot open an FFV1 writer ({w}x{h} {np.dtype(dtype).name})")
    return writer


def _check_shape(shape) -> tuple:
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"shape: expected (height, width) of positive ints, got {shape!r}")
    return int(shape[0]), int(shape[1])


def _disk_free_mb(path: Path) -> float:
    return shutil.disk_usage(path).free / 1e6


class _Ranges:
    """Indices kept as inclusive ranges (drops over hours stay small)."""

    def __init__(self):
        self.ranges: list[list[int]] = []
        self.count = 0

    def add(self, i: int) -> None:
        self.count += 1
        if self.ranges and i == self.ranges[-1][1] + 1:
            self.ranges[-1][1] = i
        else:
            self.ranges.append([i, i])


# ---------------------------------------------------------------------------------------------- recorder


class _Segment:
    def __init__(self, base: Path, codec: str, fps: float, shape: tuple, dtype):
        self.video_path = base.with_suffix(SUFFIX[codec])
        self.csv_path = base.with_suffix(".csv")
        self.codec = codec
        self.frames = 0
        self.t_first = None
        self.bytes = 0
        if codec == "raw":
            self.rec_dtype = raw_record_dtype(shape, dtype)
            self.file = open(self.video_path, "wb", buffering=0)
            self.file.write(raw_header(shape, dtype, fps))
            self.bytes = RAW_HEADER_BYTES
            self.writer = None
        else:
            self.file = None
            self.writer = _ffv1_writer(self.video_path, fps, shape, dtype)
        self.csv = open(self.csv_path, "w", buffering=1)  # line-buffered: each row reaches the file at once
        self.csv.write(CSV_HEADER)

    def write(self, frame: CapturedFrame) -> int:
        """Write one frame and its CSV row; returns the bytes the segment has now (FFV1: as far as known)."""
        if self.codec == "raw":
            prefix = struct.pack("<qqqq", frame.index, frame.trigger, frame.t_exposure_ns, frame.t_captured_ns)
            px = np.ascontiguousarray(frame.pixels, dtype=self.rec_dtype["pixels"].base)
            self.file.write(prefix)
            self.file.write(px.data)  # unbuffered: a killed writer leaves at most one torn record
            self.bytes += self.rec_dtype.itemsize
        else:
            self.writer.write(np.ascontiguousarray(frame.pixels))
        self.csv.write(f"{frame.index},{frame.trigger},{frame.t_exposure_ns},{frame.t_captured_ns}\n")
        if self.t_first is None:
            self.t_first = frame.t_exposure_ns
        self.frames += 1
        return self.bytes

    def size_on_disk(self) -> int:
        try:
            video = self.video_path.stat().st_size
        except OSError:
            video = 0
        try:
            return video + self.csv_path.stat().st_size
        except OSError:
            return video

    def close(self) -> None:
        try:
            if self.writer is not None:
                self.writer.release()
                self.writer = None
            if self.file is not None:
                self.file.close()
                self.file = None
        finally:
            self.csv.close()


class Recorder:
    """Record frames to lossless video plus timestamp CSV, in a writer thread.

    Parameters
    ----------
    directory : str or Path
        Folder of the segments (created).
    config : rig.config.RecordConfig
        ``codec``, ``rotate_mb``, ``rotate_s``, ``queue_frames``, ``min_free_mb``.
    fps : float
        Nominal frame rate (for the container and the estimates), > 0.
    shape : (h, w)
        Frame shape; every frame must have it.
    dtype : uint8 or uint16
    sample : ndarray, optional
        A typical frame, to estimate FFV1's disk use up front.
    prefix : str
        Segment file names: ``{prefix}{n:04d}.mkv``.
    disk_free_mb : callable, optional
        ``() -> float`` free MB of the folder's disk (tests); default ``shutil.disk_usage``.
    check_every_s : float
        How often the writer checks the disk (0: before every frame).

    Raises
    ------
    RecorderError
        The folder cannot be made, less than ``min_free_mb`` is free, or the first segment cannot be opened.
    """

    def __init__(self, directory, config, fps: float, shape: tuple, dtype=np.uint8, *, sample=None,
                 prefix: str = "video_", disk_free_mb=None, check_every_s: float = 1.0):
        if not fps > 0:
            raise ValueError(f"fps: expected > 0, got {fps!r}")
        self.shape = _check_shape(shape)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.uint8, np.uint16):
            raise ValueError(f"dtype: expected uint8 or uint16, got {self.dtype}")
        if config.codec not in SUFFIX:
            raise ValueError(f"config.codec: expected one of {', '.join(SUFFIX)}, got {config.codec!r}")
        self.directory = Path(directory)
        self.config = config
        self.fps = float(fps)
        self.prefix = prefix
        self.check_every_s = float(check_every_s)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"{self.directory}: cannot make the recording folder ({exc.strerror})") from None
        self._free = disk_free_mb or (lambda: _disk_free_mb(self.directory))
        free = self._free()
        if free < config.min_free_mb:
            raise RecorderError(f"{self.directory}: {free:.0f} MB free, below [record] min_free_mb = {config.min_free_mb}")
        self.estimate_gb_per_hour = estimate_gb_per_hour(self.fps, self.shape, self.dtype, config.codec, sample)
        hours = free / 1e3 / self.estimate_gb_per_hour if self.estimate_gb_per_hour > 0 else float("inf")
        log.info("recording %dx%d %s at %g fps as %s to %s: about %.1f GB per hour%s; %.1f GB free, about %.1f h",
                 self.shape[1], self.shape[0], self.dtype.name, self.fps, config.codec, self.directory,
                 self.estimate_gb_per_hour, " (uncompressed upper bound)" if config.codec == "ffv1" and sample is None else "",
                 free / 1e3, hours)
        self.disk_free_mb = free
        self.segments: list[Path] = []
        self.written = 0
        self.bytes_closed = 0
        self.error = ""
        self.write_ms: list[float] = []
        self._queue: queue.Queue = queue.Queue(maxsize=int(config.queue_frames))
        self._dropped = _Ranges()
        self._dropped_full = 0
        self._dropped_stopped = 0
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._closed = False
        self._write_until = None
        self._segment = None
        self._t_start = None
        self._t_last = None
        self._cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        self._open_segment()  # here, not in the writer: a codec or folder that fails does so up front
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        ref = weakref.ref(self)
        self._atexit = lambda: (ref() is not None and ref().close())
        atexit.register(self._atexit)

    # -- capture side ------------------------------------------------------------------------

    def submit(self, frame: CapturedFrame) -> bool:
        """Queue a frame for writing; never blocks. False (and the frame counted as dropped) when the queue
        is full or the recorder has stopped. The recorder keeps a reference: do not modify the pixels after.

        Raises
        ------
        ValueError
            The frame's shape or dtype differs from the recording's (naming the frame).
        """
        px = frame.pixels
        if px.shape != self.shape or px.dtype != self.dtype:
            raise ValueError(f"frame {frame.index}: expected {self.shape} {self.dtype.name}, got {px.shape} {px.dtype.name}")
        if self._stopped.is_set():
            with self._lock:
                self._dropped.add(frame.index)
                self._dropped_stopped += 1
            return False
        try:
            self._queue.put_nowait(frame)
            return True
        except queue.Full:
            with self._lock:
                self._dropped.add(frame.index)
                self._dropped_full += 1
            return False

    def close(self, timeout_s: float = 30.0) -> dict:
        """Write what is queued, finish every file, and return the stats. Safe to call twice.

        What the writer cannot write within ``timeout_s`` (less a margin to finish the file) is counted
        as dropped by frame index, so a node asked to stop stops in time and every file is complete.
        """
        if not self._closed:
            self._closed = True
            self._write_until = time.monotonic() + max(0.0, timeout_s - 0.4)
            self._stopped.set()
            self._put_sentinel()
            self._thread.join(timeout_s)
            if not self._thread.is_alive():
                self._drain()  # frames that slipped in as the writer stopped: counted, not lost silently
            else:
                self.error = self.error or f"writer did not finish within {timeout_s:g} s"
                log.error("recorder %s: %s", self.directory, self.error)
            atexit.unregister(self._atexit)
        return self.stats()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    def stats(self) -> dict:
        """written, dropped (with index ranges and why), bytes, MB/s, disk free, GB per hour, CPU, error."""
        with self._lock:
            dropped, ranges = self._dropped.count, [list(r) for r in self._dropped.ranges]
            full, stopped = self._dropped_full, self._dropped_stopped
        seg = self._segment
        nbytes = self.bytes_closed + (seg.size_on_disk() if seg is not None else 0)
        elapsed = (self._t_last - self._t_start) / 1e9 if self._t_start and self._t_last and self._t_last > self._t_start else 0.0
        measured = nbytes / self.written * self.fps * 3600 / 1e9 if self.written else None
        cpu = resource.getrusage(resource.RUSAGE_SELF)
        return {
            "written": self.written,
            "dropped": dropped,
            "dropped_frames": ranges,
            "dropped_queue_full": full,
            "dropped_after_stop": stopped,
            "queued": self._queue.qsize(),
            "segments": len(self.segments),
            "bytes": nbytes,
            "mb_per_s": nbytes / 1e6 / elapsed if elapsed else None,
            "disk_free_mb": self.disk_free_mb,
            "gb_per_hour": measured,
            "estimate_gb_per_hour": self.estimate_gb_per_hour,
            "process_cpu_s": (cpu.ru_utime + cpu.ru_stime) - (self._cpu0.ru_utime + self._cpu0.ru_stime),
            "stopped": self.stopped,
            "error": self.error,
        }

    # -- writer thread -----------------------------------------------------------------------

    def _put_sentinel(self) -> None:
        while True:
            try:
                self._queue.put(None, timeout=0.1)
                return
            except queue.Full:
                if not self._thread.is_alive():
                    return

    def _run(self) -> None:
        next_check = 0.0
        frame = None
        try:
            while True:
                frame = None
                frame = self._queue.get()
                if frame is None:
                    break
                if self.error:  # stopped for lack of disk: count what still comes
                    self._count_dropped(frame, stopped=True)
                    continue
                if self._write_until is not None and time.monotonic() > self._write_until:
                    self._count_dropped(frame, stopped=True)  # closing, out of time: counted, not written
                    continue
                now = time.monotonic()
                if now >= next_check:
                    next_check = now + self.check_every_s
                    self.disk_free_mb = self._free()
                    if self.disk_free_mb < self.config.min_free_mb:
                        self._stop_for(f"disk nearly full: {self.disk_free_mb:.0f} MB free, below [record] "
                                       f"min_free_mb = {self.config.min_free_mb}; recording stopped at frame {frame.index}")
                        self._count_dropped(frame, stopped=True)
                        continue
                self._write(frame)
        except Exception as exc:  # the writer failed: keep what was written, say so, count the rest
            self._stop_for(f"writer failed: {type(exc).__name__}: {exc}")
            if frame is not None:
                self._count_dropped(frame, stopped=True)  # the frame it failed on
            self._drain()
        finally:
            self._close_segment()

    def _write(self, frame: CapturedFrame) -> None:
        seg = self._segment
        if seg is not None and self._rotate_due(seg, frame):
            self._close_segment()
            seg = None
        if seg is None:
            seg = self._open_segment()
        t0 = time.perf_counter_ns()
        self._write_frame(seg, frame)
        self.write_ms.append((time.perf_counter_ns() - t0) / 1e6)
        if len(self.write_ms) > 100_000:
            del self.write_ms[:50_000]
        self.written += 1
        now = time.monotonic_ns()
        self._t_start = self._t_start or now
        self._t_last = now

    def _open_segment(self) -> _Segment:
        base = self.directory / f"{self.prefix}{len(self.segments):04d}"
        try:
            seg = _Segment(base, self.config.codec, self.fps, self.shape, self.dtype)
        except OSError as exc:
            raise RecorderError(f"{base}: cannot create the segment ({exc.strerror})") from None
        self._segment = seg
        self.segments.append(seg.video_path)
        return seg

    def _write_frame(self, seg: _Segment, frame: CapturedFrame) -> None:
        seg.write(frame)

    def _rotate_due(self, seg: _Segment, frame: CapturedFrame) -> bool:
        if seg.frames == 0:
            return False
        span_s = (frame.t_exposure_ns - seg.t_first) / 1e9 if seg.t_first else 0.0
        if span_s <= 0:
            span_s = seg.frames / self.fps
        if span_s >= self.config.rotate_s:
            return True
        size = seg.bytes if seg.codec == "raw" else seg.size_on_disk()
        return size >= self.config.rotate_mb * 1e6

    def _close_segment(self) -> None:
        seg, self._segment = self._segment, None
        if seg is not None:
            seg.close()
            self.bytes_closed += seg.size_on_disk()

    def _stop_for(self, reason: str) -> None:
        self.error = reason
        self._stopped.set()
        log.error("recorder %s: %s", self.directory, reason)
        self._close_segment()

    def _count_dropped(self, frame: CapturedFrame, stopped: bool) -> None:
        with self._lock:
            self._dropped.add(frame.index)
            if stopped:
                self._dropped_stopped += 1
            else:
                self._dropped_full += 1

    def _drain(self) -> None:
        while True:
            try:
                frame = self._queue.get_nowait()
            except queue.Empty:
                return
            if frame is not None:
                self._count_dropped(frame, stopped=True)


# ---------------------------------------------------------------------------------------------- benchmark


def sim_frames(width: int, height: int, n: int = 16, seed: int = 1) -> list[np.ndarray]:
    """``n`` distinct sim-camera frames at its default noise (spread over ``n`` seconds of swimming)."""
    from sim.camera import SimCamera

    cam = SimCamera(width=width, height=height, fps=1.0, seed=seed)
    return [cam.render(i) for i in range(n)]


def bench(width: int = 640, height: int = 512, fps: float = 200.0, seconds: float = 20.0, codec: str = "ffv1",
          directory=None, queue_frames: int = 256, keep_files: bool = False, frames=None, verify: bool = False):
    """Record sim frames paced in real time at ``fps`` for ``seconds``; returns a BenchReport.

    A bank of 16 sim frames is rendered first (so the producer costs nothing during the run) and submitted
    at the frame schedule. Figures: ``write`` (ms per frame in the writer); counts: submitted, written,
    dropped (queue full) and the dropped ranges; params and counts give MB/s written, process CPU (% of one
    core, the producer's share negligible), and disk use per hour, measured and estimated up front.
    With ``verify``, every frame in the files is compared bit for bit, and every CSV row with the frame's
    stamps, after the run (``verified_frames``, ``mismatches``).
    """
    from rig.benchreport import BenchReport
    from rig.config import RecordConfig

    bank = frames if frames is not None else sim_frames(width, height)
    shape = bank[0].shape
    report = BenchReport("record", {"size": f"{shape[1]}x{shape[0]}", "fps": fps, "seconds": seconds, "codec": codec,
                                    "queue_frames": queue_frames, "load_1min": os.getloadavg()[0]})
    tmp = None
    if directory is None:
        tmp = tempfile.TemporaryDirectory(prefix="vfish-bench-record-", dir=os.environ.get("VFISH_BENCH_DIR"))
        directory = tmp.name
    cfg = RecordConfig(enabled=True, dir=str(directory), codec=codec, queue_frames=queue_frames, min_free_mb=100,
                       rotate_mb=10_000_000, rotate_s=86400.0)
    rec = Recorder(directory, cfg, fps, shape, bank[0].dtype, sample=bank[0])
    n = int(round(seconds * fps))
    period = 1e9 / fps
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.monotonic_ns()
    for i in range(n):
        due = t0 + int(i * period)
        wait = due - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait / 1e9)
        now = time.monotonic_ns()
        rec.submit(CapturedFrame(bank[i % len(bank)], i, due, now, -1))
    t_submitted = time.monotonic_ns()
    stats = rec.close(timeout_s=600)
    t_end = time.monotonic_ns()
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    wall_s = (t_end - t0) / 1e9
    report.add_figure("write", rec.write_ms, "ms")
    report.counts.update({
        "submitted": n, "written": stats["written"], "dropped": stats["dropped"],
        "dropped_frames": stats["dropped_frames"][:20], "segments": stats["segments"], "bytes": stats["bytes"],
        "mb_per_s": stats["bytes"] / 1e6 / wall_s, "raw_input_mb_per_s": frame_bytes(shape, bank[0].dtype) * fps / 1e6,
        "cpu_percent_of_one_core": 100.0 * cpu_s / wall_s, "drain_s": (t_end - t_submitted) / 1e9,
        "gb_per_hour": stats["gb_per_hour"], "estimate_gb_per_hour": stats["estimate_gb_per_hour"],
        "error": stats["error"],
    })
    if verify:
        ok = bad = 0
        for video in rec.segments:
            rows = read_csv(video.with_suffix(".csv"))
            px = read_raw(video).pixels if video.suffix == ".raw" else read_video(video)
            for row, img in zip(rows, px):
                i = int(row[0])
                expect = (i, -1, t0 + int(i * period))
                if np.array_equal(img, bank[i % len(bank)]) and tuple(int(v) for v in row[:3]) == expect:
                    ok += 1
                else:
                    bad += 1
        report.counts.update({"verified_frames": ok, "mismatches": bad + (stats["written"] - ok - bad)})
    if not keep_files and tmp is not None:
        tmp.cleanup()
    return report


def bench_main(argv=None) -> int:
    """``vfish bench record``: recorder throughput at a size and rate, FFV1 or raw."""
    p = argparse.ArgumentParser(prog="vfish bench record", description="Recorder write throughput, CPU and disk use per hour on sim frames.")
    p.add_argument("--size", default="640x512", help="frame size WxH (default 640x512)")
    p.add_argument("--fps", type=float, default=200.0, help="frame rate to submit at (default 200)")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the run (default 20 s; the issue's soak is 600)")
    p.add_argument("--codec", choices=sorted(SUFFIX), default="ffv1", help="video codec (default ffv1)")
    p.add_argument("--dir", default=None, help="where to write (default a temporary folder, removed after)")
    p.add_argument("--queue", type=int, default=256, help="recorder queue length in frames (default 256)")
    p.add_argument("--verify", action="store_true", help="read every frame back after the run and compare bit for bit")
    p.add_argument("-o", "--output", default=None, help="write the JSON report here")
    a = p.parse_args(argv)
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        p.error(f"--size: expected WxH, got {a.size!r}")
    import cv2

    cv2.setNumThreads(1)
    report = bench(w, h, a.fps, a.seconds, a.codec, a.dir, a.queue, keep_files=a.dir is not None, verify=a.verify)
    print(report.table())
    if a.output:
        report.write(a.output)
    return 0
