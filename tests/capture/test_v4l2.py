"""The V4L2 source against a fake cv2 backend: settings read back, warnings, errors, conversions, no hangs."""

import logging
import struct
import threading
import time

import cv2
import numpy as np

import pytest

from capture.config import CaptureConfig
from capture.source import SourceError
from capture.v4l2 import (
    FOURCC,
    V4l2Source,
    fourcc_code,
    fourcc_str,
    list_devices,
    parse_device,
    parse_fmtdesc,
    parse_frmsize,
    parse_querycap,
    to_grey,
)


class FakeCap:
    """What cv2.VideoCapture(device, CAP_V4L2) looks like to the source.

    ``accept(prop, value) -> value or None``: what the driver keeps (None: refuses, set() returns False).
    ``frames``: the images read() returns, then ``after``: "stop" (read() -> False) or "hang" (read() blocks).
    """

    def __init__(self, frames, accept=None, opened=True, after="stop", seq=None, ts_ms=None):
        self.props = {cv2.CAP_PROP_FOURCC: fourcc_code("YUYV"), cv2.CAP_PROP_FRAME_WIDTH: 640.0,
                      cv2.CAP_PROP_FRAME_HEIGHT: 480.0, cv2.CAP_PROP_FPS: 30.0, cv2.CAP_PROP_BUFFERSIZE: 4.0,
                      cv2.CAP_PROP_EXPOSURE: 100.0, cv2.CAP_PROP_GAIN: 0.0}
        self.frames, self.accept, self.opened, self.after = list(frames), accept or (lambda p, v: v), opened, after
        self.seq, self.ts_ms = seq, ts_ms
        self.n = 0
        self.released = False
        self.hang = threading.Event()
        self.sets = []

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.sets.append((prop, value))
        kept = self.accept(prop, value)
        if kept is None:
            return False
        self.props[prop] = kept
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_FRAMES:
            return float(self.seq[self.n - 1]) if self.seq else 0.0
        if prop == cv2.CAP_PROP_POS_MSEC:
            return float(self.ts_ms[self.n - 1]) if self.ts_ms else 0.0
        return float(self.props.get(prop, 0.0))

    def read(self):
        if self.n < len(self.frames):
            self.n += 1
            return True, self.frames[self.n - 1]
        if self.after == "hang":
            self.hang.wait(30)
        return False, None

    def release(self):
        self.released = True


class FakeBackend:
    def __init__(self, cap=None, error=None):
        self.cap, self.error, self.devices = cap, error, []

    def open(self, device):
        self.devices.append(device)
        if self.error:
            raise SourceError(self.error)
        return self.cap


def config(**kw):
    base = dict(source="v4l2", device="/dev/video3", pixel_format="GREY", width=64, height=48, fps=200.0, buffers=2,
                stall_timeout_s=0.3)
    return CaptureConfig(**(base | kw))


def grey_frames(n, shape=(48, 64), dtype=np.uint8):
    return [np.full(shape, i, dtype) for i in range(n)]


def test_opens_sets_everything_and_reads_frames():
    cap = FakeCap(grey_frames(3))
    src = V4l2Source(config(exposure_us=2500.0, gain=3.0), backend=FakeBackend(cap))
    src.open()
    assert src.warnings == []
    assert src.accepted == {"pixel_format": "GREY", "width": 64, "height": 48, "fps": 200.0, "buffers": 2,
                            "exposure_us": 2500.0, "gain": 3.0}
    assert (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0) in cap.sets and (cv2.CAP_PROP_EXPOSURE, 25.0) in cap.sets
    assert (cv2.CAP_PROP_CONVERT_RGB, 0.0) in cap.sets
    frames = [src.read() for _ in range(3)]
    assert [f.index for f in frames] == [0, 1, 2]
    assert [int(f.pixels[0, 0]) for f in frames] == [0, 1, 2]
    assert src.shape == (48, 64) and src.dtype == np.uint8
    src.close()
    assert cap.released


