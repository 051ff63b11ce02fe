"""[capture]: which camera source, its size and rate, and the trigger box."""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import FRAME_SIZE_RANGE
from rig.config import meta as _meta


@dataclass
class CaptureConfig:
    """[capture]: the camera source and the trigger box."""

    source: str = field(default="sim", metadata=_meta("camera backend", choices=["sim", "file", "v4l2"]))
    width: int = field(default=1280, metadata=_meta("frame width (px) for sim and v4l2", min=FRAME_SIZE_RANGE[0], max=FRAME_SIZE_RANGE[1]))
    height: int = field(default=1024, metadata=_meta("frame height (px) for sim and v4l2", min=FRAME_SIZE_RANGE[0], max=FRAME_SIZE_RANGE[1]))
    fps: float = field(default=200.0, metadata=_meta("frame rate (Hz) for sim and v4l2", min=0.1, max=5000.0))
    seed: int = field(default=1, metadata=_meta("random seed of the sim camera", min=0, max=2**31 - 1))
    file: str = field(default="", metadata=_meta("video file or image folder/pattern for the file source"))
    realtime: bool = field(default=True, metadata=_meta("file source: play at the file's rate (false: as fast as possible)"))
    loop: bool = field(default=False, metadata=_meta("file source: start again at the end"))
    device: str = field(default="/dev/video0", metadata=_meta("v4l2: device path or index"))
    pixel_format: str = field(default="GREY", metadata=_meta("v4l2: pixel format", choices=["GREY", "Y16", "YUYV", "MJPG"]))
    exposure_us: float = field(default=0.0, metadata=_meta("v4l2: exposure time (us), 0 leaves the driver's", min=0.0, max=10_000_000.0))
    gain: float = field(default=-1.0, metadata=_meta("v4l2: gain, -1 leaves the driver's", min=-1.0, max=10_000.0))
    buffers: int = field(default=2, metadata=_meta("v4l2: driver buffer count (small for latency)", min=1, max=32))
    stall_timeout_s: float = field(default=2.0, metadata=_meta("error out when no frame arrives for this long (s)", min=0.1, max=600.0))
    trigger: str = field(default="none", metadata=_meta("trigger box", choices=["none", "serial", "sim"]))
    serial_port: str = field(default="/dev/ttyACM0", metadata=_meta("serial port of the trigger box"))
    serial_baud: int = field(default=115200, metadata=_meta("serial baud rate", min=300, max=12_000_000))
