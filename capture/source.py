"""The camera source interface: every backend (sim, file, v4l2) has the same small face.

A source is opened, read frame by frame, and closed. ``read()`` returns a :class:`CapturedFrame` with
grey pixels (uint8 or uint16, shape (h, w)) and its timestamps in integer nanoseconds of
CLOCK_MONOTONIC (``time.monotonic_ns()``), or None when no frame came within :data:`READ_WAIT_S`: no
read blocks longer than that, so the capture node sees SIGTERM and stops within its 1.5 s (a camera
that delivers nothing for ``stall_timeout_s`` in all is a :class:`SourceError`). Backends live one per file and are chosen by the config
string ``[capture] source`` from :data:`SOURCES`, imported only when chosen.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from rig.errors import VfishError

#: backend name -> "module:Class"
SOURCES = {
    "sim": "capture.sim_source:SimSource",
    "file": "capture.file_source:FileSource",
    "v4l2": "capture.v4l2:V4l2Source",
}


#: the longest one ``read()`` may block (s); a source with no frame by then returns None
READ_WAIT_S = 0.1


class SourceError(VfishError):
    """A camera source cannot open or stopped delivering; the message says which and why."""


class EndOfStream(SourceError):
    """A finite source (a file) has no more frames."""


@dataclass
class CapturedFrame:
    """One camera frame.

    Attributes
    ----------
    pixels : ndarray, shape (h, w), uint8 or uint16
        Grey image; image coordinates (x right, y down, (0, 0) the centre of the top-left pixel).
    index : int
        Camera frame index, from 0, counting every frame the camera produced (gaps are drops).
    t_exposure_ns : int
        Exposure instant: the trigger pulse where there is one, the sim's scheduled exposure, or the
        driver timestamp / arrival time otherwise.
    t_captured_ns : int
        When the frame was in our hands.
    trigger : int
        Trigger-box pulse index, -1 without a trigger box.
    epoch : int
        The capture start the frame belongs to (set by the capture node: a restarted node counts its
        frames from 0 again, so (epoch, index) names a frame); 0 from a source on its own.
    """

    pixels: np.ndarray
    index: int
    t_exposure_ns: int
    t_captured_ns: int
    trigger: int = -1
    epoch: int = 0


class FrameSource:
    """Base class of camera backends: ``open()``, ``read()``, ``close()``; a context manager.

    Attributes set by ``open()``: ``shape`` (h, w), ``dtype``, ``fps`` (nominal rate, 0 if unknown),
    ``name`` (for the ``source`` field of frame messages).
    """

    name = "source"
    shape: tuple = (0, 0)
    dtype = np.uint8
    fps: float = 0.0
    #: whether ``read(out=...)`` draws the frame into ``out`` (a ring slot of ``shape`` and ``dtype``)
    #: and returns it as the frame's pixels, so that capture copies nothing; False: ``read()`` only
    fills = False

    @classmethod
    def check_config(cls, config) -> None:
        """Raise ConfigError where the rig ``config`` cannot work with this backend, before anything is
        started (``vfish config check``, ``vfish sim``/``run``); what only opening the device can tell
        (a camera that is not plugged in yet) is left to ``open()``. Default: nothing to check."""

    def open(self) -> None:
        raise NotImplementedError

    def read(self) -> CapturedFrame | None:
        """The next frame, once it is due; None when it is not due within :data:`READ_WAIT_S` (call
        again). Raises SourceError (EndOfStream at the end). A source that :attr:`fills` takes ``out``."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()


def source_class(name: str):
    """The backend class registered under ``name``."""
    if name not in SOURCES:
        raise SourceError(f"unknown camera source {name!r} (known: {', '.join(SOURCES)})")
    module, _, cls = SOURCES[name].partition(":")
    return getattr(importlib.import_module(module), cls)