def test_every_difference_the_driver_makes_is_a_warning(caplog):
    def driver(prop, value):
        if prop == cv2.CAP_PROP_FOURCC:
            return fourcc_code("GREY")  # no Y16 on this camera
        if prop == cv2.CAP_PROP_FPS:
            return 120.0
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            return None  # refused
        return value

    cap = FakeCap(grey_frames(2), accept=driver)
    cap.props[cv2.CAP_PROP_BUFFERSIZE] = 4.0
    src = V4l2Source(config(pixel_format="Y16"), backend=FakeBackend(cap))
    with caplog.at_level(logging.WARNING, logger="capture.v4l2"):
        src.open()
    assert src.warnings == [
        "driver refused buffers = 2",
        "asked pixel_format = Y16, driver gave GREY",
        "asked fps = 200, driver gave 120",
        "asked buffers = 2, driver gave 4",
    ]
    assert [r.getMessage() for r in caplog.records] == [f"v4l2 /dev/video3: {w}" for w in src.warnings]
    assert src.fps == 120.0 and src.dtype == np.uint8  # what the driver delivers, not what was asked
    src.close()


def test_a_smaller_size_than_asked_is_warned_and_used():
    cap = FakeCap(grey_frames(1, shape=(24, 32)), accept=lambda p, v: {cv2.CAP_PROP_FRAME_WIDTH: 32,
                                                                      cv2.CAP_PROP_FRAME_HEIGHT: 24}.get(p, v))
    src = V4l2Source(config(), backend=FakeBackend(cap))
    src.open()
    assert "asked width = 64, driver gave 32" in src.warnings and src.shape == (24, 32)
    src.close()


@pytest.mark.parametrize(
    "backend, match",
    [
        (FakeBackend(error="v4l2 /dev/video3: no such device (`vfish capture list` shows the cameras)"), "no such device"),
        (FakeBackend(FakeCap([], opened=False)), "cannot open \\(busy, or not a capture device"),
        (FakeBackend(FakeCap([])), "opened but delivers no frames"),
    ],
)
def test_open_errors_are_one_line(backend, match):
    src = V4l2Source(config(), backend=backend)
    with pytest.raises(SourceError, match=match) as err:
        src.open()
    assert "\n" not in str(err.value)


def test_missing_device_path_with_the_real_backend(tmp_path):
    with pytest.raises(SourceError, match="no such device"):
        V4l2Source(config(device=str(tmp_path / "video9"))).open()


def test_a_camera_that_stops_is_an_error():
    src = V4l2Source(config(), backend=FakeBackend(FakeCap(grey_frames(2))))
    src.open()
    src.read(), src.read()
    with pytest.raises(SourceError, match="stopped delivering"):
        src.read()
    with pytest.raises(SourceError, match="stopped delivering"):
        src.read()  # stays failed
    src.close()


def test_a_stalled_camera_times_out_instead_of_hanging():
    cap = FakeCap(grey_frames(1), after="hang")
    src = V4l2Source(config(stall_timeout_s=0.2), backend=FakeBackend(cap))
    src.open()
    src.read()
    reads = 0
    with pytest.raises(SourceError, match="no frame for 0.2 s"):
        while True:  # each read comes back (None: no frame yet) after at most READ_WAIT_S, so the node can stop
            t0 = time.monotonic()
            assert src.read() is None and time.monotonic() - t0 < 0.5
            reads += 1
    assert reads >= 1
    src.close()
    assert not cap.released  # never released under a read that is stuck
    cap.hang.set()


def test_driver_sequence_gives_indices_and_timestamps_give_exposure(monkeypatch):
    import capture.v4l2 as v4l2

    now_ns = 5_000_000_000
    monkeypatch.setattr(v4l2.time, "monotonic_ns", lambda: now_ns)
    cap = FakeCap(grey_frames(3), seq=[100, 101, 104], ts_ms=[4990.0, 4995.0, 1.0])
    src = V4l2Source(config(), backend=FakeBackend(cap))
    src.open()
    frames = [src.read() for _ in range(3)]
    assert [f.index for f in frames] == [0, 1, 4]  # sequence gap: 2 frames dropped in the driver
    assert [f.t_exposure_ns for f in frames] == [4_990_000_000, 4_995_000_000, now_ns]  # the last stamp is not monotonic
    src.close()


