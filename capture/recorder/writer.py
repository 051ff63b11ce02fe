"""The recorder: frames handed over by capture before it publishes them, written by a thread.

(Over 400 lines: the capture side and the writer thread share one object's counts, queue and stop
state; split apart, each half would reach into the other's.)

:meth:`Recorder.submit` runs in the capture loop and never blocks: it takes a copy of what is to be
stored (the ring slot the frame goes to is reused), decides whether the frame is stored whole or as the
fish's crop (``roi`` mode, :class:`~capture.recorder.roi.CropFinder`) and queues it. A thread writes the
queue to segments (:mod:`capture.recorder.segment`), FFV1 encoding in FFmpeg's slice threads.

- Keyframes (``roi`` mode): a whole frame starts every segment, comes every ``keyframe_s``, and when the
  crop is lost, at most one every :data:`LOST_KEYFRAME_S`; between, the crop at its last place.
- Rotation: a segment ends after ``rotate_mb`` MB or ``rotate_s`` seconds of exposures. Numbering goes
  on after the highest segment already in the folder; nothing is ever overwritten.
- The queue holds what the writer drains in 0.5 s (:func:`~capture.recorder.estimate.plan`). When it is
  full the writer has fallen behind (a slow disk, a machine busier than at the start): the recording
  stops cleanly, with one line saying when and why, unless ``allow_drops`` (then the frame is dropped and
  counted by index). The capture loop goes on either way.
- Disk space: a recording with a planned length (``planned_s``, ``[record] planned_s``) that will not fit
  is refused at the start, one without warned about when the space lasts under 10 minutes
  (:func:`~capture.recorder.estimate.check_space`); then it is checked every ``check_every_s``, and
  below ``min_free_mb`` the recording stops the same way.
- A raw recording whose writer fell behind because of the disk (not a busy machine: the writer
  thread's scheduler counts over its last second say which, :mod:`capture.recorder.disk`) keeps the
  rate it sustained for the next start on that disk.
  A write that fails (ENOSPC, EIO) stops it too, the files cut back to the frames written whole.
- :meth:`Recorder.close` (also from a SIGTERM handler, or at interpreter exit) writes what is queued
  within its deadline, counts the rest as dropped, and finishes every file.
"""

from __future__ import annotations

import atexit
import collections
import logging
import queue
import resource
import shutil
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.indexset import IndexSet
from capture.recorder import disk, estimate
from capture.recorder.estimate import Plan, RecorderError
from capture.recorder.roi import CropFinder
from capture.recorder.segment import Ffv1Segment, RawSegment, SegmentError
from rig.recording import SEGMENT_PREFIX, next_segment_number, raw_record_dtype

log = logging.getLogger(__name__)

LOST_KEYFRAME_S = 0.1
MARK_S = 0.5  # the writer notes its scheduler counts this often: a stall is judged over the last 0.5-1.5 s


def _disk_free_mb(path: Path) -> float:
    return shutil.disk_usage(path).free / 1e6


@dataclass
class _Item:
    epoch: int
    index: int
    trigger: int
    t_exposure_ns: int
    t_captured_ns: int
    pixels: np.ndarray  # what is stored: the whole frame, or the crop
    roi: tuple | None  # the crop's top-left pixel (x, y), None for a whole frame
    new_segment: bool
    pooled: bool  # a whole-frame buffer to give back to the pool


