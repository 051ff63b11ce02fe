"""The one video reader: every tool that reads frames from disk reads them here.

:class:`VideoReader` takes what a lab user points at and yields grey frames (:class:`VideoFrame`) in
order, failures included:

- a video file (PyAV, FFmpeg's binding; OpenCV where PyAV cannot open it);
- a multi-page TIFF (one frame a page), an image, a folder of images, a glob pattern (``frames/*.png``)
  or a printf pattern (``img_%04d.png``), through OpenCV;
- a recording (:mod:`rig.recording`): its folder, one segment, or a video with the recorder's timestamp
  CSV beside it (``clip.timestamps.csv`` or ``clip.csv``), in ``full`` or ``roi`` mode, across its
  rotated segments. Every frame comes back whole (a ``roi`` frame is its segment's last keyframe with the
  frame's crop pasted in) with its row of the CSV: epoch, the camera's frame index, trigger and times.

Grey: colour frames become grey (grey stored as BGR: one channel; true colour: luminance); uint16
stays uint16. A frame that fails to decode comes back with ``pixels`` None and ``error`` saying why, and
reading goes on; a video that ends before the frame count its container announced yields the missing
frames as failures. A recording's CSV that lists frames its video lacks (a capture killed before the
muxer wrote them) ends that segment at its last whole frame, with one warning.

FFmpeg's own messages stay quiet unless ``OPENCV_FFMPEG_LOGLEVEL`` (the variable vfish sets for OpenCV's
FFmpeg) is 24 (warnings) or more. Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0)
the centre of the top-left pixel. The backends: :mod:`rig.video_av` (PyAV), :mod:`rig.video_cv` (OpenCV);
raw segments here.
"""

from __future__ import annotations

import glob
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig import recording
from rig.errors import VfishError
from rig.recording import RecordingError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm", ".webp")
TIFF_SUFFIXES = (".tif", ".tiff")


class VideoError(VfishError):
    """A video, image sequence or recording cannot be opened; the message names the file and why."""


@dataclass
class VideoFrame:
    """One frame of a source.

    Attributes
    ----------
    index : int
        Position in the input, from 0, failures counted.
    pixels : ndarray (h, w) uint8 or uint16, or None
        Grey pixels; None when the frame failed to decode (``error`` says why).
    error : str
    stamp : tuple or None
        Recordings: ``(epoch, frame, trigger, t_exposure_ns, t_captured_ns)`` from the timestamp CSV.
    roi : tuple or None
        ``roi`` recordings: ``(x, y, w, h)`` of the crop stored for this frame; None for a frame stored
        whole (and for every frame that is not from a recording).
    source : str
        The file the frame came from.
    """

    index: int
    pixels: np.ndarray | None
    error: str = ""
    stamp: tuple | None = None
    roi: tuple | None = None
    source: str = ""


def to_grey(image) -> np.ndarray:
    """A decoded image as one grey channel, C-contiguous (uint8 or uint16 kept).

    (h, w) as is; (h, w, 1) its channel; BGR(A) with equal channels one of them, else luminance
    (``cv2.COLOR_BGR2GRAY``).
    """
    a = np.asarray(image)
    if a.ndim == 2:
        return np.ascontiguousarray(a)
    if a.ndim == 3 and a.shape[2] == 1:
        return np.ascontiguousarray(a[:, :, 0])
    if a.ndim == 3 and a.shape[2] in (3, 4):
        b, g, r = a[:, :, 0], a[:, :, 1], a[:, :, 2]
        if np.array_equal(b, g) and np.array_equal(g, r):
            return np.ascontiguousarray(b)
        import cv2

        return cv2.cvtColor(np.ascontiguousarray(a[:, :, :3]), cv2.COLOR_BGR2GRAY)
    raise VideoError(f"unsupported image shape {a.shape}")


def av_grey(frame) -> np.ndarray:
    """A PyAV video frame as grey pixels (:func:`rig.video_av.av_grey`)."""
    from rig.video_av import av_grey as grey

    return grey(frame)


