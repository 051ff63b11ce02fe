"""A video file or image sequence as a frame source.

Plays any OpenCV-readable video (FFmpeg backend), a folder of images, or a glob pattern of images, in
real time (paced at the file's rate) or as fast as possible. Colour frames become grey (grey video that
OpenCV returns as 3-channel BGR: one channel). A recording made by the recorder — a video with a
timestamp CSV beside it (``frame, trigger, t_exposure_ns, t_captured_ns``) — is replayed with its own
timestamps: the original frame indices, trigger indices, and the original spacing of exposures. A CSV
beside a video is taken as its timestamps only when its header is the recorder's; any other CSV there (a
poses CSV saved as ``clip.csv``, say) is ignored with a warning.
"""

from __future__ import annotations

import csv
import glob
import logging
import re
import time
from pathlib import Path

import numpy as np

from capture.recorder import CSV_HEADER
from capture.source import CapturedFrame, EndOfStream, FrameSource, SourceError
from rig.config import ConfigError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = {".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm"}
TIMESTAMP_COLUMNS = CSV_HEADER.strip().split(",")  # the recorder's


def to_grey(image: np.ndarray) -> np.ndarray:
    """Grey (h, w) uint8/uint16 from a decoded image (grey, BGR or BGRA)."""
    import cv2

    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        b, g, r = image[:, :, 0], image[:, :, 1], image[:, :, 2]
        if np.array_equal(b, g) and np.array_equal(g, r):
            return np.ascontiguousarray(b)
        return cv2.cvtColor(image[:, :, :3], cv2.COLOR_BGR2GRAY)
    raise SourceError(f"unsupported image shape {image.shape}")


def _is_timestamp_header(header: list[str] | None) -> bool:
    """Whether a CSV header row starts with the recorder's columns (:data:`TIMESTAMP_COLUMNS`)."""
    return header is not None and [h.strip() for h in header[:4]] == TIMESTAMP_COLUMNS


def is_timestamps_csv(path: Path) -> bool:
    """Whether a file's first line is the header of the recorder's timestamp CSV.

    Parameters
    ----------
    path : Path
        The CSV to look at; only its first line is read.

    Returns
    -------
    bool
        True when the header starts ``frame,trigger,t_exposure_ns,t_captured_ns``; False for any other
        header, an empty file, or a file that cannot be read as text.
    """
    try:
        with open(path, newline="", errors="replace") as f:
            return _is_timestamp_header(next(csv.reader(f), None))
    except (OSError, csv.Error):
        return False


def timestamps_path(video: Path) -> Path | None:
    """The recorder's timestamp CSV beside a video, if any.

    Parameters
    ----------
    video : Path
        The video file; the candidates are ``clip.timestamps.csv`` then ``clip.csv`` beside it.

    Returns
    -------
    Path or None
        The first candidate whose header is the recorder's (:func:`is_timestamps_csv`). A candidate with
        another header (a poses CSV saved as ``clip.csv``, say) is not the video's timestamps: it is
        ignored, with one warning naming it. None when no candidate is the recorder's.
    """
    for candidate in (video.with_suffix(".timestamps.csv"), video.with_suffix(".csv")):
        if not candidate.exists():
            continue
        if is_timestamps_csv(candidate):
            return candidate
        log.warning("%s: not a timestamp CSV (its header is not %s): ignored, %s plays as a plain video",
                    candidate, ",".join(TIMESTAMP_COLUMNS), video.name)
    return None


def read_timestamps(path: Path) -> list[tuple[int, int, int, int]]:
    """Rows ``(frame, trigger, t_exposure_ns, t_captured_ns)`` of a recording's timestamp CSV."""
    rows = []
    lineno = 1
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if not _is_timestamp_header(header):
                raise SourceError(f"{path}: line 1: expected the header {','.join(TIMESTAMP_COLUMNS)}")
            for lineno, row in enumerate(reader, start=2):
                if not row:
                    continue
                try:
                    rows.append(tuple(int(v) for v in row[:4]))
                except ValueError:
                    raise SourceError(f"{path}: line {lineno}: expected four integers") from None
                if len(rows[-1]) != 4:
                    raise SourceError(f"{path}: line {lineno}: expected four integers")
    except (UnicodeDecodeError, csv.Error) as exc:  # bytes that are not text (a damaged disk, another file type)
        raise SourceError(f"{path}: after line {lineno}: not a text CSV ({type(exc).__name__})") from None
    return rows