@pytest.mark.parametrize("fmt", ["GREY", "Y16", "YUYV", "MJPG"])
def test_every_format_becomes_grey(fmt):
    rng = np.random.default_rng(1)
    y = rng.integers(0, 256, (48, 64)).astype(np.uint8)
    if fmt == "GREY":
        raw, expect = y[:, :, None], y
    elif fmt == "Y16":
        expect = rng.integers(0, 65536, (48, 64)).astype(np.uint16)
        raw = expect
    elif fmt == "YUYV":
        raw, expect = np.dstack([y, np.full_like(y, 128)]), y
    else:
        flat = np.full((48, 64), 90, np.uint8)
        raw, expect = cv2.imencode(".jpg", flat)[1].reshape(1, -1), flat
    got = to_grey(raw, fmt)
    assert got.shape == (48, 64) and got.dtype == expect.dtype
    if fmt == "MJPG":
        assert np.abs(got.astype(int) - expect).max() <= 1
    else:
        assert np.array_equal(got, expect)


def test_to_grey_of_bgr_and_errors():
    bgr = np.zeros((4, 4, 3), np.uint8)
    bgr[..., 1] = 100
    assert to_grey(bgr, "YUYV").shape == (4, 4)
    with pytest.raises(SourceError, match="cannot make a grey image"):
        to_grey(np.zeros((4, 4), np.float32), "GREY")


def test_fourcc_and_device_helpers():
    assert fourcc_code("GREY") == cv2.VideoWriter_fourcc(*"GREY")
    assert fourcc_str(float(cv2.VideoWriter_fourcc(*"Y16 "))) == "Y16 "
    assert FOURCC["Y16"] == "Y16 "
    assert parse_device("2") == 2 and parse_device("/dev/video0") == "/dev/video0"
    with pytest.raises(ValueError, match="device"):
        parse_device(" ")
    with pytest.raises(ValueError, match="pixel_format"):
        V4l2Source(config(pixel_format="RGB3"))


def test_ioctl_structs_parse():
    cap = struct.pack("<16s32s32sIII12x", b"uvcvideo", b"Lab Cam", b"usb-1", 1, 0x84A00001, 0x04200001)
    assert parse_querycap(cap) == ("uvcvideo", "Lab Cam", True)
    fmt = struct.pack("<III32sII12x", 0, 1, 0, b"8-bit Greyscale", fourcc_code("GREY"), 0)
    assert parse_fmtdesc(fmt) == ("GREY", "8-bit Greyscale")
    assert parse_frmsize(struct.pack("<III6I8x", 0, 0, 1, 1280, 1024, 0, 0, 0, 0)) == "1280x1024"
    assert parse_frmsize(struct.pack("<III6I8x", 0, 0, 3, 16, 1280, 4, 16, 1024, 2)) == "16-1280x16-1024 step 4/2"


def test_list_devices_on_a_machine_without_cameras(tmp_path):
    assert list_devices(str(tmp_path)) == []


def test_capture_list_output(capsys, tmp_path):
    from capture.cli import format_devices, main
    from capture.v4l2 import DeviceInfo

    assert main(["list", "--dev", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == "no V4L2 devices (no /dev/video* on this machine)"
    cam = DeviceInfo("/dev/video0", "Lab Cam", "uvcvideo", True, [("GREY", "8-bit Greyscale", ["640x480", "1280x1024"])])
    meta = DeviceInfo("/dev/video1", "Lab Cam", "uvcvideo", False)
    busy = DeviceInfo("/dev/video2", error="Permission denied")
    assert format_devices([cam, meta, busy]).splitlines() == [
        "/dev/video0: Lab Cam [uvcvideo] capture",
        "    GREY  8-bit Greyscale: 640x480, 1280x1024",
        "/dev/video1: Lab Cam [uvcvideo] not a capture device (metadata or output node)",
        "/dev/video2: Permission denied",
    ]
