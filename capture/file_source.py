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


class FileSource(FrameSource):
    """Frames from a file (``[capture] source = "file"``, ``[capture] file = PATH``).

    Parameters
    ----------
    path : str
        Video file, folder of images, or glob pattern.
    realtime : bool
        Pace at the file's rate (its timestamps for a recording); False: as fast as possible.
    loop : bool
        Start again at the end (frame indices keep counting up).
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
        self._cap = None
        self._images: list[str] = []
        self._timestamps = None
        self.failed_frames: list[int] = []

    @classmethod
    def from_config(cls, config):
        return cls(config.file, realtime=config.realtime, loop=config.loop, fps=0.0)

    def open(self) -> None:
        import cv2

        p = Path(self.path)
        if p.is_dir():
            self._images = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not self._images:
                raise SourceError(f"{p}: folder has no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
        elif any(ch in self.path for ch in "*?["):
            self._images = sorted(glob.glob(self.path))
            if not self._images:
                raise SourceError(f"{self.path}: pattern matches no files")
        elif not p.exists():
            raise SourceError(f"{p}: no such file")
        if self._images:
            self.fps = self._fps_hint or 30.0
            first = cv2.imread(self._images[0], cv2.IMREAD_UNCHANGED)
            if first is None:
                raise SourceError(f"{self._images[0]}: not a readable image")
            first = to_grey(first)
        else:
            self._cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
            if not self._cap.isOpened():
                raise SourceError(f"{p}: not a readable video")
            self.fps = self._fps_hint or float(self._cap.get(cv2.CAP_PROP_FPS) or 0) or 30.0
            ok, image = self._cap.read()
            if not ok or image is None:
                raise SourceError(f"{p}: no frame could be decoded")
            first = to_grey(image)
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ts = timestamps_path(p)
            if ts is not None:
                self._timestamps = read_timestamps(ts)
        self.shape = first.shape[:2]
        self.dtype = first.dtype
        self._position = 0
        self._served = 0
        self._t0 = time.monotonic_ns()
        self._file_t0 = None

    def _decode(self, position: int):
        import cv2

        if self._images:
            if position >= len(self._images):
                return None
            image = cv2.imread(self._images[position], cv2.IMREAD_UNCHANGED)
            if image is None:
                self.failed_frames.append(position)
                return False
            return to_grey(image)
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        return to_grey(image)

    def _rewind(self):
        import cv2

        self._position = 0
        if self._cap is not None:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def read(self) -> CapturedFrame:
        while True:
            pixels = self._decode(self._position)
            if pixels is False:  # an unreadable image in a sequence: skip it, remembered in failed_frames
                self._position += 1
                continue
            if pixels is None:
                if self.loop and self._served > 0:
                    self._rewind()
                    continue
                raise EndOfStream(f"{self.path}: end of file after {self._position} frames")
            break
        position = self._position
        self._position += 1
        index, trigger, due = self._served, -1, self._t0 + int(round(self._served * 1e9 / self.fps))
        if self._timestamps is not None and position < len(self._timestamps):
            frame, trigger, t_exp, _ = self._timestamps[position]
            if self._file_t0 is None:
                self._file_t0 = t_exp
            index = frame
            due = self._t0 + (t_exp - self._file_t0)
        if self.realtime:
            wait = due - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait / 1e9)
        self._served += 1
        t_exposure = due if self.realtime else time.monotonic_ns()
        return CapturedFrame(pixels=np.ascontiguousarray(pixels), index=index, t_exposure_ns=t_exposure,
                             t_captured_ns=time.monotonic_ns(), trigger=trigger)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
