"""A V4L2 camera as a frame source (``[capture] source = "v4l2"``): ``cv2.VideoCapture(device, cv2.CAP_V4L2)``.

Everything a lab sets is in ``[capture]``: device (path or index), pixel format (GREY, Y16, YUYV, MJPG),
width, height, fps, exposure (µs), gain and the driver's buffer count (small, for latency). After setting
them the source reads back what the driver accepted and logs a warning for every difference; the frames'
real size is taken from the first frame. Every format becomes grey: GREY as uint8, Y16 as uint16, YUYV's
luma plane, MJPG decoded to grey.

A missing device, a busy one, or one that stops delivering is a :class:`~capture.source.SourceError` with
one line, never a hang: frames are read in a worker thread; ``read()`` waits at most
:data:`~capture.source.READ_WAIT_S` (None: no frame yet, the node calls again) and a camera that has
delivered nothing for ``stall_timeout_s`` is an error. The driver's buffer sequence number gives the frame index (gaps are driver drops)
and its CLOCK_MONOTONIC buffer timestamp the exposure stamp, where the driver provides them.

cv2 is reached only through a *backend* (:class:`Cv2Backend`): ``backend.open(device)`` returns an object
with ``isOpened()``, ``set(prop, value) -> bool``, ``get(prop) -> float``, ``read() -> (ok, image)`` and
``release()`` — what ``cv2.VideoCapture`` has — so tests use a fake. :func:`list_devices` (for
``vfish capture list``) asks the kernel directly with ioctls.

Over 400 lines because the device's settings, their read-back and the reader thread are one camera: each
part works on what the others negotiated with the driver.
"""

from __future__ import annotations

import fcntl
import logging
import os
import queue
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.source import READ_WAIT_S, CapturedFrame, FrameSource, SourceError

log = logging.getLogger(__name__)

#: config pixel format -> V4L2 fourcc
FOURCC = {"GREY": "GREY", "Y16": "Y16 ", "YUYV": "YUYV", "MJPG": "MJPG"}


def fourcc_code(fourcc: str) -> int:
    """The integer of a four-character code (``"GREY"`` -> 0x59455247)."""
    if len(fourcc) != 4:
        raise ValueError(f"fourcc: expected 4 characters, got {fourcc!r}")
    return sum(ord(c) << (8 * i) for i, c in enumerate(fourcc))


def fourcc_str(code) -> str:
    """The four characters of a fourcc integer (as ``cv2`` returns it, a float)."""
    c = int(code) & 0xFFFFFFFF
    return "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4))


def pixel_format_name(fourcc: str) -> str:
    """Config name of a V4L2 fourcc (``"Y16 "`` -> ``"Y16"``); unknown codes unchanged, stripped."""
    for name, code in FOURCC.items():
        if code == fourcc:
            return name
    return fourcc.strip()


