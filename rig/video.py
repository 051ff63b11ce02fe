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
the centre of the top-left pixel.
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
    """A PyAV video frame as grey pixels: grey formats as stored (10-16 bit as uint16), RGB formats
    through :func:`to_grey`, YUV and others their luma, converted to full-range grey by FFmpeg."""
    name = frame.format.name
    if name.startswith("gray") and not name.startswith("gray9") and "f32" not in name:
        return np.ascontiguousarray(frame.to_ndarray())
    if any(k in name for k in ("rgb", "bgr", "gbr", "argb", "abgr")):
        return to_grey(frame.to_ndarray(format="bgr24"))
    return np.ascontiguousarray(frame.reformat(format="gray").to_ndarray())


def _ffmpeg_quiet() -> None:
    import av.logging

    try:
        level = int(os.environ.get("OPENCV_FFMPEG_LOGLEVEL", "8"))
    except ValueError:
        level = 8
    av.logging.set_level(av.logging.WARNING if level >= 24 else None)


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


# ---------------------------------------------------------------------------------------------- parts
# Each part is one file (or list of images) and yields (pixels | None, error, stamp, roi, file).


class _Images:
    def __init__(self, files: list[str]):
        self.files = files
        self.count = len(files)
        self.fps = 0.0

    def frames(self, threads):
        import cv2

        for f in self.files:
            try:
                img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
                why = "cannot decode"
            except cv2.error as exc:
                img, why = None, str(exc).strip().splitlines()[-1]
            if img is None:
                yield None, f"{os.path.basename(f)}: {why}", None, None, f
            else:
                yield to_grey(img), "", None, None, f

    def pick(self, picks, threads):
        import cv2

        for i in picks:
            img = cv2.imread(self.files[i], cv2.IMREAD_UNCHANGED)
            if img is not None:
                yield to_grey(img)