class Recorder:
    """Record frames losslessly, with their timestamp CSV, in a writer thread.

    Parameters
    ----------
    directory : str or Path
        Folder of the segments (created).
    config : rig.config.RecordConfig
    fps : float
        Nominal frame rate, > 0.
    shape : (h, w)
        Frame shape; every frame must have it.
    dtype : uint8 or uint16
    sample : ndarray, optional
        A typical frame (the first), for measuring what the codec holds and its disk use.
    epoch : int
        The capture start the frames belong to (the CSV's ``epoch``), unless a frame carries its own.
    prefix : str
        Segment file names: ``{prefix}{n:04d}``, ``n`` going on after the highest already in the folder.
    disk_free_mb : callable, optional
        ``() -> float`` free MB of the folder's disk (tests); default ``shutil.disk_usage``.
    check_every_s : float
        How often the writer checks the disk (0: before every frame).
    plan : estimate.Plan, optional
        How to record; default measured now (:func:`capture.recorder.estimate.plan`).
    polarity : str
        ``dark`` or ``bright`` fish (``[tracker] polarity``), for finding its crop in ``roi`` mode.
    planned_s : float, optional
        How long the recording is meant to run (s); default ``[record] planned_s``; 0: not known.

    Raises
    ------
    RecorderError
        The folder cannot be made, less than ``min_free_mb`` is free, the rate cannot be held (see
        :func:`~capture.recorder.estimate.plan`), the planned length will not fit on the disk
        (:class:`~capture.recorder.estimate.SpaceError`), or the first segment cannot be opened.
    """

    def __init__(self, directory, config, fps: float, shape: tuple, dtype=np.uint8, *, sample=None, epoch: int = 0,
                 prefix: str = SEGMENT_PREFIX, disk_free_mb=None, check_every_s: float = 1.0, plan: Plan | None = None,
                 polarity: str = "dark", planned_s: float | None = None):
        if not fps > 0:
            raise ValueError(f"fps: expected > 0, got {fps!r}")
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"shape: expected (height, width) of positive ints, got {shape!r}")
        self.shape = (int(shape[0]), int(shape[1]))
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.uint8, np.uint16):
            raise ValueError(f"dtype: expected uint8 or uint16, got {self.dtype}")
        self.directory = Path(directory)
        self.config = config
        self.fps = float(fps)
        self.epoch = int(epoch)
        self.prefix = prefix
        self.check_every_s = float(check_every_s)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"{self.directory}: cannot make the recording folder ({exc.strerror})") from None
        if disk_free_mb is None:
            from capture import (
                recorder as package,  # looked up at each call: tests replace it
            )

            disk_free_mb = lambda: package._disk_free_mb(self.directory)
        self._free = disk_free_mb
        free = self._free()
        if free < config.min_free_mb:
            raise RecorderError(f"{self.directory}: {free:.0f} MB free, below [record] min_free_mb = {config.min_free_mb}")
        self.plan = plan or estimate.plan(config, self.fps, self.shape, self.dtype, sample, self.directory)
        self.estimate_gb_per_hour = self.plan.gb_per_hour
        self.planned_s = float(getattr(config, "planned_s", 0.0) if planned_s is None else planned_s)
        self.warning = estimate.check_space(self.plan, config, self.fps, self.shape, free, self.directory, self.planned_s)
        if self.warning:
            log.warning("recorder %s: %s", self.directory, self.warning)
        if disk.disk_figure_note(self.plan.measured):
            log.info("recorder %s: %s", self.directory, disk.disk_figure_note(self.plan.measured))
        self.threads = estimate.threads_for(config)
        hours = free / 1e3 / self.estimate_gb_per_hour if self.estimate_gb_per_hour > 0 else float("inf")
        log.info("recording %dx%d %s at %g fps as %s (%s) to %s: holds about %.0f fps here, about %.1f GB per hour; "
                 "%.1f GB free, about %.1f h", self.shape[1], self.shape[0], self.dtype.name, self.fps, self.plan.codec,
                 self.plan.mode, self.directory, self.plan.sustained_fps, self.estimate_gb_per_hour, free / 1e3, hours)
        self.disk_free_mb = free
        self.first_segment = next_segment_number(self.directory, prefix)
        self._next_segment = self.first_segment
        self.segments: list[Path] = []
        self.written = self.keyframes = self.crops = 0
        self.bytes_closed = 0
        self.error = ""
        self.stopped_at = None  # {"frame", "t_exposure_ns", "time"} of the frame a stop came at
        self.write_ms: list[float] = []
        self._finder = CropFinder(self.shape, self.plan.crop, self.fps, polarity) if self.plan.crop else None
        self._queue: queue.Queue = queue.Queue(maxsize=int(self.plan.queue_frames))
        self._pool: list[np.ndarray] = []
        self._dropped = IndexSet()
        self._dropped_full = self._dropped_stopped = 0
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._closed = False
        self._write_until = None
        self._segment = None
        self._t0 = None  # exposure of the recording's first frame: presentation times count from it
        self._t_last_key = None
        self._seg_t_first = None
        self._seg_bytes = 0.0  # what the frames taken for the current segment will take (submit's estimate)
        self._raw_bytes = raw_record_dtype(self.shape, self.dtype).itemsize + 48
        self._t_start = self._t_last = None
        self._tid = None  # the writer thread's id, for its scheduler counts
        self._idle_ns = 0  # the writer's time waiting for frames
        self._marks = collections.deque(maxlen=3)  # (monotonic ns, written, (cpu ns, wait ns) or None, idle ns)
        self._cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        self._open_segment()  # here, not in the writer: a codec or folder that fails does so up front
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        ref = weakref.ref(self)
        self._atexit = lambda: (ref() is not None and ref().close())
        atexit.register(self._atexit)

    # -- capture side ------------------------------------------------------------------------

    def submit(self, frame) -> bool:
        """Take a frame (a :class:`capture.source.CapturedFrame`) for writing; never blocks.

        The pixels are copied here (a crop or the whole frame), so the caller may reuse them at once.
        False (the frame counted as dropped) when the recorder has stopped or its queue is full; a full
        queue without ``allow_drops`` stops the recording.

        Raises
        ------
        ValueError
            The frame's shape or dtype differs from the recording's (naming the frame).
        """
        px = frame.pixels
        if px.shape != self.shape or px.dtype != self.dtype:
            raise ValueError(f"frame {frame.index}: expected {self.shape} {self.dtype.name}, got {px.shape} {px.dtype.name}")
        if self._stopped.is_set():
            self._count_dropped(frame.index, stopped=True)
            return False
        if self._queue.full():
            if self.plan.allow_drops:
                self._count_dropped(frame.index, stopped=False)
                return False
            held = self.written / ((self._t_last - self._t_start) / 1e9) if self._t_start and self._t_last and self._t_last > self._t_start else 0.0
            why = "a slow disk or a busier machine"
            if self.plan.codec == "raw":
                why = self._judge_stall()
            self._stop_soon(frame, f"the writer fell behind (its queue of {self._queue.maxsize} frames, 0.5 s, is full; "
                                   f"about {held:.0f} fps written, the camera gives {self.fps:g}: {why}); "
                                   f"recording stopped at frame {frame.index}, {self.written} frames written "
                                   f"(set [record] allow_drops = true to drop frames instead)")
            self._count_dropped(frame.index, stopped=True)
            return False
        t = int(frame.t_exposure_ns)
        if self._t0 is None:
            self._t0 = self._seg_t_first = t
        new_segment = self._rotate_due(t)
        if new_segment:
            self._seg_t_first = t
            self._seg_bytes = 0.0
        roi = None
        whole = True
        if self._finder is not None:
            xy = self._finder.find(px)
            since_key = (t - self._t_last_key) / 1e9 if self._t_last_key is not None else float("inf")
            whole = (new_segment or since_key >= self.config.keyframe_s or (xy is None and since_key >= LOST_KEYFRAME_S))
            if not whole:
                roi = xy or self._finder.last or ((self.shape[1] - self.plan.crop[1]) // 2, (self.shape[0] - self.plan.crop[0]) // 2)
        if whole:
            stored = self._pool.pop() if self._pool else np.empty(self.shape, self.dtype)
            np.copyto(stored, px)
            self._t_last_key = t
        else:
            x, y = roi
            stored = px[y:y + self.plan.crop[0], x:x + self.plan.crop[1]].copy()
        self._seg_bytes += self._bytes_estimate(whole)
        item = _Item(int(getattr(frame, "epoch", 0) or self.epoch), int(frame.index), int(frame.trigger), t,
                     int(frame.t_captured_ns), stored, roi, new_segment, whole)
        self._queue.put_nowait(item)  # only this thread puts frames: not full, checked above
        return True

    def _judge_stall(self) -> str:
        """Whose stall a raw writer's was, over its last marks (:func:`capture.recorder.disk.disk_stall`); the
        disk's rate is kept when it was the disk's. Says what was seen."""
        marks = list(self._marks)
        now = (time.monotonic_ns(), self.written, disk.thread_sched(self._tid) if self._tid else None, self._idle_ns)
        if not marks or marks[0][2] is None or now[2] is None:
            return "a slow disk or a busier machine (no scheduler counts to tell which: the disk figure is not kept)"
        t0, n0, (cpu0, wait0), idle0 = marks[0]
        frames = now[1] - n0
        mb_s, seen = disk.disk_stall((now[0] - t0) / 1e9, (now[2][0] - cpu0) / 1e9, (now[2][1] - wait0) / 1e9,
                                     (now[3] - idle0) / 1e9, frames * self._raw_bytes)
        if mb_s is None or frames < 1:
            return f"{seen}; the disk figure is not kept"
        disk.remember_disk_mb_s(self.directory, mb_s, f"{self.shape[1]}x{self.shape[0]} at {self.fps:g} fps, {seen}")
        return f"the disk: {seen}, {mb_s:.0f} MB/s; kept in {disk.disk_cache_path()} for the next start"

    def _mark(self) -> None:
        """Note the writer's scheduler counts (in the writer thread), at most every :data:`MARK_S`."""
        now = time.monotonic_ns()
        if self._marks and now - self._marks[-1][0] < MARK_S * 1e9:
            return
        self._marks.append((now, self.written, disk.thread_sched(self._tid), self._idle_ns))

    def _rotate_due(self, t: int) -> bool:
        if self._seg_t_first is None or t == self._seg_t_first:
            return False
        if (t - self._seg_t_first) / 1e9 >= self.config.rotate_s:
            return True
        return self._seg_bytes >= self.config.rotate_mb * 1e6

    def _bytes_estimate(self, whole: bool) -> float:
        """Bytes a frame will take on disk: exact for raw; for FFV1 the writer's average so far, else the
        size measured at the start."""
        if self.plan.codec == "raw":
            return self._raw_bytes
        key = "bytes_whole" if whole else "bytes_crop"
        return float(self.plan.measured.get(key, self._raw_bytes)) + estimate.CSV_ROW_BYTES

    def _stop_soon(self, frame, reason: str) -> None:
        """Stop taking frames (the writer finishes what is queued, then closes the segment)."""
        if self._stopped.is_set():
            return
        self.stopped_at = {"frame": int(frame.index), "t_exposure_ns": int(frame.t_exposure_ns),
                           "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        self.error = reason
        self._stopped.set()
        log.error("recorder %s: %s", self.directory, reason)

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
                self._drain()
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
        """Counts (written, keyframes, crops, dropped with index ranges and why), bytes, rates, disk, the
        plan (codec, mode, what the writer holds), and why and when it stopped."""
        with self._lock:
            dropped, ranges = len(self._dropped), self._dropped.ranges()
            full, stopped = self._dropped_full, self._dropped_stopped
        seg = self._segment
        nbytes = self.bytes_closed + (seg.size_on_disk() if seg is not None else 0)
        elapsed = (self._t_last - self._t_start) / 1e9 if self._t_start and self._t_last and self._t_last > self._t_start else 0.0
        cpu = resource.getrusage(resource.RUSAGE_SELF)
        return {
            "written": self.written,
            "keyframes": self.keyframes,
            "crops": self.crops,
            "dropped": dropped,
            "dropped_frames": ranges,
            "dropped_queue_full": full,
            "dropped_after_stop": stopped,
            "queued": self._queue.qsize(),
            "queue_frames": self._queue.maxsize,
            "segments": len(self.segments),
            "codec": self.plan.codec,
            "mode": self.plan.mode,
            "sustained_fps": self.plan.sustained_fps,
            "bytes": nbytes,
            "mb_per_s": nbytes / 1e6 / elapsed if elapsed else None,
            "disk_free_mb": self.disk_free_mb,
            "gb_per_hour": nbytes / self.written * self.fps * 3600 / 1e9 if self.written else None,
            "estimate_gb_per_hour": self.estimate_gb_per_hour,
            "process_cpu_s": (cpu.ru_utime + cpu.ru_stime) - (self._cpu0.ru_utime + self._cpu0.ru_stime),
            "stopped": self.stopped,
            "stopped_at": self.stopped_at,
            "error": self.error,
            "warning": self.warning,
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
        item = None
        self._tid = threading.get_native_id()
        try:
            while True:
                item = None
                self._mark()
                t_wait = time.monotonic_ns()
                item = self._queue.get()
                self._idle_ns += time.monotonic_ns() - t_wait
                if item is None:
                    break
                if self.error and not self._write_after_stop(item):
                    self._count_dropped(item.index, stopped=True)
                    continue
                if self._write_until is not None and time.monotonic() > self._write_until:
                    self._count_dropped(item.index, stopped=True)  # closing, out of time: counted, not written
                    continue
                now = time.monotonic()
                if now >= next_check:
                    next_check = now + self.check_every_s
                    self.disk_free_mb = self._free()
                    if self.disk_free_mb < self.config.min_free_mb:
                        self._stop_for(item, f"disk nearly full: {self.disk_free_mb:.0f} MB free, below [record] "
                                             f"min_free_mb = {self.config.min_free_mb}; recording stopped at frame {item.index}")
                        self._count_dropped(item.index, stopped=True)
                        continue
                self._write(item)
                if item.pooled and len(self._pool) < self._queue.maxsize:  # never more than the queue held at once
                    self._pool.append(item.pixels)
                if self.error and self._queue.empty():
                    self._close_segment()  # stopped (the queue overflowed): what was queued is written, the files finished
        except Exception as exc:  # the writer failed: keep what was written, say so, count the rest
            if isinstance(exc, (SegmentError, RecorderError)):
                detail = str(exc)
            else:
                where = f"{self._segment.video_path}: " if self._segment is not None else ""
                detail = f"{where}{type(exc).__name__}: {exc}"
            at = f" at frame {item.index}" if item is not None else ""
            self._stop_for(item, f"writer failed{at}: {detail}; recording stopped", complete=False)
            if item is not None:
                self._count_dropped(item.index, stopped=True)  # the frame it failed on
            self._drain()
        finally:
            self._close_segment()

    def _write_after_stop(self, item) -> bool:
        """Frames queued before a stop that the writer itself did not cause (a full queue) are written."""
        return self._segment is not None and self.stopped_at is not None and item.index < self.stopped_at["frame"]

    def _write(self, item: _Item) -> None:
        if item.new_segment and self._segment is not None and self._segment.frames:
            self._close_segment()
        if self._segment is None:
            self._open_segment()
        t0 = time.perf_counter_ns()
        self._write_frame(self._segment, item)
        self.write_ms.append((time.perf_counter_ns() - t0) / 1e6)
        if len(self.write_ms) > 100_000:
            del self.write_ms[:50_000]
        self.written += 1
        if item.roi is None:
            self.keyframes += 1
        else:
            self.crops += 1
        now = time.monotonic_ns()
        self._t_start = self._t_start or now
        self._t_last = now

    def _write_frame(self, seg, item: _Item) -> None:
        seg.write(item.epoch, item.index, item.trigger, item.t_exposure_ns, item.t_captured_ns, item.pixels, item.roi)

    def _open_segment(self):
        base = self.directory / f"{self.prefix}{self._next_segment:04d}"
        self._next_segment += 1
        try:
            if self.plan.codec == "raw":
                seg = RawSegment(base, self.fps, self.shape, self.dtype)
            else:
                seg = Ffv1Segment(base, self.fps, self.shape, self.dtype, crop=self.plan.crop, threads=self.threads,
                                  t0_ns=self._t0)
        except FileExistsError as exc:
            raise RecorderError(f"{exc.filename}: already exists; the recorder never overwrites a recording "
                                f"(is another one writing to {self.directory}?)") from None
        except OSError as exc:
            raise RecorderError(f"{exc.filename or base}: cannot create the segment ({exc.strerror})") from None
        self._segment = seg
        self.segments.append(seg.video_path)
        return seg

    def _close_segment(self, complete: bool = True) -> str:
        """Close the segment (never raises). Frames its CSV listed that the video turned out to lack (a
        failed write) move from ``written`` to dropped; the returned note says so, else ""."""
        seg, self._segment = self._segment, None
        if seg is None:
            return ""
        handed = seg.frames
        lost = seg.close(complete) if isinstance(seg, Ffv1Segment) else seg.close()
        self.bytes_closed += seg.size_on_disk()
        if seg.frames == handed:
            return ""
        self.written -= handed - seg.frames
        for i in lost:
            self._count_dropped(i, stopped=True)
        return (f"{seg.video_path} holds {seg.frames} of the {handed} frames handed to its writer; the "
                f"{handed - seg.frames} others are counted as dropped and their CSV rows removed")

    def _stop_for(self, item, reason: str, complete: bool = True) -> None:
        self._stopped.set()
        if item is not None and self.stopped_at is None:
            self.stopped_at = {"frame": int(item.index), "t_exposure_ns": int(item.t_exposure_ns),
                               "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        note = self._close_segment(complete)
        self.error = f"{reason}; {note}" if note else reason
        log.error("recorder %s: %s", self.directory, self.error)

    def _count_dropped(self, index: int, stopped: bool) -> None:
        with self._lock:
            if not self._dropped.add(index):
                return
            if stopped:
                self._dropped_stopped += 1
            else:
                self._dropped_full += 1

    def _drain(self) -> None:
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not None:
                self._count_dropped(item.index, stopped=True)
