"""The files of a recording: what the recorder (``capture/recorder/``) writes and :mod:`rig.video` reads.

A recording is a folder of segments, numbered in recording order (``video_9999`` before ``video_10000``)::

    video_0000.mkv   FFV1 in Matroska (lossless, grey8 or grey16le), or
    video_0000.raw   the raw format below, for rates an encoder cannot hold;
    video_0000.csv   one row per frame of that segment, in the order the frames are stored

Timestamp CSV columns (:data:`CSV_COLUMNS`): ``epoch, frame, trigger, t_exposure_ns, t_captured_ns``
(the capture start, the camera's frame index, the trigger-box pulse or -1, and CLOCK_MONOTONIC
nanoseconds) and ``roi_x, roi_y``: where the frame's stored crop sits in the whole frame (pixels, x right,
y down, the crop's top-left pixel), both -1 for a frame stored whole. A row is written before its frame,
so after a crash the CSV may list a few frames more than the video holds, never fewer. Older recordings
have the four columns ``frame, trigger, t_exposure_ns, t_captured_ns`` (read as epoch 0, whole frames).

Matroska segments: stream 0 holds whole frames (every frame in ``full`` mode; keyframes in ``roi``
mode), stream 1 (``roi`` mode only) the fish's crop, all of one size per segment. Packets are in frame
order: the k-th packet of the file is the frame of the k-th CSV row. Presentation times are the exposure
times since the recording's first frame, rounded to the container's millisecond; exact times only in the
CSV.

Raw format (``.raw``, little-endian): a 64-byte header ``magic "VFISHRAW"``, ``u32 version (1)``,
``u32 header_bytes (64)``, ``u32 height``, ``u32 width``, ``u32 bytes_per_pixel (1 or 2)``,
``u32 record_bytes``, ``f64 fps``, zero padding; then one record per frame: ``i64 frame``, ``i64 trigger``,
``i64 t_exposure_ns``, ``i64 t_captured_ns``, then ``height*width`` pixels (uint8 or uint16, row-major).
A torn last record (a killed writer) is ignored by :func:`read_raw`.
"""

from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import VfishError

CSV_COLUMNS = ("epoch", "frame", "trigger", "t_exposure_ns", "t_captured_ns", "roi_x", "roi_y")
CSV_HEADER = ",".join(CSV_COLUMNS) + "\n"
LEGACY_COLUMNS = ("frame", "trigger", "t_exposure_ns", "t_captured_ns")
SEGMENT_PREFIX = "video_"
VIDEO_SUFFIXES = (".mkv", ".raw")

RAW_MAGIC = b"VFISHRAW"
RAW_VERSION = 1
RAW_HEADER_BYTES = 64
RAW_PREFIX_BYTES = 32
_RAW_HEADER = struct.Struct("<8sIIIIIId")


class RecordingError(VfishError):
    """A recording's file is not what the recorder writes; the message names the file and the line."""


def csv_row(epoch: int, frame: int, trigger: int, t_exposure_ns: int, t_captured_ns: int,
            roi_x: int = -1, roi_y: int = -1) -> bytes:
    """One line of the timestamp CSV, newline included."""
    return f"{epoch},{frame},{trigger},{t_exposure_ns},{t_captured_ns},{roi_x},{roi_y}\n".encode()


def csv_kind(header_line: str) -> str | None:
    """``"current"`` or ``"legacy"`` for a timestamp CSV's first line, None for any other."""
    cols = tuple(c.strip() for c in header_line.strip().split(","))
    if cols == CSV_COLUMNS:
        return "current"
    if cols[:4] == LEGACY_COLUMNS:
        return "legacy"
    return None


def is_timestamps_csv(path) -> bool:
    """Whether a file's first line is the header of a timestamp CSV (either layout)."""
    try:
        with open(path, errors="replace") as f:
            return csv_kind(f.readline()) is not None
    except OSError:
        return False


