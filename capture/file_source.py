"""A video file or image sequence as a frame source.

Plays any OpenCV-readable video (FFmpeg backend), a folder of images, or a glob pattern of images, in
real time (paced at the file's rate) or as fast as possible. Colour frames become grey (grey video that
OpenCV returns as 3-channel BGR: one channel). A recording made by the recorder — a video with a
timestamp CSV beside it (``frame, trigger, t_exposure_ns, t_captured_ns``) — is replayed with its own
timestamps: the original frame indices, trigger indices, and the original spacing of exposures.
"""

from __future__ import annotations

import csv
import glob
import time
from pathlib import Path

import numpy as np

from capture.source import CapturedFrame, EndOfStream, FrameSource, SourceError

IMAGE_SUFFIXES = {".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm"}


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


def timestamps_path(video: Path) -> Path | None:
    """The recorder's timestamp CSV beside a video (``clip.timestamps.csv`` or ``clip.csv``), if any."""
    for candidate in (video.with_suffix(".timestamps.csv"), video.with_suffix(".csv")):
        if candidate.exists():
            return candidate
    return None


def read_timestamps(path: Path) -> list[tuple[int, int, int, int]]:
    """Rows ``(frame, trigger, t_exposure_ns, t_captured_ns)`` of a recording's timestamp CSV."""
    rows = []
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or [h.strip() for h in header[:4]] != ["frame", "trigger", "t_exposure_ns", "t_captured_ns"]:
            raise SourceError(f"{path}: line 1: expected the header frame,trigger,t_exposure_ns,t_captured_ns")
        for lineno, row in enumerate(reader, start=2):
            if not row:
                continue
            try:
                rows.append(tuple(int(v) for v in row[:4]))
            except ValueError:
                raise SourceError(f"{path}: line {lineno}: expected four integers") from None
            if len(rows[-1]) != 4:
                raise SourceError(f"{path}: line {lineno}: expected four integers")
    return rows


class _Segment:
    """One file of the input: a video, a raw recording segment, or a list of images."""

    def __init__(self, kind: str, path: str, images=None):
        self.kind, self.path, self.images = kind, path, images or []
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
            ts = timestamps_path(Path(self.path))
            self.timestamps = read_timestamps(ts) if ts is not None else None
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
            ok, image = self._cap.read()
            return to_grey(image) if ok and image is not None else None
        if self.kind == "raw":
            return np.array(self._raw.pixels[i]) if i < len(self._raw) else None
        if i >= len(self.images):
            return None
        image = cv2.imread(self.images[i], cv2.IMREAD_UNCHANGED)
        return False if image is None else to_grey(image)

    def close(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._raw = None


def find_segments(path: str) -> list[_Segment]:
    """What a path names: a video, a raw segment, a recording folder (``video_0000.mkv``, ``video_0001.mkv``
    ... each with its timestamp CSV), a folder of images, or a glob pattern of images."""
    p = Path(path)
    if p.is_dir():
        recorded = sorted(f for f in p.iterdir() if f.suffix.lower() in (".mkv", ".avi", ".raw") and f.with_suffix(".csv").exists())
        if recorded:
            return [_Segment("raw" if f.suffix.lower() == ".raw" else "video", str(f)) for f in recorded]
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
    return [_Segment("raw" if p.suffix.lower() == ".raw" else "video", str(p))]


class FileSource(FrameSource):
    """Frames from a file (``[capture] source = "file"``, ``[capture] file = PATH``).

    Parameters
    ----------
    path : str
        Video file, raw segment, recording folder, folder of images, or glob pattern.
    realtime : bool
        Pace at the file's rate (its own timestamps for a recording); False: as fast as possible.
    loop : bool
        Start again at the end (frame indices keep counting up; a recording's own indices are offset).
    fps : float
        Rate for image sequences and files that do not say (default 30).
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

    def open(self) -> None:
        from capture.recorder import RecorderError

        self._segments = find_segments(self.path)
        try:
            self._open_segment(0)
        except RecorderError as exc:
            raise SourceError(str(exc)) from None
        first = self._segment.read()
        if first is None or first is False:
            raise SourceError(f"{self._segment.path}: no frame could be decoded")
        self._segment.close()
        self._open_segment(0)
        self.fps = self._fps_hint or self._segment.fps or 30.0
        self.shape = first.shape[:2]
        self.dtype = first.dtype
        self._served = 0
        self._position = 0  # frames read from the input so far, over all segments and loops
        self._loops = 0
        self._index_offset = 0
        self._last_index = -1
        self._t0 = time.monotonic_ns()
        self._file_t0 = None
        self._last_due = None

    def _open_segment(self, k: int) -> None:
        self._k = k
        self._segment = self._segments[k]
        self._segment.open()

    def _next_pixels(self):
        """(pixels, timestamp row or None) of the next readable frame, or None at the end of the input."""
        from capture.recorder import RecorderError

        while True:
            seg = self._segment
            row_index = seg._pos
            pixels = seg.read()
            if pixels is False:  # an unreadable image in a sequence: skipped, remembered in failed_frames
                self.failed_frames.append(self._position)
                self._position += 1
                continue
            if pixels is not None:
                self._position += 1
                row = seg.timestamps[row_index] if seg.timestamps is not None and row_index < len(seg.timestamps) else None
                return pixels, row
            seg.close()
            if self._k + 1 < len(self._segments):
                try:
                    self._open_segment(self._k + 1)
                except RecorderError as exc:
                    raise SourceError(str(exc)) from None
                continue
            if self.loop and self._served > 0:
                self._loops += 1
                self._index_offset = self._last_index + 1
                self._file_t0 = None
                self._open_segment(0)
                continue
            return None

    def read(self) -> CapturedFrame:
        got = self._next_pixels()
        if got is None:
            raise EndOfStream(f"{self.path}: end of input after {self._position} frames")
        pixels, row = got
        index, trigger = self._served, -1
        due = self._t0 + int(round(self._served * 1e9 / self.fps))
        if row is not None:  # a recording: its own indices, triggers and spacing of exposures
            frame, trigger, t_exp, _ = row
            if self._file_t0 is None:
                self._file_t0 = t_exp
                self._loop_t0 = self._last_due + int(1e9 / self.fps) if self._last_due is not None else self._t0
            index = self._index_offset + frame
            due = self._loop_t0 + (t_exp - self._file_t0)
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
