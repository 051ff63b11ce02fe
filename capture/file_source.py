"""A video, image sequence or recording as a frame source (``[capture] source = "file"``).

What it reads, and how, is :mod:`rig.video`: any video PyAV or OpenCV opens, a multi-page TIFF, a folder
or pattern of images, or a recording (its folder, one segment, or a video with the recorder's timestamp
CSV beside it) in either ``[record] mode``, as whole grey frames. This module plays them as a camera:
in real time (paced at the file's rate, or at a recording's own exposure times) or as fast as possible,
and looped if asked.

Frame indices: a recording's own (its camera frame indices and triggers, its drops kept as gaps); past the
end of a CSV shorter than its video, one more than the last index served, with trigger -1 and the nominal
spacing (one warning naming the CSV). Otherwise the frame's position in the input, counting frames that
cannot be decoded: such a frame (an unreadable image, a damaged packet) is skipped with a warning, leaves
a gap in the indices (a drop, downstream) and is listed in ``failed_frames``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from capture.source import (
    READ_WAIT_S,
    CapturedFrame,
    EndOfStream,
    FrameSource,
    SourceError,
)
from rig.config import ConfigError
from rig.errors import VfishError
from rig.recording import read_csv
from rig.video import VideoReader, to_grey

log = logging.getLogger(__name__)

#: unreadable frames in a row after which the input counts as damaged: a header can claim any frame count,
#: and its "missing" tail would otherwise run for ever
UNREADABLE_IN_A_ROW = 1000

__all__ = ["FileSource", "read_timestamps", "to_grey"]


def read_timestamps(path) -> list[tuple[int, int, int, int]]:
    """Rows ``(frame, trigger, t_exposure_ns, t_captured_ns)`` of a recording's timestamp CSV.

    Raises
    ------
    SourceError
        Not a timestamp CSV, or a line that is not integers (naming the file and line).
    """
    try:
        rows = read_csv(path)
    except VfishError as exc:
        raise SourceError(str(exc)) from None
    return [tuple(int(v) for v in r[1:5]) for r in rows]


def open_reader(path: str) -> VideoReader:
    """The :class:`rig.video.VideoReader` of ``path``; its errors as one-line SourceErrors."""
    try:
        return VideoReader(path)
    except VfishError as exc:
        raise SourceError(str(exc)) from None


class FileSource(FrameSource):
    """Frames from a file (``[capture] file = PATH``).

    Parameters
    ----------
    path : str
        Video file, recording folder or segment, folder of images, glob or printf pattern, TIFF.
    realtime : bool
        Pace at the file's rate (a recording's own exposure times); False: as fast as possible.
    loop : bool
        Start again at the end. Frame indices keep counting up without a gap: a recording's indices go
        on from the last one served (its own gaps, the camera's drops, are kept within each pass).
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
        self._reader = None
        self._frames = None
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
            open_reader(config.capture.file)
        except SourceError as exc:
            raise ConfigError(f"[capture] file: {exc}") from None

    def open(self) -> None:
        self._reader = open_reader(self.path)
        self.fps = self._fps_hint or self._reader.fps or 30.0
        self._frames = iter(self._reader)
        self._pending = self._first_frame()
        self.shape = self._pending.pixels.shape[:2]
        self.dtype = self._pending.pixels.dtype
        self._served = 0
        self._position = 0  # frames of the input so far, over all loops
        self._pass_start = 0  # position of the current pass's first frame
        self._index_offset = 0
        self._last_index = -1
        self._rebase = False  # after a loop: the next recorded index continues from the last one served
        self._ended = False
        self._due_frame = None  # a frame read but not due yet (realtime): served by a later read
        self._warned: set[str] = set()  # files already named in a warning (once each, not every loop)
        self._unreadable = 0  # unreadable frames in a row
        self._t0 = time.monotonic_ns()
        self._file_t0 = None
        self._last_due = None

    def _first_frame(self):
        """The first frame of the input that decodes (it sets ``shape`` and ``dtype``); the frames that do
        not, before it, stay queued to be skipped with their warnings.

        Raises
        ------
        SourceError
            No frame can be decoded: naming the video, or the folder and one of its unreadable images.
        """
        self._queued = []
        while True:
            f = self._pull()
            if f is None:
                if self._queued and self._reader.kind == "images":
                    raise SourceError(f"{self.path}: none of its {len(self._queued)} images can be read (e.g. {self._queued[0].source})")
                raise SourceError(f"{self.path}: no frame could be decoded")
            self._queued.append(f)
            if f.pixels is not None:
                return f

    def _warn_once(self, key: str, message: str, *args) -> None:
        """Log ``message`` as a warning the first time ``key`` (a file name) comes up."""
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message, *args)

    def _pull(self):
        """The reader's next frame (decodable or not), None at the end of this pass."""
        try:
            return next(self._frames)
        except StopIteration:
            return None
        except VfishError as exc:
            raise SourceError(str(exc)) from None

    def _next_frame(self):
        """The next decodable frame of the input (:class:`rig.video.VideoFrame`), or None at its end."""
        while True:
            f = self._queued.pop(0) if self._queued else self._pull()
            if f is None:
                if self.loop and self._served > 0:
                    self._rebase = True
                    self._file_t0 = None
                    self._pass_start = self._position
                    self._frames = iter(self._reader)
                    continue
                return None
            self._position += 1
            if f.pixels is None:  # skipped: its index left as a gap and in failed_frames
                name = f.source if self._reader.kind == "images" else f"{f.source} frame {f.index}"
                self._unreadable += 1
                if self._unreadable > UNREADABLE_IN_A_ROW:
                    raise SourceError(f"{self.path}: {self._unreadable} frames in a row cannot be read, from frame "
                                      f"{self._position - self._unreadable}: the file is damaged")
                self._warn_once(f"{name}", "%s: unreadable %s: frame %d skipped (a gap in the frame indices)", name,
                                "image" if self._reader.kind == "images" else "frame", self._position - 1)
                self.failed_frames.append(self._position - 1)
                continue
            self._unreadable = 0
            return f

    def read(self) -> CapturedFrame | None:
        """The next frame; when ``realtime``, once it is due (None when that is more than
        :data:`~capture.source.READ_WAIT_S` away: call again).

        Raises
        ------
        EndOfStream
            At the end of the input (without ``loop``), and at every read after it.
        SourceError
            A file of the input cannot be read.
        """
        if self._due_frame is not None:
            return self._serve(*self._due_frame)
        if self._ended:
            raise EndOfStream(f"{self.path}: end of input after {self._position} frames")
        f = self._next_frame()
        if f is None:
            self._ended = True
            raise EndOfStream(f"{self.path}: end of input after {self._position} frames")
        period_ns = int(1e9 / self.fps)
        if f.stamp is not None:  # a recording: its own indices, triggers and spacing of exposures
            _, frame, trigger, t_exp, _ = f.stamp
            if self._file_t0 is None:
                self._file_t0 = t_exp
                self._loop_t0 = self._last_due + period_ns if self._last_due is not None else self._t0
            if self._rebase:  # a new pass: go on from the last index, not from the recording's first
                self._index_offset = self._last_index + 1 - frame
                self._rebase = False
            index = self._index_offset + frame
            due = self._loop_t0 + (t_exp - self._file_t0)
        elif self._reader.recorded:  # a recording whose CSV ends before its video
            csv = Path(f.source).with_suffix(".csv")
            self._warn_once(str(csv), "%s: timestamps end before %s does: its frame %d (served as frame %d) and later "
                            "ones get trigger -1 and the nominal %g fps spacing", csv, Path(f.source).name,
                            self._position - 1 - self._pass_start, self._last_index + 1, self.fps)
            index, trigger = self._last_index + 1, -1
            due = self._last_due + period_ns if self._last_due is not None else self._t0
        else:  # its position in the input: frames that failed leave gaps
            index, trigger = self._position - 1, -1
            due = self._t0 + round(index * 1e9 / self.fps)
        self._last_index = index
        self._last_due = due
        return self._serve(f, index, trigger, due)

    def _serve(self, f, index: int, trigger: int, due: int) -> CapturedFrame | None:
        """The frame once it is due (realtime), waiting at most READ_WAIT_S; else None, and it waits."""
        self._due_frame = None
        if self.realtime:
            wait = due - time.monotonic_ns()
            if wait > READ_WAIT_S * 1e9:
                self._due_frame = (f, index, trigger, due)
                time.sleep(READ_WAIT_S)
                return None
            if wait > 0:
                time.sleep(wait / 1e9)
        self._served += 1
        t_exposure = due if self.realtime else time.monotonic_ns()
        return CapturedFrame(pixels=np.ascontiguousarray(f.pixels), index=index, t_exposure_ns=t_exposure,
                             t_captured_ns=time.monotonic_ns(), trigger=trigger)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