class _Tiff:
    def __init__(self, path: str):
        import cv2

        self.path = path
        try:
            self.count = int(cv2.imcount(path, cv2.IMREAD_UNCHANGED))
        except cv2.error:
            self.count = 0
        if self.count <= 0:
            raise VideoError(f"{path}: not a readable TIFF")
        self.fps = 0.0

    def _page(self, i):
        import cv2

        try:
            ok, pages = cv2.imreadmulti(self.path, start=int(i), count=1, flags=cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            return None, str(exc).strip().splitlines()[-1]
        if not ok or not pages:
            return None, f"{os.path.basename(self.path)}: page {i}: cannot decode"
        return to_grey(pages[0]), ""

    def frames(self, threads):
        for i in range(self.count):
            px, why = self._page(i)
            yield px, why, None, None, self.path

    def pick(self, picks, threads):
        for i in picks:
            px, _ = self._page(i)
            if px is not None:
                yield px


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


class _AvVideo:
    """A video through PyAV; with ``rows``, a recording segment (packet k is the frame of row k)."""

    def __init__(self, path: str, rows=None):
        import av

        _ffmpeg_quiet()
        self.path, self.rows = path, rows
        try:
            with av.open(path) as c:
                streams = list(c.streams.video)
                if not streams:
                    raise VideoError(f"{path}: holds no video stream")
                s = streams[0]
                rate = s.average_rate or s.guessed_rate or 0
                self.fps = float(rate) if rate and 0 < float(rate) < 1e6 else 0.0
                self.n_streams = len(streams)
                count = int(s.frames or 0)
                if not count and self.fps:
                    if s.duration is not None and s.time_base:
                        count = int(round(float(s.duration * s.time_base) * self.fps))
                    elif c.duration:
                        count = int(round(c.duration / 1e6 * self.fps))
        except av.FFmpegError as exc:
            raise VideoError(f"{path}: not a readable video ({exc.strerror or type(exc).__name__})") from None
        self.count = len(rows) if rows is not None else count

    def _open(self, threads):
        import av

        c = av.open(self.path)
        streams = list(c.streams.video)
        for s in streams:
            s.thread_type = "SLICE" if self.rows is not None else "AUTO"
            s.codec_context.thread_count = int(threads)
        return c, streams

    def frames(self, threads):
        if self.rows is not None:
            yield from self._recorded(threads)
            return
        import av

        c, streams = self._open(threads)
        n = 0
        try:
            packets = c.demux(streams[0])
            while True:
                try:
                    packet = next(packets)
                except StopIteration:
                    break
                except av.FFmpegError:
                    break  # the container is broken from here on: what follows is missing
                try:
                    decoded = packet.decode()
                except av.FFmpegError as exc:
                    if packet.size:
                        n += 1
                        yield None, f"cannot decode ({type(exc).__name__})", None, None, self.path
                    continue
                for frame in decoded:
                    n += 1
                    yield av_grey(frame), "", None, None, self.path
        finally:
            c.close()
        for _ in range(n, self.count):
            yield None, "missing (file ends early)", None, None, self.path

    def _recorded(self, threads):
        import av

        rows = self.rows
        c, streams = self._open(threads)
        key = None
        k = 0
        stopped_early = True  # the consumer stopped reading: no warning about the end
        try:
            packets = c.demux(*streams)
            while True:
                try:
                    packet = next(packets)
                except (StopIteration, av.FFmpegError):
                    break
                if not packet.size:
                    continue
                if k >= len(rows):  # a video longer than its CSV: whole frames go on without a row
                    if packet.stream.index != streams[0].index:
                        break
                    try:
                        decoded = packet.decode()
                    except av.FFmpegError:
                        decoded = []
                    k += 1
                    for frame in decoded:
                        yield av_grey(frame), "", None, None, self.path
                    continue
                row = rows[k]
                stamp = tuple(int(v) for v in row[:5])
                crop = packet.stream.index != streams[0].index
                if crop != (row[5] >= 0):
                    raise VideoError(f"{self.path}: frame {k} is stored {'cropped' if crop else 'whole'} but its CSV row "
                                     f"(camera frame {stamp[1]}) says {'whole' if crop else 'cropped'}")
                k += 1
                try:
                    decoded = packet.decode()
                except av.FFmpegError as exc:
                    yield None, f"cannot decode ({type(exc).__name__})", stamp, None, self.path
                    continue
                if not decoded:
                    yield None, "no picture in its packet", stamp, None, self.path
                    continue
                px = av_grey(decoded[0])
                if not crop:
                    key = px
                    yield px, "", stamp, None, self.path
                    continue
                if key is None:
                    yield None, "a crop before any keyframe", stamp, None, self.path
                    continue
                x, y = int(row[5]), int(row[6])
                h, w = px.shape
                out = key.copy()
                out[y:y + h, x:x + w] = px
                yield out, "", stamp, (x, y, w, h), self.path
            stopped_early = False
        finally:
            c.close()
        if k < len(rows) and not stopped_early:
            log.warning("%s: its CSV lists %d frames more than the video holds (a capture that stopped before "
                        "they were written): the segment ends at camera frame %s", self.path, len(rows) - k,
                        int(rows[k - 1, 1]) if k else "none")

    def pick(self, picks, threads):
        """Whole frames at the picked positions (a ``roi`` frame: its keyframe with its crop pasted)."""
        import av

        picks = sorted(set(int(i) for i in picks))
        if not picks:
            return
        if self.rows is not None:
            c, streams = self._open(threads)
            want = set(picks)
            key_packet = key = None
            try:
                k = 0
                for packet in c.demux(*streams):
                    if not packet.size:
                        continue
                    whole = packet.stream.index == streams[0].index
                    if whole:
                        key_packet, key = packet, None
                    if k in want and key_packet is not None:
                        try:
                            if key is None:
                                key = av_grey(key_packet.decode()[0])
                            if whole:
                                yield key
                            else:
                                crop = av_grey(packet.decode()[0])
                                x, y = int(self.rows[k, 5]), int(self.rows[k, 6])
                                out = key.copy()
                                out[y:y + crop.shape[0], x:x + crop.shape[1]] = crop
                                yield out
                        except (av.FFmpegError, IndexError):
                            pass
                    k += 1
                    if k > picks[-1]:
                        break
            except av.FFmpegError:
                pass
            finally:
                c.close()
            return
        c, streams = self._open(threads)
        s = streams[0]
        try:
            base = s.start_time or 0
            for i in picks:
                target = base + int(round(i / self.fps / s.time_base)) if self.fps and s.time_base else None
                try:
                    if target is not None:
                        c.seek(target, stream=s, backward=True, any_frame=False)
                    got = None
                    for frame in c.decode(s):
                        if target is None or frame.pts is None or frame.pts >= target - 0.5 / self.fps / s.time_base:
                            got = frame
                            break
                except av.FFmpegError:
                    break
                if got is None:
                    break
                yield av_grey(got)
        finally:
            c.close()


class _CvVideo:
    """A video (or printf pattern) through OpenCV, for what PyAV cannot open."""

    def __init__(self, path: str):
        import cv2

        self.path = path
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise VideoError(f"{path}: neither PyAV nor OpenCV can open it as a video")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if np.isfinite(fps) and 0 < fps < 1e6 else 0.0
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.count = int(count) if np.isfinite(count) and count > 0 else 0
        cap.release()

    def frames(self, threads):
        import cv2

        cap = cv2.VideoCapture(self.path)
        n = failures = 0
        try:
            while True:
                ok, img = cap.read()
                if ok and img is not None:
                    failures = 0
                    n += 1
                    yield to_grey(img), "", None, None, self.path
                    continue
                if not self.count or n >= self.count:
                    return
                failures += 1
                n += 1
                yield None, "cannot decode", None, None, self.path
                if failures >= 25:
                    break
        finally:
            cap.release()
        for _ in range(n, self.count):
            yield None, "missing (file ends early)", None, None, self.path

    def pick(self, picks, threads):
        import cv2

        cap = cv2.VideoCapture(self.path)
        try:
            for i in picks:
                if not cap.set(cv2.CAP_PROP_POS_FRAMES, float(i)):
                    break
                ok, img = cap.read()
                if ok and img is not None:
                    yield to_grey(img)
        finally:
            cap.release()


def _segment_part(video: Path, csv: Path | None):
    rows = recording.read_csv(csv) if csv is not None else None
    if video.suffix.lower() == ".raw":
        return _Raw(video, rows)
    return _AvVideo(str(video), rows)


def _video_part(path: str):
    try:
        return _AvVideo(path)
    except VideoError:
        return _CvVideo(path)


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
            self.kind, self._parts, self.files = "tiff", [_Tiff(self.path)], [self.path]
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
        self.kind, self._parts, self.files = "images", [_Images(files)], list(files)

    @property
    def recorded(self) -> bool:
        """Whether frames carry a timestamp row (a recording)."""
        return self.kind == "recording"

    def __iter__(self):
        gen = self._frames()
        self._gens.append(gen)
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