def _printf_files(pattern: str) -> list[str]:
    """The files a printf pattern (``img_%04d.png``) names, in number order."""
    head, tail = os.path.split(pattern)
    m = re.search(r"%0?(\d*)d", tail)
    if m is None:
        return []
    regex = re.compile(re.escape(tail[: m.start()]) + r"(\d+)" + re.escape(tail[m.end():]) + r"\Z")
    try:
        names = os.listdir(head or ".")
    except OSError:
        return []
    found = [(int(mm.group(1)), n) for n in names if (mm := regex.match(n))]
    return [os.path.join(head, n) for _, n in sorted(found)]


def timestamps_path(video: Path) -> Path | None:
    """The recorder's timestamp CSV beside a video (``clip.timestamps.csv``, then ``clip.csv``), if any.

    A candidate with another header (a Poses CSV saved as ``clip.csv``, say) is ignored with a warning.
    """
    for candidate in (video.with_suffix(".timestamps.csv"), video.with_suffix(".csv")):
        if not candidate.exists():
            continue
        if recording.is_timestamps_csv(candidate):
            return candidate
        log.warning("%s: not a timestamp CSV (its header is not %s): ignored, %s plays as a plain video",
                    candidate, recording.CSV_HEADER.strip(), video.name)
    return None





# Each part (one file, or a list of images; :mod:`rig.video_av`, :mod:`rig.video_cv`, raw below) yields
# (pixels | None, error, stamp, roi, file) per frame.


class _Raw:
    def __init__(self, path: Path, rows):
        self.path = path
        self.rec = recording.read_raw(path)
        self.rows = rows
        self.count = len(self.rec)
        self.fps = self.rec.fps

    def _stamp(self, i):
        r = self.rec.records[i]
        epoch = int(self.rows[i, 0]) if self.rows is not None and i < len(self.rows) else 0
        return (epoch, int(r["frame"]), int(r["trigger"]), int(r["t_exposure_ns"]), int(r["t_captured_ns"]))

    def frames(self, threads):
        for i in range(self.count):
            yield np.array(self.rec.pixels[i]), "", self._stamp(i), None, str(self.path)

    def pick(self, picks, threads):
        for i in picks:
            yield np.array(self.rec.pixels[i])


def _segment_part(video: Path, csv: Path | None):
    from rig.video_av import AvVideo

    rows = recording.read_csv(csv) if csv is not None else None
    if video.suffix.lower() == ".raw":
        return _Raw(video, rows)
    return AvVideo(str(video), rows)


def _video_part(path: str):
    from rig.video_av import AvVideo
    from rig.video_cv import CvVideo

    try:
        return AvVideo(path)
    except VideoError:
        return CvVideo(path)


