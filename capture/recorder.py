"""Lossless recording of camera frames, in a writer thread that never blocks capture.

:class:`Recorder` takes frames with :meth:`~Recorder.submit` (never blocks: a bounded queue; a frame that
does not fit is dropped, counted and remembered by index) and writes them in a thread to segments in one
folder::

    video_0000.mkv   FFV1 in Matroska, lossless (grey8 or grey16le), or
    video_0000.raw   the raw format below, for rates an encoder cannot hold;
    video_0000.csv   one row per frame in that segment: frame,trigger,t_exposure_ns,t_captured_ns
                     (written just before the frame, unbuffered: always readable)

Numbering goes on after the highest segment already in the folder (a restarted capture node, or a
reused ``--record DIR``, adds ``video_0003`` after ``video_0002``), and every file is created exclusively:
a recording is never truncated or overwritten; a name that exists after all is a one-line
:class:`RecorderError` naming it. In number order the segments are in recording order; the file source
replays them so (``video_9999`` before ``video_10000``).

A segment ends after ``rotate_mb`` MB or ``rotate_s`` seconds of exposures (``[record]``), and then is
complete. Disk space is checked before starting and every ``check_every_s`` while writing; below
``min_free_mb`` the recorder stops cleanly, logs an error and refuses (and counts) further frames. On
``close()`` (also from a SIGTERM handler, or at interpreter exit) every file is finished. After a SIGKILL,
a raw segment holds every whole frame written; an FFV1 segment loses at most the Matroska data in
flight (FFmpeg's write buffer and open cluster), and its CSV may list those last frames: the video's
frames are always the first rows of its CSV.

A write that fails stops the recording the same way (the error names the file; what comes after is
refused and counted): the frame it failed on is counted as dropped and rolled back (its CSV row and a
raw record's bytes are cut off again), the files are closed, and what was written stays readable.
Raw writes loop over short writes, so records stay aligned. FFV1 goes through ``cv2.VideoWriter``, which
reports nothing: FFmpeg keeps the first write error to itself and writes nothing more, not even the
trailer. So (cheap, and exact where it matters):

- while writing, a file that has not grown over :func:`ffv1_stall_frames` frames counts as a failed
  writer (one ``stat`` a frame; the limit is twice the longest a healthy muxer holds data back, so
  noise-free or dark frames, the smallest FFV1 makes, do not trip it);
- when a segment is closed, a Matroska file without its trailer (:func:`mkv_is_complete`: the Segment
  size FFmpeg writes last) is a failed writer too; its frames are counted (:func:`mkv_frame_count`, whole
  blocks, what a reader decodes), the CSV rows of the frames it lacks are cut off, and those frames move
  from ``written`` to dropped. Stats and CSV never claim a frame the video lacks.

Raw format (``.raw``, little-endian): a 64-byte header ``magic "VFISHRAW"``, ``u32 version (1)``,
``u32 header_bytes (64)``, ``u32 height``, ``u32 width``, ``u32 bytes_per_pixel (1 or 2)``,
``u32 record_bytes``, ``f64 fps``, zero padding; then one record per frame: ``i64 frame``, ``i64 trigger``,
``i64 t_exposure_ns``, ``i64 t_captured_ns``, then ``height*width`` pixels (uint8 or uint16, row-major,
image coordinates: x right, y down). A torn last record (a killed writer) is ignored by :func:`read_raw`.
"""

from __future__ import annotations

import argparse
import atexit
import errno
import logging
import math
import os
import queue
import re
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

from capture.indexset import IndexSet
from capture.source import CapturedFrame
from rig.cli import frame_size, positive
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


_EBML_ID = 0x1A45DFA3
_MKV_SEGMENT_ID = 0x18538067
_MKV_CLUSTER_ID = 0x1F43B675
_MKV_BLOCK_IDS = (0xA3, 0xA0)  # SimpleBlock, BlockGroup: one frame each


