"""One segment of a recording on disk: its video (FFV1 through PyAV, or raw) and its timestamp CSV.

Both files are created exclusively (a recording is never truncated or overwritten) and written
unbuffered, the CSV row of a frame just before its pixels, so a frame in the video always has its row.
A write that fails raises :class:`SegmentError` naming the file, after cutting the files back to the
frames written whole. File layouts: :mod:`rig.recording`.

FFV1 goes through PyAV into a Python file object, so a failed write (a full disk, a quota, an I/O error)
raises here instead of being kept inside FFmpeg. The Matroska muxer closes a cluster every
:data:`CLUSTER_MS` of stream time and flushes it at once, so a killed capture loses at most that much
video (its CSV rows stay and name the frames).
"""

from __future__ import annotations

import errno
import logging
import os
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np

from rig import recording

log = logging.getLogger(__name__)

SUFFIX = {"ffv1": ".mkv", "raw": ".raw"}
CLUSTER_MS = 200
TIME_BASE = Fraction(1, 1000)  # Matroska's millisecond


class SegmentError(Exception):
    """A write to a segment failed; the message names the file and says why."""


def write_all(f, data) -> None:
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


def ffv1_slices(threads: int) -> int:
    """FFV1 slices for ``threads`` encoding threads: at least one per thread, a count FFV1 accepts."""
    for n in (4, 6, 9, 12, 16, 24, 30):
        if n >= threads:
            return n
    return 30


class _Segment:
    """What both kinds share: the CSV, exclusive creation, roll-back, size."""

    codec = ""

    def __init__(self, base: Path):
        self.video_path = base.with_suffix(SUFFIX[self.codec])
        self.csv_path = base.with_suffix(".csv")
        self.frames = 0  # frames whose row and pixels were both handed over without an error
        self.t_first = None
        self.csv_bytes = 0
        self.bytes = 0  # the video's bytes handed over (raw: in the file)
        self.csv = None
        self._created: list[Path] = []

    def _create(self, path: Path):
        f = open(path, "xb", buffering=0)  # exclusive: FileExistsError rather than a truncated recording
        self._created.append(path)
        return f

    def _open_csv(self) -> None:
        self.csv = self._create(self.csv_path)
        write_all(self.csv, recording.CSV_HEADER.encode())
        self.csv_bytes = len(recording.CSV_HEADER)

    def _abandon(self) -> None:
        """A segment that could not be opened: close and remove the files it created (only those)."""
        self._close_files()
        for path in self._created:
            try:
                path.unlink()
            except OSError:
                pass

    def _close_files(self) -> None:
        raise NotImplementedError

    def _cut(self, path: Path, size: int) -> None:
        try:
            os.truncate(path, size)
        except OSError as exc:
            log.warning("%s: cannot cut a failed write back to %d bytes (%s)", path, size, exc.strerror)

    def size_on_disk(self) -> int:
        total = 0
        for p in (self.video_path, self.csv_path):
            try:
                total += p.stat().st_size
            except OSError:
                pass
        return total

    def _cut_rows(self, n: int) -> list[int]:
        """Cut the CSV after its first ``n`` rows; the camera frame indices of the rows cut."""
        with open(self.csv_path, "rb") as f:
            data = f.read(self.csv_bytes)
        lines = data.split(b"\n")
        keep = len(lines[0]) + 1 + sum(len(line) + 1 for line in lines[1 : n + 1])
        lost = [int(line.split(b",")[1]) for line in lines[n + 1 : self.frames + 1] if line]
        os.truncate(self.csv_path, keep)
        self.csv_bytes = keep
        return lost


class RawSegment(_Segment):
    """A raw segment: every frame whole, one fixed-size record each (:mod:`rig.recording`)."""

    codec = "raw"

    def __init__(self, base: Path, fps: float, shape: tuple, dtype):
        super().__init__(base)
        self.file = None
        self.rec_dtype = recording.raw_record_dtype(shape, dtype)
        try:
            self._open_csv()
            self.file = self._create(self.video_path)
            write_all(self.file, recording.raw_header(shape, dtype, fps))
            self.bytes = recording.RAW_HEADER_BYTES
        except BaseException:
            self._abandon()
            raise

    def write(self, epoch: int, index: int, trigger: int, t_exp: int, t_cap: int, pixels: np.ndarray,
              roi=None) -> None:
        """Write one frame's CSV row, then its record (``roi`` must be None: raw stores whole frames)."""
        row = recording.csv_row(epoch, index, trigger, t_exp, t_cap)
        target = self.csv_path
        try:
            write_all(self.csv, row)
            target = self.video_path
            write_all(self.file, struct.pack("<qqqq", index, trigger, t_exp, t_cap))
            write_all(self.file, np.ascontiguousarray(pixels, dtype=self.rec_dtype["pixels"].base).data)
        except OSError as exc:
            self._cut(self.csv_path, self.csv_bytes)
            self._cut(self.video_path, self.bytes)
            raise SegmentError(f"{target}: {exc.strerror or exc}") from exc
        self.csv_bytes += len(row)
        self.bytes += self.rec_dtype.itemsize
        self.t_first = t_exp if self.t_first is None else self.t_first
        self.frames += 1

    def _close_files(self) -> None:
        for f in (self.csv, self.file):
            if f is not None:
                try:
                    f.close()
                except OSError as exc:
                    log.warning("%s: closing failed (%s)", self.video_path, exc.strerror)
        self.csv = self.file = None

    def close(self) -> list[int]:
        """Finish the files (never raises); the frames the CSV lists that the video lacks (none here)."""
        self._close_files()
        return []