class VideoReader:
    """Grey frames of a video, TIFF, image sequence or recording, in order, failures included.

    Parameters
    ----------
    path : str or Path
        See the module docstring.
    threads : int
        Decoding threads per video (0: FFmpeg's choice, one per core); ``vfish track -j`` gives each job 1.

    Attributes
    ----------
    kind : str
        ``video``, ``tiff``, ``images`` or ``recording``.
    fps : float
        Nominal rate from the container (0 when unknown: images, TIFF).
    count : int
        Frames announced: the container's count, pages, images, a recording's CSV rows (0 when unknown).
    mode : str or None
        Recordings: ``full`` or ``roi``.
    files : list of str
        The files read, in order (a recording's segments).

    Raises
    ------
    VideoError, rig.recording.RecordingError
        Nothing to read there, or a file that is not what its name says (naming it).
    """

    def __init__(self, path, threads: int = 0):
        self.path = str(path)
        self.threads = int(threads)
        self._gens = []
        self.mode = None
        p = Path(self.path)
        if p.is_dir():
            segs = recording.segments(p)
            for f in sorted(p.glob("*.csv")):  # a Poses CSV saved beside a video is not its timestamps
                if f.with_suffix(".csv") == f and any(f.with_suffix(x).exists() for x in (".mkv", ".avi", ".raw")) \
                        and not recording.is_timestamps_csv(f):
                    log.warning("%s: not a timestamp CSV (its header is not %s): ignored, its video is not part of the "
                                "recording", f, recording.CSV_HEADER.strip())
            if segs:
                self.kind = "recording"
                self._parts = [_segment_part(s, s.with_suffix(".csv")) for s in segs]
                self.files = [str(s) for s in segs]
            else:
                files = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
                if not files:
                    raise VideoError(f"{self.path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)}) and no recording")
                self._images(files)
        elif "%" in p.name:
            files = _printf_files(self.path)
            if not files:
                raise VideoError(f"{self.path}: no file matches the pattern")
            self._images(files)
        elif any(ch in self.path for ch in "*?["):
            files = sorted(glob.glob(self.path))
            if not files:
                raise VideoError(f"{self.path}: no file matches the pattern")
            self._images(files)
        elif not p.exists():
            raise VideoError(f"{self.path}: no such file")
        elif p.suffix.lower() in TIFF_SUFFIXES:
            self.kind, self._parts, self.files = "tiff", [self._tiff()], [self.path]
        elif p.suffix.lower() in IMAGE_SUFFIXES:
            self._images([self.path])
        elif p.suffix.lower() == ".raw":
            csv = p.with_suffix(".csv")
            self.kind, self.files = "recording", [self.path]
            self._parts = [_segment_part(p, csv if recording.is_timestamps_csv(csv) else None)]
        else:
            csv = timestamps_path(p)
            self.files = [self.path]
            if csv is not None:
                self.kind, self._parts = "recording", [_segment_part(p, csv)]
            else:
                self.kind, self._parts = "video", [_video_part(self.path)]
        if self.kind == "recording":
            self.mode = "roi" if any(getattr(part, "n_streams", 1) > 1 for part in self._parts) else "full"
        self.fps = next((part.fps for part in self._parts if part.fps), 0.0)
        self.count = sum(part.count for part in self._parts)

    def _images(self, files):
        from rig.video_cv import Images

        self.kind, self._parts, self.files = "images", [Images(files)], list(files)

    def _tiff(self):
        from rig.video_cv import Tiff

        return Tiff(self.path)

    @property
    def recorded(self) -> bool:
        """Whether frames carry a timestamp row (a recording)."""
        return self.kind == "recording"

    def __iter__(self):
        gen = self._frames()
        self._gens = [g for g in self._gens if g.gi_frame is not None] + [gen]  # the open ones, to close
        return gen

    def _frames(self):
        index = 0
        for part in self._parts:
            for px, why, stamp, roi, name in part.frames(self.threads):
                yield VideoFrame(index, px, why, stamp, roi, name)
                index += 1

    def sample(self, n: int) -> list[np.ndarray]:
        """Up to ``n`` grey frames spread evenly over the source (for learning a background).

        Videos are sampled by seeking (where seeking fails, fewer frames come back); a ``roi``
        recording's frames come back whole, as when read in order.
        """
        n = int(n)
        if n <= 0:
            return []
        out = []
        if self.kind == "recording":
            every = [(j, i) for j, part in enumerate(self._parts) for i in range(part.count)]
            if not every:
                return []
            chosen = [every[i] for i in np.unique(np.linspace(0, len(every) - 1, min(n, len(every))).astype(int))]
            for j, part in enumerate(self._parts):
                picks = [i for jj, i in chosen if jj == j]
                if picks:
                    out += list(part.pick(picks, self.threads))
            return out
        part = self._parts[0]
        if part.count <= 0:
            return []
        picks = np.unique(np.linspace(0, part.count - 1, min(n, part.count)).astype(int))
        return list(part.pick(list(picks), self.threads))

    def close(self) -> None:
        for gen in self._gens:
            gen.close()
        self._gens = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_frames(path, threads: int = 0) -> list[np.ndarray]:
    """Every decodable frame of ``path`` as grey arrays (small clips and tests)."""
    with VideoReader(path, threads) as r:
        return [f.pixels for f in r if f.pixels is not None]


__all__ = ["IMAGE_SUFFIXES", "RecordingError", "VideoError", "VideoFrame", "VideoReader", "av_grey", "read_frames",
           "timestamps_path", "to_grey"]