def _ebml_vint(f, is_id: bool):
    """The next EBML variable-length integer in ``f``: an element ID (marker bit kept) or a size (marker
    bit removed; -1 for the all-ones "unknown size"). None at the end of the file or on bytes that are not
    one."""
    first = f.read(1)
    if not first:
        return None
    b = first[0]
    n = 1
    while n <= 8 and not b & (0x80 >> (n - 1)):
        n += 1
    if n > 8 or (is_id and n > 4):
        return None
    rest = f.read(n - 1)
    if len(rest) < n - 1:
        return None
    value = b if is_id else b & ((0x80 >> (n - 1)) - 1)
    for x in rest:
        value = (value << 8) | x
    if not is_id and value == (1 << (7 * n)) - 1:
        return -1
    return value


def _mkv_segment(f):
    """(data offset, size or -1 when unknown) of the Segment after the EBML header; None if there is none."""
    if _ebml_vint(f, True) != _EBML_ID:
        return None
    size = _ebml_vint(f, False)
    if size is None or size < 0:
        return None
    f.seek(size, os.SEEK_CUR)
    if _ebml_vint(f, True) != _MKV_SEGMENT_ID:
        return None
    size = _ebml_vint(f, False)
    return None if size is None else (f.tell(), size)


def mkv_is_complete(path) -> bool:
    """Whether a Matroska file was finished: its Segment has a known size ending exactly at the end of the
    file. FFmpeg writes that size last, in the trailer; a writer that hit a write error (or was killed)
    leaves it unknown, so False means frames may be missing (count them with :func:`mkv_frame_count`)."""
    path = Path(path)
    try:
        total = path.stat().st_size
        with open(path, "rb") as f:
            seg = _mkv_segment(f)
    except OSError:
        return False
    return seg is not None and seg[1] >= 0 and seg[0] + seg[1] == total


def mkv_frame_count(path) -> int:
    """Frames stored whole in a Matroska file, finished or not: SimpleBlocks and BlockGroups that end
    inside the file, i.e. what FFmpeg's demuxer reads back. Only element headers are read (cheap); 0 for a
    file that is not Matroska or holds no whole frame."""
    path = Path(path)
    try:
        total = path.stat().st_size
        f = open(path, "rb")
    except OSError:
        return 0
    n = 0
    with f:
        seg = _mkv_segment(f)
        if seg is None:
            return 0
        end = total if seg[1] < 0 else min(total, seg[0] + seg[1])
        while f.tell() < end:  # flat: a cluster's children are scanned in line, every other element skipped
            eid, size = _ebml_vint(f, True), _ebml_vint(f, False)
            if eid is None or size is None:
                break
            if eid == _MKV_CLUSTER_ID:
                continue
            if size < 0 or f.tell() + size > end:
                break  # torn at the end of the file: not a frame
            n += eid in _MKV_BLOCK_IDS
            f.seek(size, os.SEEK_CUR)
    return n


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
    return _ffv1_file_bytes(sample, 4) // 4


def _ffv1_file_bytes(frame: np.ndarray, n: int) -> int:
    """Size (bytes) of a temporary FFV1 file holding ``n`` copies of ``frame``, container included."""
    frame = np.ascontiguousarray(frame)
    with tempfile.TemporaryDirectory(prefix="vfish-ffv1-") as d:
        path = Path(d) / "sample.mkv"
        writer = _ffv1_writer(path, 30.0, frame.shape, frame.dtype)
        for _ in range(n):
            writer.write(frame)
        writer.release()
        return path.stat().st_size


def _ffv1_writer(path: Path, fps: float, shape: tuple, dtype):
    import cv2

    h, w = shape
    depth = cv2.CV_16U if np.dtype(dtype) == np.uint16 else cv2.CV_8U
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), float(fps), (w, h),
                             [cv2.VIDEOWRITER_PROP_IS_COLOR, 0, cv2.VIDEOWRITER_PROP_DEPTH, depth])
    if not writer.isOpened():
        raise RecorderError(f"{path}: OpenCV cannot open an FFV1 writer ({w}x{h} {np.dtype(dtype).name})")
    return writer


# FFmpeg's Matroska muxer (as OpenCV 5.1 bundles it) keeps a cluster open for up to 5 s of stream time
# and writes through a 256 KiB buffer: a healthy FFV1 file grows in 256 KiB steps, several hundred
# frames apart for small dark frames (a flat 48x64 frame takes 67 bytes: ~3 900 frames a write; a flat
# 1280x1024 one 859 bytes: ~300). The stall limit allows twice that, with the buffer taken as 1 MiB (4x)
# so that another FFmpeg build does not trip it.
FFV1_CLUSTER_S = 5.0
FFV1_BUFFER_BYTES = 1024 * 1024