class Ffv1Segment(_Segment):
    """An FFV1 segment in Matroska: stream 0 whole frames, stream 1 (``crop`` given) the fish's crops.

    Parameters
    ----------
    base : Path
        File name without suffix.
    fps : float
        Nominal rate (the container's).
    shape : (h, w)
    dtype : uint8 or uint16
    crop : (h, w) or None
        Size of the crops (``roi`` mode).
    threads : int
        Encoding threads (slice threads of FFV1 level 3).
    t0_ns : int or None
        Exposure time of the recording's first frame: presentation times count from it (None: this
        segment's first frame).
    """

    codec = "ffv1"

    def __init__(self, base: Path, fps: float, shape: tuple, dtype, crop=None, threads: int = 1, t0_ns: int | None = None):
        import av

        super().__init__(base)
        self.file = self.container = None
        self.t0_ns = t0_ns
        self.pix_fmt = "gray16le" if np.dtype(dtype) == np.uint16 else "gray"
        self._last_pts = {}
        try:
            self._open_csv()
            self.file = self._create(self.video_path)
            self.container = av.open(self.file, "w", format="matroska",
                                     container_options={"cluster_time_limit": str(CLUSTER_MS), "flush_packets": "1"})
            self.streams = [self._stream(fps, shape, threads)]
            if crop is not None:
                self.streams.append(self._stream(fps, crop, threads))
        except BaseException:
            self._abandon()
            raise

    def _stream(self, fps, shape, threads):
        h, w = shape
        s = self.container.add_stream("ffv1", rate=Fraction(fps).limit_denominator(1001))
        s.width, s.height, s.pix_fmt = int(w), int(h), self.pix_fmt
        s.time_base = TIME_BASE
        s.codec_context.time_base = TIME_BASE
        s.thread_type = "SLICE"
        s.codec_context.thread_count = max(1, int(threads))
        s.options = {"level": "3", "slices": str(ffv1_slices(threads)), "slicecrc": "1", "g": "1"}
        return s

    def write(self, epoch: int, index: int, trigger: int, t_exp: int, t_cap: int, pixels: np.ndarray,
              roi=None) -> None:
        """Write one frame's CSV row, then encode its pixels: whole (``roi`` None) or the crop whose
        top-left pixel is ``roi`` = (x, y)."""
        import av

        x, y = roi if roi is not None else (-1, -1)
        row = recording.csv_row(epoch, index, trigger, t_exp, t_cap, x, y)
        stream = self.streams[0 if roi is None else 1]
        if self.t0_ns is None:
            self.t0_ns = int(t_exp)
        pts = round((t_exp - self.t0_ns) / 1e6)
        pts = max(pts, self._last_pts.get(stream.index, pts - 1) + 1)  # strictly increasing per stream
        target = self.csv_path
        try:
            write_all(self.csv, row)
            target = self.video_path
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(pixels), format=self.pix_fmt)
            frame.pts = pts
            frame.time_base = TIME_BASE
            for packet in stream.encode(frame):
                self.bytes += packet.size
                self.container.mux(packet)
        except (OSError, av.FFmpegError) as exc:
            self._cut(self.csv_path, self.csv_bytes)
            raise SegmentError(f"{target}: {getattr(exc, 'strerror', None) or exc}") from exc
        self._last_pts[stream.index] = pts
        self.csv_bytes += len(row)
        self.t_first = t_exp if self.t_first is None else self.t_first
        self.frames += 1

    def _close_files(self) -> None:
        if self.container is not None:
            try:
                for s in self.streams if hasattr(self, "streams") else []:
                    for packet in s.encode(None):
                        self.container.mux(packet)
            except Exception as exc:  # noqa: BLE001 - closing on a failing disk: say so, go on
                log.warning("%s: flushing the encoder failed (%s)", self.video_path, exc)
            try:
                self.container.close()
            except Exception as exc:  # noqa: BLE001
                log.warning("%s: writing the trailer failed (%s)", self.video_path, exc)
        for f in (self.file, self.csv):
            if f is not None:
                try:
                    f.close()
                except OSError as exc:
                    log.warning("%s: closing failed (%s)", f.name, exc.strerror)
        self.container = self.file = self.csv = None

    def close(self, complete: bool = True) -> list[int]:
        """Finish the files and make the CSV agree with the video. Never raises.

        Parameters
        ----------
        complete : bool
            False after a failed write: the video is counted (whole packets, what a reader decodes) and
            the CSV rows of frames it lacks are cut off.

        Returns
        -------
        list of int
            Camera frame indices the CSV listed but the video lacks; empty for a segment written whole.
        """
        self._close_files()
        if complete:
            return []
        try:
            n = min(self.frames, count_packets(self.video_path))
            lost = self._cut_rows(n) if n < self.frames else []
        except OSError as exc:
            log.warning("%s: cannot check it against its video (%s)", self.csv_path, exc.strerror)
            return []
        self.frames = n
        return lost


def count_packets(path) -> int:
    """Whole frames in a Matroska file, finished or not: the packets its demuxer reads (0 if none)."""
    import av

    n = 0
    try:
        with av.open(str(path)) as c:
            for packet in c.demux(*c.streams.video):
                n += bool(packet.size)
    except (av.FFmpegError, OSError):
        pass
    return n