def read_csv(path) -> np.ndarray:
    """The rows of a timestamp CSV, shape (n, 7) int64, columns :data:`CSV_COLUMNS`.

    A half-written last line (a killed writer) is not a row. Legacy rows get epoch 0 and roi -1.

    Raises
    ------
    RecordingError
        Not a timestamp CSV, or a line that is not integers (naming the file and line).
    """
    path = Path(path)
    rows = []
    lineno = 1
    try:
        with open(path, newline="", errors="strict") as f:
            kind = csv_kind(f.readline())
            if kind is None:
                raise RecordingError(f"{path}: line 1: expected the header {CSV_HEADER.strip()}")
            width = len(CSV_COLUMNS) if kind == "current" else len(LEGACY_COLUMNS)
            words = {4: "four", 7: "seven"}[width]
            for lineno, line in enumerate(f, start=2):
                if not line.endswith("\n"):
                    break  # a half-written last line is not a row
                if not line.strip():
                    continue
                try:
                    values = [int(v) for v in line.split(",")[:width]]
                except ValueError:
                    raise RecordingError(f"{path}: line {lineno}: expected {words} integers") from None
                if len(values) != width:
                    raise RecordingError(f"{path}: line {lineno}: expected {words} integers")
                rows.append(values if kind == "current" else [0, *values, -1, -1])
    except UnicodeDecodeError:
        raise RecordingError(f"{path}: after line {lineno}: not a text CSV") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror})") from None
    return np.array(rows, np.int64).reshape(-1, len(CSV_COLUMNS))


def next_segment_number(directory, prefix: str = SEGMENT_PREFIX) -> int:
    """One more than the highest segment number in ``directory`` (0 if none, or no folder).

    Every file named ``{prefix}{digits}`` with any suffix counts, so a new segment never takes the name
    of anything there.
    """
    pattern = re.compile(re.escape(prefix) + r"(\d+)(\..*)?")
    try:
        names = os.listdir(directory)
    except OSError:
        return 0
    numbers = [int(m.group(1)) for m in map(pattern.fullmatch, names) if m]
    return max(numbers) + 1 if numbers else 0


def natural_key(path) -> list:
    """Sort key of a file name with its digit runs as numbers: ``video_9999`` before ``video_10000``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", Path(path).name)]


def segments(directory) -> list[Path]:
    """The recording segments in a folder (videos with a timestamp CSV beside), in recording order."""
    d = Path(directory)
    try:
        files = [f for f in d.iterdir() if f.suffix.lower() in VIDEO_SUFFIXES + (".avi",)]
    except OSError:
        return []
    return sorted((f for f in files if is_timestamps_csv(f.with_suffix(".csv"))), key=natural_key)


# ---------------------------------------------------------------------------------------------- raw format


def _check_shape(shape) -> tuple:
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"shape: expected (height, width) of positive ints, got {shape!r}")
    return int(shape[0]), int(shape[1])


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
    RecordingError
        Not a vfish raw file, or a version this code does not read (naming the file).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(RAW_HEADER_BYTES)
        size = path.stat().st_size
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror})") from None
    if len(head) < _RAW_HEADER.size or head[:8] != RAW_MAGIC:
        raise RecordingError(f"{path}: not a vfish raw recording (no VFISHRAW header)")
    _, version, header_bytes, h, w, bpp, record_bytes, fps = _RAW_HEADER.unpack(head[: _RAW_HEADER.size])
    if version != RAW_VERSION:
        raise RecordingError(f"{path}: raw format version {version}, this reads version {RAW_VERSION}")
    dtype = {1: np.uint8, 2: np.uint16}.get(bpp)
    if dtype is None:
        raise RecordingError(f"{path}: {bpp} bytes per pixel, expected 1 or 2")
    rec = raw_record_dtype((h, w), dtype)
    if rec.itemsize != record_bytes:
        raise RecordingError(f"{path}: record size {record_bytes} does not match {h}x{w}x{bpp} (+{RAW_PREFIX_BYTES})")
    n, torn = divmod(max(0, size - header_bytes), record_bytes)
    if n == 0:
        records = np.zeros(0, dtype=rec)
    else:
        records = np.memmap(path, dtype=rec, mode="r", offset=header_bytes, shape=(n,))
    return RawRecording(records, float(fps), (h, w), np.dtype(dtype), int(torn))