class _Segment:
    """One file of the input: a video (with ``timestamps_file``, the recorder's CSV, if it has one), a raw
    recording segment, or a list of images."""

    def __init__(self, kind: str, path: str, images=None, timestamps_file: Path | None = None):
        self.kind, self.path, self.images = kind, path, images or []
        self.timestamps_file = timestamps_file
        self.timestamps = None
        self._cap = None
        self._raw = None
        self._pos = 0

    def open(self):
        import cv2

        if self.kind == "video":
            self._cap = cv2.VideoCapture(self.path, cv2.CAP_FFMPEG)
            if not self._cap.isOpened():
                raise SourceError(f"{self.path}: not a readable video")
            if self.timestamps is None and self.timestamps_file is not None:  # read once, not at every loop
                self.timestamps = read_timestamps(self.timestamps_file)
        elif self.kind == "raw":
            from capture.recorder import read_raw

            self._raw = read_raw(self.path)
            self.timestamps = [tuple(int(r[k]) for k in ("frame", "trigger", "t_exposure_ns", "t_captured_ns")) for r in self._raw.records]
        self._pos = 0

    @property
    def fps(self) -> float:
        import cv2

        if self.kind == "video":
            return float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if self.kind == "raw":
            return float(self._raw.fps)
        return 0.0

    def read(self):
        """The next frame (grey) of this segment; None at its end; False for an unreadable image."""
        import cv2

        i = self._pos
        self._pos += 1
        if self.kind == "video":
            if self._cap is None:  # closed: nothing more to read
                return None
            ok, image = self._cap.read()
            return to_grey(image) if ok and image is not None else None
        if self.kind == "raw":
            return np.array(self._raw.pixels[i]) if self._raw is not None and i < len(self._raw) else None
        if i >= len(self.images):
            return None
        image = cv2.imread(self.images[i], cv2.IMREAD_UNCHANGED)
        return False if image is None else to_grey(image)

    def close(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._raw = None


def _natural_key(path: Path) -> list:
    """Sort key of a file name with its digit runs as numbers: ``video_9999`` before ``video_10000``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def find_segments(path: str) -> list[_Segment]:
    """What a path names: a video, a raw segment, a recording folder (``video_0000.mkv``, ``video_0001.mkv``
    ... each with its timestamp CSV), a folder of images, or a glob pattern of images."""
    p = Path(path)
    if p.is_dir():
        recorded = []
        for f in sorted((f for f in p.iterdir() if f.suffix.lower() in (".mkv", ".avi", ".raw")), key=_natural_key):
            if f.suffix.lower() == ".raw" and f.with_suffix(".csv").exists():
                recorded.append(_Segment("raw", str(f)))
            elif f.suffix.lower() != ".raw" and (ts := timestamps_path(f)) is not None:
                recorded.append(_Segment("video", str(f), timestamps_file=ts))
        if recorded:
            return recorded
        images = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise SourceError(f"{p}: folder has no images ({', '.join(sorted(IMAGE_SUFFIXES))}) and no recording")
        return [_Segment("images", str(p), images)]
    if any(ch in path for ch in "*?["):
        images = sorted(glob.glob(path))
        if not images:
            raise SourceError(f"{path}: pattern matches no files")
        return [_Segment("images", path, images)]
    if not p.exists():
        raise SourceError(f"{p}: no such file")
    if p.suffix.lower() == ".raw":
        return [_Segment("raw", str(p))]
    return [_Segment("video", str(p), timestamps_file=timestamps_path(p))]


class FileSource(FrameSource):
    """Frames from a file (``[capture] source = "file"``, ``[capture] file = PATH``).

    Parameters
    ----------
    path : str
        Video file, raw segment, recording folder, folder of images, or glob pattern.
    realtime : bool
        Pace at the file's rate (its own timestamps for a recording); False: as fast as possible.
    loop : bool
        Start again at the end. Frame indices keep counting up without a gap: a recording's indices go
        on from the last one served (its own gaps, the camera's drops, are kept within each pass).
    fps : float
        Rate for image sequences and files that do not say (default 30).

    Notes
    -----
    Frame indices: a recording's own (from its timestamp CSV); past the end of a CSV shorter than its
    video, one more than the last index, with trigger -1 and the nominal spacing (and one warning naming
    the CSV). Otherwise the frame's position in the input, counting unreadable images: an image that
    cannot be read is skipped with a warning, leaves a gap in the indices (a drop, downstream) and is
    listed in ``failed_frames``.
    """

    name = "file"

    def __init__(self, path: str, realtime: bool = True, loop: bool = False, fps: float = 0.0):
        if not path:
            raise SourceError("file source: no file given ([capture] file)")
        self.path = str(path)
        self.realtime = realtime
        self.loop = loop
        self._fps_hint = fps
        self.fps = 0.0
        self._segments: list[_Segment] = []
        self.failed_frames: list[int] = []

    @classmethod
    def from_config(cls, config):
        return cls(config.file, realtime=config.realtime, loop=config.loop, fps=0.0)

    @classmethod
    def check_config(cls, config) -> None:
        """``[capture] file`` names something to read: a file, a recording or image folder, or a pattern
        that matches files (whether its frames decode shows when it is read)."""
        if not config.capture.file:
            raise ConfigError('[capture] file: no file given (source = "file")')
        try:
            find_segments(config.capture.file)
        except SourceError as exc:
            raise ConfigError(f"[capture] file: {exc}") from None

    def open(self) -> None:
        self._segments = find_segments(self.path)
        first = self._first_frame()
        self._open_segment(0)
        self.fps = self._fps_hint or self._segment.fps or 30.0
        self.shape = first.shape[:2]
        self.dtype = first.dtype
        self._served = 0
        self._position = 0  # frames read from the input so far, over all segments and loops
        self._loops = 0
        self._index_offset = 0
        self._last_index = -1
        self._rebase = False  # after a loop: the next recorded index continues from the last one served
        self._ended = False
        self._warned: set[str] = set()  # files already named in a warning (once each, not every loop)
        self._t0 = time.monotonic_ns()
        self._file_t0 = None
        self._last_due = None

    def _first_frame(self) -> np.ndarray:
        """The first decodable frame of the first segment (it sets ``shape`` and ``dtype``).

        Unreadable images before it are passed over here (and skipped with a warning when read); the
        segment is closed again.

        Returns
        -------
        ndarray, shape (h, w), uint8 or uint16
            Grey pixels.

        Raises
        ------
        SourceError
            No frame can be decoded: naming the video, or the folder and one of its unreadable images.
        """
        self._open_segment(0)
        seg = self._segment
        unreadable = []
        try:
            while (pixels := seg.read()) is False:
                unreadable.append(seg.images[seg._pos - 1])
        finally:
            seg.close()
        if pixels is None and unreadable:
            raise SourceError(f"{seg.path}: none of its {len(unreadable)} images can be read (e.g. {unreadable[0]})")
        if pixels is None:
            raise SourceError(f"{seg.path}: no frame could be decoded")
        return pixels

    def _open_segment(self, k: int) -> None:
        from capture.recorder import RecorderError

        self._k = k
        self._segment = self._segments[k]
        try:
            self._segment.open()
        except RecorderError as exc:
            raise SourceError(str(exc)) from None

    def _warn_once(self, key: str, message: str, *args) -> None:
        """Log ``message`` as a warning the first time ``key`` (a file name) comes up."""
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message, *args)

    def _next_pixels(self):
        """The next readable frame of the input, or None at its end.

        Returns
        -------
        tuple or None
            ``(pixels, row, segment, k)``: grey pixels, the frame's timestamp row
            ``(frame, trigger, t_exposure_ns, t_captured_ns)`` (None without one), the segment it comes
            from and its position ``k`` in that segment.
        """
        while True:
            seg = self._segment
            row_index = seg._pos
            pixels = seg.read()
            if pixels is False:  # an unreadable image: skipped, its index left as a gap and in failed_frames
                name = seg.images[row_index]
                self._warn_once(name, "%s: unreadable image: frame %d skipped (a gap in the frame indices)",
                                name, self._position)
                self.failed_frames.append(self._position)
                self._position += 1
                continue
            if pixels is not None:
                self._position += 1
                row = seg.timestamps[row_index] if seg.timestamps is not None and row_index < len(seg.timestamps) else None
                return pixels, row, seg, row_index
            seg.close()
            if self._k + 1 < len(self._segments):
                self._open_segment(self._k + 1)
                continue
            if self.loop and self._served > 0:
                self._loops += 1
                self._rebase = True
                self._file_t0 = None
                self._open_segment(0)
                continue
            return None

    def read(self) -> CapturedFrame:
        """The next frame; blocks until it is due when ``realtime``.

        Raises
        ------
        EndOfStream
            At the end of the input (without ``loop``), and at every read after it.
        SourceError
            A segment of a recording cannot be opened.
        """
        if self._ended:
            raise EndOfStream(f"{self.path}: end of input after {self._position} frames")
        got = self._next_pixels()
        if got is None:
            self._ended = True
            raise EndOfStream(f"{self.path}: end of input after {self._position} frames")
        pixels, row, seg, k = got
        period_ns = int(1e9 / self.fps)
        if row is not None:  # a recording: its own indices, triggers and spacing of exposures
            frame, trigger, t_exp, _ = row
            if self._file_t0 is None:
                self._file_t0 = t_exp
                self._loop_t0 = self._last_due + period_ns if self._last_due is not None else self._t0
            if self._rebase:  # a new pass: go on from the last index, not from the recording's first
                self._index_offset = self._last_index + 1 - frame
                self._rebase = False
            index = self._index_offset + frame
            due = self._loop_t0 + (t_exp - self._file_t0)
        elif seg.timestamps is not None:  # a recording whose CSV ends before its video
            self._warn_once(str(seg.timestamps_file), "%s: timestamps end after %d rows but %s goes on: its frame %d "
                            "(served as frame %d) and later ones get trigger -1 and the nominal %g fps spacing",
                            seg.timestamps_file, len(seg.timestamps), Path(seg.path).name, k, self._last_index + 1,
                            self.fps)
            index, trigger = self._last_index + 1, -1
            due = self._last_due + period_ns if self._last_due is not None else self._t0
        else:  # its position in the input: unreadable images leave gaps
            index, trigger = self._position - 1, -1
            due = self._t0 + int(round(index * 1e9 / self.fps))
        self._last_index = index
        self._last_due = due
        if self.realtime:
            wait = due - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait / 1e9)
        self._served += 1
        t_exposure = due if self.realtime else time.monotonic_ns()
        return CapturedFrame(pixels=np.ascontiguousarray(pixels), index=index, t_exposure_ns=t_exposure,
                             t_captured_ns=time.monotonic_ns(), trigger=trigger)

    def close(self) -> None:
        for seg in self._segments:
            seg.close()