def to_grey(image: np.ndarray, pixel_format: str) -> np.ndarray:
    """Grey pixels from what ``cv2`` returns with ``CAP_PROP_CONVERT_RGB`` off.

    Parameters
    ----------
    image : ndarray
        GREY: (h, w) or (h, w, 1) uint8; Y16: (h, w) uint16; YUYV: (h, w, 2) uint8 (Y, then U or V);
        MJPG: the compressed bytes, (1, n) or (n,) uint8; any format already converted: (h, w, 3) BGR.
    pixel_format : str
        The format the driver delivers (GREY, Y16, YUYV, MJPG).

    Returns
    -------
    ndarray, (h, w), uint8 or uint16
        Image coordinates: x right, y down, (0, 0) the centre of the top-left pixel.

    Raises
    ------
    SourceError
        An image this cannot make grey (naming its shape and format).
    """
    import cv2

    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 3:
        return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    if pixel_format == "MJPG" and (a.ndim == 1 or (a.ndim == 2 and a.shape[0] == 1)):
        grey = cv2.imdecode(a.reshape(-1), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise SourceError("v4l2: an MJPG frame did not decode")
        return grey
    if pixel_format == "YUYV" and a.ndim == 3 and a.shape[2] == 2:
        return np.ascontiguousarray(a[:, :, 0])
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2 and a.dtype in (np.uint8, np.uint16):
        if pixel_format == "Y16" and a.dtype == np.uint8 and a.shape[1] % 2 == 0:
            return np.ascontiguousarray(a).view("<u2")  # a backend that hands Y16 over as bytes
        return a
    raise SourceError(f"v4l2: cannot make a grey image from {a.shape} {a.dtype} in format {pixel_format}")


class Cv2Backend:
    """The real backend: ``cv2.VideoCapture(device, cv2.CAP_V4L2)``."""

    def open(self, device):
        import cv2

        if isinstance(device, str):
            if not os.path.exists(device):
                raise SourceError(f"v4l2 {device}: no such device (`vfish capture list` shows the cameras)")
            if not os.access(device, os.R_OK | os.W_OK):
                raise SourceError(f"v4l2 {device}: permission denied (is the user in the 'video' group?)")
        return cv2.VideoCapture(device, cv2.CAP_V4L2)


def parse_device(device: str):
    """A device path, or an index given as digits (``"0"`` -> 0)."""
    d = str(device).strip()
    if not d:
        raise ValueError("device: expected a path such as /dev/video0 or an index")
    return int(d) if d.isdigit() else d


@dataclass
class _Props:
    """cv2 property ids (looked up once; cv2 imported lazily)."""

    ids: dict = field(default_factory=dict)

    @classmethod
    def load(cls):
        import cv2

        names = ["FOURCC", "FRAME_WIDTH", "FRAME_HEIGHT", "FPS", "BUFFERSIZE", "AUTO_EXPOSURE", "EXPOSURE", "GAIN",
                 "CONVERT_RGB", "POS_FRAMES", "POS_MSEC"]
        return cls({n: getattr(cv2, "CAP_PROP_" + n) for n in names})

    def __getattr__(self, name):
        try:
            return self.ids[name]
        except KeyError:
            raise AttributeError(name) from None


#: V4L2_EXPOSURE_MANUAL, and the unit of V4L2_CID_EXPOSURE_ABSOLUTE (100 µs)
_EXPOSURE_MANUAL = 1
_EXPOSURE_UNIT_US = 100.0


class V4l2Source(FrameSource):
    """A V4L2 camera.

    Parameters
    ----------
    config : capture.config.CaptureConfig
        ``device``, ``pixel_format``, ``width``, ``height``, ``fps``, ``exposure_us`` (0: the driver's),
        ``gain`` (-1: the driver's), ``buffers``, ``stall_timeout_s``.
    backend : object, optional
        Has ``open(device)`` returning a ``cv2.VideoCapture``-like object (default :class:`Cv2Backend`).

    Attributes
    ----------
    accepted : dict
        What the driver accepted: pixel_format, width, height, fps, buffers, exposure_us, gain.
    warnings : list of str
        Every difference between what was asked and what the driver accepted.
    """

    name = "v4l2"

    def __init__(self, config, backend=None):
        self.config = config
        self.backend = backend or Cv2Backend()
        self.device = parse_device(config.device)
        if config.pixel_format not in FOURCC:
            raise ValueError(f"pixel_format: expected one of {', '.join(FOURCC)}, got {config.pixel_format!r}")
        self.fps = float(config.fps)
        self.shape = (int(config.height), int(config.width))
        self.dtype = np.uint16 if config.pixel_format == "Y16" else np.uint8
        self.accepted: dict = {}
        self.warnings: list[str] = []
        self.cap = None
        self.frames = 0
        self._worker = None
        self._requests: queue.Queue = queue.Queue()
        self._results: queue.Queue = queue.Queue()
        self._dead = ""
        self._asked_at = None  # when the frame the worker is reading now was asked for (monotonic s)
        self._seq0 = None
        self._last_seq = None
        self._use_seq = True
        self._last_index = -1
        self._first = None

    # -- FrameSource -------------------------------------------------------------------------

    def open(self) -> None:
        self.props = _Props.load()
        try:
            cap = self.backend.open(self.device)
        except SourceError:
            raise
        except Exception as exc:  # cv2 raising on a device it cannot handle
            raise SourceError(f"v4l2 {self.device}: cannot open ({exc})") from None
        if cap is None or not cap.isOpened():
            raise SourceError(f"v4l2 {self.device}: cannot open (busy, or not a capture device?)")
        self.cap = cap
        self._configure()
        self._worker = threading.Thread(target=self._work, name="v4l2-reader", daemon=True)
        self._worker.start()
        try:
            self._first = self._grab("opened but delivers no frames (busy: another program may hold it; or "
                                     "in trigger mode with no trigger)")
        except SourceError:
            self.close()
            raise
        px = self._first[0]
        got = (int(px.shape[0]), int(px.shape[1]))
        if got != self.shape:
            self._warn(f"frames are {got[1]}x{got[0]}, expected {self.shape[1]}x{self.shape[0]}")
            self.shape = got
        self.dtype = px.dtype

    def read(self) -> CapturedFrame | None:
        if self.cap is None:
            raise SourceError(f"v4l2 {self.device}: read() before open()")
        if self._first is not None:
            item, self._first = self._first, None
        else:
            item = self._grab("the camera stopped delivering frames (unplugged, or the trigger stopped?)", READ_WAIT_S)
            if item is None:
                return None
        pixels, t_arrival, seq, ts_ms = item
        return CapturedFrame(pixels, self._index(seq), self._stamp(ts_ms, t_arrival), t_arrival, -1)

    def close(self) -> None:
        cap, self.cap = self.cap, None
        if self._worker is not None and self._worker.is_alive() and not self._dead:
            self._requests.put(None)
            self._worker.join(0.3)  # within the node's 1.5 s stop: a read stuck in the driver is left to the exit
        if cap is not None and not (self._worker is not None and self._worker.is_alive()):
            cap.release()  # never while the worker is stuck inside read(): the process is ending anyway
        self._worker = None

    # -- settings ----------------------------------------------------------------------------

    def _configure(self) -> None:
        c, p = self.config, self.props
        asked = {"pixel_format": c.pixel_format, "width": int(c.width), "height": int(c.height),
                 "fps": float(c.fps), "buffers": int(c.buffers)}
        self._set(p.CONVERT_RGB, 0, "convert_rgb")
        self._set(p.FOURCC, fourcc_code(FOURCC[c.pixel_format]), "pixel_format", c.pixel_format)
        self._set(p.FRAME_WIDTH, c.width, "width")
        self._set(p.FRAME_HEIGHT, c.height, "height")
        self._set(p.FPS, c.fps, "fps")
        self._set(p.BUFFERSIZE, c.buffers, "buffers")
        if c.exposure_us > 0:
            self._set(p.AUTO_EXPOSURE, _EXPOSURE_MANUAL, "manual exposure")
            self._set(p.EXPOSURE, c.exposure_us / _EXPOSURE_UNIT_US, "exposure_us", c.exposure_us)
            asked["exposure_us"] = float(c.exposure_us)
        if c.gain >= 0:
            self._set(p.GAIN, c.gain, "gain")
            asked["gain"] = float(c.gain)
        got = {
            "pixel_format": pixel_format_name(fourcc_str(self.cap.get(p.FOURCC))),
            "width": int(self.cap.get(p.FRAME_WIDTH)),
            "height": int(self.cap.get(p.FRAME_HEIGHT)),
            "fps": float(self.cap.get(p.FPS)),
            "buffers": int(self.cap.get(p.BUFFERSIZE)),
            "exposure_us": float(self.cap.get(p.EXPOSURE)) * _EXPOSURE_UNIT_US,
            "gain": float(self.cap.get(p.GAIN)),
        }
        self.accepted = got
        for key, want in asked.items():
            have = got[key]
            if isinstance(want, float):
                differs = abs(have - want) > max(1e-6, 0.01 * abs(want))
            else:
                differs = have != want
            if differs:
                self._warn(f"asked {key} = {want:g}, driver gave {have:g}" if isinstance(want, float)
                           else f"asked {key} = {want}, driver gave {have}")
        if got["pixel_format"] in FOURCC:
            self.pixel_format = got["pixel_format"]
        else:
            self.pixel_format = c.pixel_format
        if got["width"] > 0 and got["height"] > 0:
            self.shape = (got["height"], got["width"])
        if got["fps"] > 0:
            self.fps = got["fps"]

    def _set(self, prop, value, key, shown=None) -> None:
        ok = self.cap.set(prop, float(value))
        if not ok:
            self._warn(f"driver refused {key} = {shown if shown is not None else value}")

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        log.warning("v4l2 %s: %s", self.device, text)

    # -- reading -----------------------------------------------------------------------------

    def _work(self) -> None:
        p = self.props
        while True:
            req = self._requests.get()
            if req is None:
                return
            try:
                ok, img = self.cap.read()
                t = time.monotonic_ns()
                if not ok or img is None:
                    self._results.put(("stopped", None))
                    continue
                seq = self.cap.get(p.POS_FRAMES)
                ts = self.cap.get(p.POS_MSEC)
                self._results.put(("ok", (to_grey(img, self.pixel_format), t, seq, ts)))
            except SourceError as exc:
                self._results.put(("error", str(exc)))
            except Exception as exc:  # cv2 raising in read(): reported as one line
                self._results.put(("error", f"v4l2 {self.device}: read failed ({exc})"))

    def _grab(self, stopped_reason: str, wait_s: float | None = None):
        """The worker's next frame; None when it has none within ``wait_s`` (the request stays out, and
        the next call waits on for it); SourceError once it has had none for ``stall_timeout_s``."""
        if self._dead:
            raise SourceError(self._dead)
        if self._asked_at is None:
            self._requests.put(True)
            self._asked_at = time.monotonic()
        timeout = float(self.config.stall_timeout_s)
        left = self._asked_at + timeout - time.monotonic()
        try:
            status, value = self._results.get(timeout=max(0.0, left if wait_s is None else min(wait_s, left)))
        except queue.Empty:
            if time.monotonic() - self._asked_at < timeout:
                return None
            self._dead = f"v4l2 {self.device}: no frame for {timeout:g} s (stalled: unplugged, or no trigger?)"
            raise SourceError(self._dead) from None
        self._asked_at = None
        if status == "stopped":
            self._dead = f"v4l2 {self.device}: {stopped_reason}"
            raise SourceError(self._dead)
        if status == "error":
            raise SourceError(value)
        self.frames += 1
        return value

    def _index(self, seq: float) -> int:
        """Frame index from the driver's buffer sequence (gaps = drops), else a count of frames read."""
        s = int(seq) if seq is not None and np.isfinite(seq) else -1
        if self._use_seq and s >= 0 and (self._last_seq is None or s > self._last_seq):
            if self._seq0 is None:
                self._seq0 = s
            self._last_seq = s
            self._last_index = s - self._seq0
            return self._last_index
        if self._use_seq and self._last_seq is not None:
            log.info("v4l2 %s: driver sequence numbers not increasing; counting frames instead", self.device)
        self._use_seq = False
        self._last_index += 1
        return self._last_index

    @staticmethod
    def _stamp(ts_ms: float, t_arrival: int) -> int:
        """The driver's buffer timestamp when it is on CLOCK_MONOTONIC (within 1 s before arrival), else arrival."""
        if ts_ms is not None and np.isfinite(ts_ms) and ts_ms > 0:
            t = int(round(ts_ms * 1e6))
            if 0 <= t_arrival - t <= 1_000_000_000:
                return t
        return t_arrival


# ---------------------------------------------------------------------------------------------- listing

_VIDIOC_QUERYCAP = 0x80685600
_VIDIOC_ENUM_FMT = 0xC0405602
_VIDIOC_ENUM_FRAMESIZES = 0xC02C564A
_CAP_VIDEO_CAPTURE = 0x00000001
_CAP_DEVICE_CAPS = 0x80000000
_BUF_TYPE_VIDEO_CAPTURE = 1
_QUERYCAP = struct.Struct("<16s32s32sIII12x")
_FMTDESC = struct.Struct("<III32sII12x")
_FRMSIZE = struct.Struct("<III6I8x")


@dataclass
class DeviceInfo:
    """One V4L2 device: its path, name, whether it captures video, and its formats with frame sizes."""

    path: str
    card: str = ""
    driver: str = ""
    capture: bool = False
    formats: list = field(default_factory=list)  # (fourcc, description, [sizes as "WxH" or "min-max/step"])
    error: str = ""


def parse_querycap(buf: bytes) -> tuple[str, str, bool]:
    """(driver, card, is a video capture device) from a ``struct v4l2_capability``."""
    driver, card, _bus, _version, caps, device_caps = _QUERYCAP.unpack(buf[: _QUERYCAP.size])
    effective = device_caps if caps & _CAP_DEVICE_CAPS else caps
    return _cstr(driver), _cstr(card), bool(effective & _CAP_VIDEO_CAPTURE)


def parse_fmtdesc(buf: bytes) -> tuple[str, str]:
    """(fourcc, description) from a ``struct v4l2_fmtdesc``."""
    _i, _t, _flags, desc, pixfmt, _mbus = _FMTDESC.unpack(buf[: _FMTDESC.size])
    return fourcc_str(pixfmt), _cstr(desc)


def parse_frmsize(buf: bytes) -> str:
    """A frame size from a ``struct v4l2_frmsizeenum``: ``"640x480"`` or ``"16-1280x16-1024 step 4/2"``."""
    _i, _fmt, kind, a, b, c, d, e, f = _FRMSIZE.unpack(buf[: _FRMSIZE.size])
    if kind == 1:  # discrete
        return f"{a}x{b}"
    return f"{a}-{b}x{d}-{e} step {c}/{f}"


def _cstr(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("utf-8", "replace")


def probe_device(path: str, ioctl=fcntl.ioctl) -> DeviceInfo:
    """Ask one device node what it is and which formats and sizes it offers."""
    info = DeviceInfo(path)
    try:
        fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    except OSError as exc:
        info.error = exc.strerror or str(exc)
        return info
    try:
        buf = ioctl(fd, _VIDIOC_QUERYCAP, bytes(_QUERYCAP.size))
        info.driver, info.card, info.capture = parse_querycap(buf)
        if not info.capture:
            return info
        for i in range(64):
            try:
                buf = ioctl(fd, _VIDIOC_ENUM_FMT, _FMTDESC.pack(i, _BUF_TYPE_VIDEO_CAPTURE, 0, b"", 0, 0))
            except OSError:
                break
            fourcc, desc = parse_fmtdesc(buf)
            sizes = []
            for j in range(256):
                try:
                    fbuf = ioctl(fd, _VIDIOC_ENUM_FRAMESIZES, _FRMSIZE.pack(j, fourcc_code(fourcc), 0, 0, 0, 0, 0, 0, 0))
                except OSError:
                    break
                sizes.append(parse_frmsize(fbuf))
                if struct.unpack_from("<I", fbuf, 8)[0] != 1:
                    break  # stepwise/continuous: one entry
            info.formats.append((fourcc, desc, sizes))
    except OSError as exc:
        info.error = exc.strerror or str(exc)
    finally:
        os.close(fd)
    return info


def list_devices(dev: str = "/dev") -> list[DeviceInfo]:
    """Every ``/dev/video*`` node, probed (empty where there are none)."""
    paths = sorted(Path(dev).glob("video*"), key=lambda p: (len(p.name), p.name))
    return [probe_device(str(p)) for p in paths]