def ffv1_min_frame_bytes(shape: tuple, dtype) -> int:
    """Bytes FFV1 takes for the frame it compresses best (a flat one: every residual zero), per frame,
    container overhead included: the size difference of 9 and 1 flat frames, over 8.

    Parameters
    ----------
    shape : (h, w)
    dtype : uint8 or uint16
    """
    flat = np.zeros(_check_shape(shape), dtype=np.dtype(dtype))
    return max(1, (_ffv1_file_bytes(flat, 9) - _ffv1_file_bytes(flat, 1)) // 8)


def ffv1_stall_frames(fps: float, shape: tuple, dtype) -> int:
    """Frames after which an FFV1 file that has not grown counts as a writer that stopped writing.

    Twice the most frames a healthy muxer can hold back: a cluster's 5 s of frames (at ``fps``, the
    container's rate) plus the write buffer filled with the smallest frames FFV1 makes
    (:func:`ffv1_min_frame_bytes`), plus 16. At 1280x1024 uint8 and 200 fps that is about 4 400 frames
    (22 s); noisy frames make the file grow every few frames, but the limit cannot rely on the scene.
    Where the flat frame cannot be encoded (a full temporary disk), one byte per 8 rows stands in for it
    (below anything FFV1 makes), which only makes the limit longer.
    """
    if not fps > 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    h, _ = _check_shape(shape)
    try:
        smallest = ffv1_min_frame_bytes(shape, dtype)
    except (OSError, RecorderError) as exc:
        log.warning("FFV1 stall limit: cannot encode a flat frame (%s); assuming %d bytes a frame", exc, h // 8 + 1)
        smallest = h // 8 + 1
    held = math.ceil(FFV1_CLUSTER_S * fps) + math.ceil(FFV1_BUFFER_BYTES / smallest)
    return 2 * held + 16


def next_segment_number(directory, prefix: str = "video_") -> int:
    """One more than the highest number of a segment already in ``directory`` (0 if none, or no folder).

    Every file named ``{prefix}{digits}`` with any suffix counts (video, raw, CSV, or a stray one), so a
    new segment never takes the name of anything there.
    """
    pattern = re.compile(re.escape(prefix) + r"(\d+)(\..*)?")
    try:
        names = os.listdir(directory)
    except OSError:
        return 0
    numbers = [int(m.group(1)) for m in map(pattern.fullmatch, names) if m]
    return max(numbers) + 1 if numbers else 0


def _write_all(f, data) -> None:
    """Write every byte of ``data`` to the unbuffered file ``f``, looping over short writes.

    Raises
    ------
    OSError
        From the write (e.g. ENOSPC), or EIO when a write takes no byte at all (it would loop forever).
    """
    view = memoryview(data).cast("B")
    done, total = 0, len(view)
    while done < total:
        n = f.write(view[done:])
        if not n:
            raise OSError(errno.EIO, f"a write took 0 of the {total - done} bytes left ({done} of {total} written)")
        done += n


def _check_shape(shape) -> tuple:
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"shape: expected (height, width) of positive ints, got {shape!r}")
    return int(shape[0]), int(shape[1])


def _disk_free_mb(path: Path) -> float:
    return shutil.disk_usage(path).free / 1e6


# ---------------------------------------------------------------------------------------------- recorder


class _SegmentError(Exception):
    """A write to a segment failed; the message names the file and says why."""


class _Segment:
    """One segment: its video (raw or FFV1) and timestamp CSV, both created exclusively (never truncating
    a file that exists) and written unbuffered, the CSV row of a frame just before its pixels."""

    def __init__(self, base: Path, codec: str, fps: float, shape: tuple, dtype):
        self.video_path = base.with_suffix(SUFFIX[codec])
        self.csv_path = base.with_suffix(".csv")
        self.codec = codec
        self.frames = 0  # frames whose row and pixels were both handed over without an error
        self.t_first = None
        self.bytes = 0  # raw: bytes in the video file
        self.csv_bytes = 0  # bytes in the CSV
        self.grown_size = 0  # FFV1: the file's size when it last grew, and self.frames then
        self.grown_at = 0
        self.file = self.writer = self.csv = None
        self._created: list[Path] = []
        try:
            self.csv = self._create(self.csv_path)
            if codec == "raw":
                self.rec_dtype = raw_record_dtype(shape, dtype)
                self.file = self._create(self.video_path)
                _write_all(self.file, raw_header(shape, dtype, fps))
                self.bytes = RAW_HEADER_BYTES
            else:
                self._create(self.video_path).close()  # claims the name; FFmpeg then opens the empty file
                self.writer = _ffv1_writer(self.video_path, fps, shape, dtype)
            _write_all(self.csv, CSV_HEADER.encode())
            self.csv_bytes = len(CSV_HEADER)
        except BaseException:
            self._abandon()
            raise

    def _create(self, path: Path):
        f = open(path, "xb", buffering=0)  # exclusive: FileExistsError rather than a truncated recording
        self._created.append(path)
        return f

    def _abandon(self) -> None:
        """A segment that could not be opened: close and remove the files it created (only those)."""
        for f in (self.csv, self.file):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        if self.writer is not None:
            self.writer.release()
        for path in self._created:
            try:
                path.unlink()
            except OSError:
                pass

    def write(self, frame: CapturedFrame) -> None:
        """Write one frame's CSV row, then its pixels.

        Raises
        ------
        _SegmentError
            A write failed (naming the file); the row and any part of the record are cut off again, so the
            files hold exactly the frames before it.
        """
        row = f"{frame.index},{frame.trigger},{frame.t_exposure_ns},{frame.t_captured_ns}\n".encode()
        target = self.csv_path
        try:
            _write_all(self.csv, row)  # first: a frame in the video always has its row
            target = self.video_path
            if self.codec == "raw":
                prefix = struct.pack("<qqqq", frame.index, frame.trigger, frame.t_exposure_ns, frame.t_captured_ns)
                px = np.ascontiguousarray(frame.pixels, dtype=self.rec_dtype["pixels"].base)
                _write_all(self.file, prefix)
                _write_all(self.file, px.data)  # unbuffered: a killed writer leaves at most one torn record
            else:
                self.writer.write(np.ascontiguousarray(frame.pixels))
        except OSError as exc:
            self._roll_back()
            raise _SegmentError(f"{target}: {exc.strerror or exc}") from exc
        except Exception:
            self._roll_back()
            raise
        self.csv_bytes += len(row)
        if self.codec == "raw":
            self.bytes += self.rec_dtype.itemsize
        if self.t_first is None:
            self.t_first = frame.t_exposure_ns
        self.frames += 1

    def _roll_back(self) -> None:
        """Cut the files back to the frames written whole (best effort: truncating needs no disk space)."""
        cuts = [(self.csv_path, self.csv_bytes)] + ([(self.video_path, self.bytes)] if self.codec == "raw" else [])
        for path, size in cuts:
            try:
                os.truncate(path, size)
            except OSError as exc:
                log.warning("%s: cannot cut a failed write back to %d bytes (%s)", path, size, exc.strerror)

    def frames_since_growth(self) -> int:
        """FFV1: frames handed to the writer since its file last grew on disk.

        Raises
        ------
        _SegmentError
            The file is gone or cannot be looked at.
        """
        try:
            size = self.video_path.stat().st_size
        except OSError as exc:
            raise _SegmentError(f"{self.video_path}: {exc.strerror}") from exc
        if size != self.grown_size:
            self.grown_size, self.grown_at = size, self.frames
        return self.frames - self.grown_at

    def size_on_disk(self) -> int:
        try:
            video = self.video_path.stat().st_size
        except OSError:
            video = 0
        try:
            return video + self.csv_path.stat().st_size
        except OSError:
            return video

    def frames_in_video(self) -> int:
        """Whole frames the closed video holds: raw from its size; FFV1 its frame count when the file was
        not finished (a failed writer), else every frame handed over."""
        if self.codec == "raw":
            try:
                size = self.video_path.stat().st_size
            except OSError:
                return 0
            return max(0, size - RAW_HEADER_BYTES) // self.rec_dtype.itemsize
        if mkv_is_complete(self.video_path):
            return self.frames
        return mkv_frame_count(self.video_path)

    def close(self) -> list[int]:
        """Finish the files and make the CSV agree with the video. Never raises: every step is tried, and
        a failure is logged (a full disk fails flushes and trailers).

        Returns
        -------
        list of int
            Frame indices the CSV listed but the video lacks (a writer that stopped writing); their rows
            are cut off the CSV. Empty for a segment written whole.
        """
        for name in ("writer", "file", "csv"):
            obj = getattr(self, name)
            setattr(self, name, None)
            if obj is None:
                continue
            try:
                if name == "writer":
                    obj.release()
                else:
                    obj.close()
            except Exception as exc:  # noqa: BLE001 - closing on a failing disk: say so, go on
                log.warning("%s: closing failed (%s)", self.video_path if name != "csv" else self.csv_path, exc)
        try:
            n = min(self.frames, self.frames_in_video())
            lost = self._cut_rows(n) if n < self.frames else []
        except OSError as exc:
            log.warning("%s: cannot check it against its video (%s)", self.csv_path, exc.strerror)
            return []
        self.frames = n
        return lost

    def _cut_rows(self, n: int) -> list[int]:
        """Cut the CSV after its first ``n`` rows; the frame indices of the rows cut (up to ``self.frames``)."""
        with open(self.csv_path, "rb") as f:
            data = f.read(self.csv_bytes)
        lines = data.split(b"\n")
        keep = len(lines[0]) + 1 + sum(len(line) + 1 for line in lines[1 : n + 1])
        lost = [int(line.split(b",", 1)[0]) for line in lines[n + 1 : self.frames + 1] if line]
        os.truncate(self.csv_path, keep)
        self.csv_bytes = keep
        return lost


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
        Segment file names: ``{prefix}{n:04d}.mkv``, ``n`` going on after the highest already in the
        folder (:attr:`first_segment`).
    disk_free_mb : callable, optional
        ``() -> float`` free MB of the folder's disk (tests); default ``shutil.disk_usage``.
    check_every_s : float
        How often the writer checks the disk (0: before every frame).
    stall_frames : int, optional
        FFV1: frames without the file growing after which the writer counts as failed; default
        :func:`ffv1_stall_frames` (worked out the first time a file has not grown over 64 frames).

    Raises
    ------
    RecorderError
        The folder cannot be made, less than ``min_free_mb`` is free, or the first segment cannot be
        opened (also: a segment file of that name exists; nothing is ever overwritten).
    """

    def __init__(self, directory, config, fps: float, shape: tuple, dtype=np.uint8, *, sample=None,
                 prefix: str = "video_", disk_free_mb=None, check_every_s: float = 1.0,
                 stall_frames: int | None = None):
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
        if stall_frames is not None and stall_frames < 1:
            raise ValueError(f"stall_frames: expected >= 1, got {stall_frames!r}")
        self._stall_frames = stall_frames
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
        self.first_segment = next_segment_number(self.directory, prefix)
        self._next_segment = self.first_segment
        self.segments: list[Path] = []
        self.written = 0
        self.bytes_closed = 0
        self.error = ""
        self.write_ms: list[float] = []
        self._queue: queue.Queue = queue.Queue(maxsize=int(config.queue_frames))
        self._dropped = IndexSet()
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
            self._count_dropped(frame, stopped=True)
            return False
        try:
            self._queue.put_nowait(frame)
            return True
        except queue.Full:
            self._count_dropped(frame, stopped=False)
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
            dropped, ranges = len(self._dropped), self._dropped.ranges()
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
            if isinstance(exc, (_SegmentError, RecorderError)):
                detail = str(exc)
            else:
                where = f"{self._segment.video_path}: " if self._segment is not None else ""
                detail = f"{where}{type(exc).__name__}: {exc}"
            at = f" at frame {frame.index}" if frame is not None else ""
            self._stop_for(f"writer failed{at}: {detail}; recording stopped")
            if frame is not None:
                self._count_dropped(frame, stopped=True)  # the frame it failed on
            self._drain()
        finally:
            note = self._close_segment()
            if note:  # a video found short only now, at the end
                self._stopped.set()
                self.error = f"{self.error}; {note}" if self.error else f"writer failed: {note}"
                log.error("recorder %s: %s", self.directory, self.error)

    def _write(self, frame: CapturedFrame) -> None:
        seg = self._segment
        if seg is not None and self._rotate_due(seg, frame):
            note = self._close_segment()
            if note:
                raise _SegmentError(note)
            seg = None
        if seg is None:
            seg = self._open_segment()
        if seg.codec == "ffv1":
            self._check_growing(seg)
        t0 = time.perf_counter_ns()
        self._write_frame(seg, frame)
        self.write_ms.append((time.perf_counter_ns() - t0) / 1e6)
        if len(self.write_ms) > 100_000:
            del self.write_ms[:50_000]
        self.written += 1
        now = time.monotonic_ns()
        self._t_start = self._t_start or now
        self._t_last = now

    def _check_growing(self, seg: _Segment) -> None:
        """Raise when the FFV1 file has not grown over the stall limit (see the module docstring)."""
        held = seg.frames_since_growth()
        if held < (self._stall_frames or 64):
            return
        if self._stall_frames is None:
            self._stall_frames = ffv1_stall_frames(self.fps, self.shape, self.dtype)
            log.debug("recorder %s: FFV1 stall limit %d frames", self.directory, self._stall_frames)
        if held >= self._stall_frames:
            raise _SegmentError(f"{seg.video_path}: the file has not grown over the last {held} frames "
                                f"(FFmpeg reports no write errors: a full disk, a quota or an I/O error?)")

    def _open_segment(self) -> _Segment:
        base = self.directory / f"{self.prefix}{self._next_segment:04d}"
        self._next_segment += 1
        try:
            seg = _Segment(base, self.config.codec, self.fps, self.shape, self.dtype)
        except FileExistsError as exc:
            raise RecorderError(f"{exc.filename}: already exists; the recorder never overwrites a recording "
                                f"(is another one writing to {self.directory}?)") from None
        except OSError as exc:
            raise RecorderError(f"{exc.filename or base}: cannot create the segment ({exc.strerror})") from None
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

    def _close_segment(self) -> str:
        """Close the segment (never raises). When its video turned out to lack frames that its CSV listed
        (an FFV1 writer that stopped writing), their rows are gone, they move from ``written`` to dropped,
        and the returned note says so, naming the file; else ""."""
        seg, self._segment = self._segment, None
        if seg is None:
            return ""
        handed = seg.frames
        lost = seg.close()
        self.bytes_closed += seg.size_on_disk()
        if seg.frames == handed:
            return ""
        self.written -= handed - seg.frames
        for i in lost:
            self._count_dropped_index(i, stopped=True)
        return (f"{seg.video_path} holds {seg.frames} of the {handed} frames handed to its writer (it stopped writing "
                f"without an error: a full disk?); the {handed - seg.frames} others are counted as dropped and "
                f"their CSV rows removed")

    def _stop_for(self, reason: str) -> None:
        self._stopped.set()
        note = self._close_segment()
        self.error = f"{reason}; {note}" if note else reason
        log.error("recorder %s: %s", self.directory, self.error)

    def _count_dropped(self, frame: CapturedFrame, stopped: bool) -> None:
        self._count_dropped_index(frame.index, stopped)

    def _count_dropped_index(self, index: int, stopped: bool) -> None:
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
    p.add_argument("--size", type=frame_size, default=(640, 512), help="frame size WxH (default 640x512)")
    p.add_argument("--fps", type=positive(float), default=200.0, help="frame rate to submit at (default 200)")
    p.add_argument("--seconds", type=positive(float), default=20.0, help="length of the run (default 20 s; the issue's soak is 600)")
    p.add_argument("--codec", choices=sorted(SUFFIX), default="ffv1", help="video codec (default ffv1)")
    p.add_argument("--dir", default=None, help="where to write (default a temporary folder, removed after)")
    p.add_argument("--queue", type=positive(int), default=256, help="recorder queue length in frames (default 256)")
    p.add_argument("--verify", action="store_true", help="read every frame back after the run and compare bit for bit")
    p.add_argument("-o", "--output", default=None, help="write the JSON report here")
    a = p.parse_args(argv)
    w, h = a.size
    import cv2

    cv2.setNumThreads(1)
    report = bench(w, h, a.fps, a.seconds, a.codec, a.dir, a.queue, keep_files=a.dir is not None, verify=a.verify)
    print(report.table())
    if a.output:
        report.write(a.output)
    return 0
