"""The wire's message format: encoding, decoding and the checks of every topic's header.

Message format
--------------
Every message is a ZeroMQ multipart ``[topic][header][buffer ...]``:

- ``topic``: UTF-8, dotted, so subscribers filter by prefix: ``frame``, ``pose``, ``stimulus``,
  ``shown``, ``stats.<node>``, ``control.<command>`` and its ``answer.<command>`` (:mod:`rig.control`).
- ``header``: a msgpack map. Every header has ``v`` (schema version, :data:`VERSION`), ``seq`` (per-topic
  counter of the publisher), ``frame`` (the camera frame index the message descends from), ``epoch`` (the
  capture start that frame came from: a restarted camera counts its frames from 0 again, so frames are
  keyed on (epoch, frame); 0 where no camera frame is involved) and ``t``, a map of stage timestamps in
  integer nanoseconds of CLOCK_MONOTONIC (``exposure``, ``captured``, ``tracked``, ``received``,
  ``animated``, ``shown``). Small arrays (midline, bones, bends) are msgpack lists.
- ``buffer``: only a ``frame`` sent inline has one, the raw pixels (C order, ``shape`` and ``dtype`` in
  the header), sent and received zero-copy. On one machine the pixels are in the frame ring
  (:mod:`rig.ring`) instead, and the header carries ``slot`` and ``gen``; a ``tcp://`` endpoint always
  carries them inline (:func:`rig.wire.pixels_inline`).

No pickle anywhere. Decoding (:func:`rig.wire.decode` of the received parts) checks everything (frame count, msgpack, field types, buffer size
against shape x dtype, version) and raises :class:`WireError` with a reason, never anything else.

This module holds no socket (:mod:`rig.wire` does); it needs only msgpack and numpy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import msgpack
import numpy as np

from rig.errors import VfishError

VERSION = 1
TOPICS = ("frame", "pose", "stimulus", "shown", "stats", "control", "answer")
STAGES = ("exposure", "captured", "tracked", "animated", "shown")
DTYPES = {"uint8": np.uint8, "uint16": np.uint16}
_ITEMSIZE = {"uint8": 1, "uint16": 2}
_DTYPE_NAMES = {np.dtype(np.uint8): "uint8", np.dtype(np.uint16): "uint16"}


class WireError(VfishError):
    """A message could not be decoded or encoded; the message says why."""


# --------------------------------------------------------------------------------------------
# field checks


def _is_int(v):
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_num(v):
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


def _check(cond, reason):
    if not cond:
        raise WireError(reason)


def _num_list(v, name, length=None):
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if not (isinstance(v, list)):
        raise WireError(f"{name}: expected a list of numbers")
    if not (all(_is_num(x) for x in v)):
        raise WireError(f"{name}: expected finite numbers")
    if length is not None:
        if not (len(v) == length):
            raise WireError(f"{name}: expected {length} values, got {len(v)}")


def _opt_num(h, key):
    v = h.get(key)
    if not (v is None or _is_num(v)):
        raise WireError(f"{key}: expected a number or null")


def _check_frame(h, buffers):
    shape = h.get("shape")
    _check(isinstance(shape, list) and len(shape) in (2, 3) and all(_is_int(s) and s > 0 for s in shape),
           "shape: expected [height, width] or [height, width, channels] of positive integers")
    if not (h.get("dtype") in DTYPES):
        raise WireError(f"dtype: expected one of {sorted(DTYPES)}")
    _check(_is_int(h.get("trigger")), "trigger: expected an integer")
    _check(isinstance(h.get("source"), str), "source: expected a string")
    if "slot" in h or "gen" in h:  # the pixels are in the frame ring (rig.ring)
        _check(_is_int(h.get("slot")) and h["slot"] >= 0, "slot: expected a non-negative integer")
        _check(_is_int(h.get("gen")) and h["gen"] > 0 and h["gen"] % 2 == 0, "gen: expected a positive even integer")
        if buffers:
            raise WireError(f"frame: expected no pixel buffer with slot and gen, got {len(buffers)}")
        return
    if not (len(buffers) == 1):
        raise WireError(f"frame: expected 1 pixel buffer (or slot and gen), got {len(buffers)}")
    expected = _ITEMSIZE[h["dtype"]]
    for n in shape:
        expected *= n
    if not (len(buffers[0]) == expected):
        raise WireError(f"frame: buffer has {len(buffers[0])} bytes, shape x dtype needs {expected}")


def _check_pose(h, buffers):
    _check(isinstance(h.get("found"), bool), "found: expected true or false")
    _check(_is_num(h.get("confidence")) and 0.0 <= h["confidence"] <= 1.0, "confidence: expected a number in [0, 1]")
    _check(isinstance(h.get("reason", ""), str), "reason: expected a string")
    geometric = ("head", "tail", "heading", "midline", "bones", "length", "area")
    if not h["found"]:
        for key in geometric:
            if not (h.get(key) is None):
                raise WireError(f"{key}: expected null when found is false")
        return
    _num_list(h.get("head"), "head", 2)
    _num_list(h.get("tail"), "tail", 2)
    for key in ("heading", "length", "area"):
        if not (_is_num(h.get(key))):
            raise WireError(f"{key}: expected a number")
    mid = h.get("midline")
    if isinstance(mid, np.ndarray):
        mid = mid.tolist()
    _check(isinstance(mid, list) and len(mid) >= 2, "midline: expected a list of [x, y] points")
    for p in mid:
        _num_list(p, "midline point", 2)
    _num_list(h.get("bones"), "bones")
    _check(len(h["bones"]) >= 1, "bones: expected at least one angle")


def _check_stimulus(h, buffers):
    for key in ("x_mm", "y_mm", "depth_mm", "heading"):
        if not (_is_num(h.get(key))):
            raise WireError(f"{key}: expected a number")
    _num_list(h.get("bends"), "bends")
    _check(isinstance(h.get("behaviour"), str), "behaviour: expected a string")
    _check(_is_int(h.get("t_show")), "t_show: expected integer nanoseconds")


def _check_shown(h, buffers):
    for key in ("stimulus_seq", "refresh", "missed"):
        if not (_is_int(h.get(key))):
            raise WireError(f"{key}: expected an integer")


def _check_stats(h, buffers):
    _check(isinstance(h.get("name"), str), "name: expected a string")
    _check(_is_int(h.get("pid")), "pid: expected an integer")
    _check(_is_num(h.get("uptime_s")), "uptime_s: expected a number")
    for key in ("rates", "counts", "figures"):
        if not (isinstance(h.get(key), dict)):
            raise WireError(f"{key}: expected a map")


def _check_control(h, buffers):
    _check(isinstance(h.get("command"), str), "command: expected a string")
    _check(isinstance(h.get("args", {}), dict), "args: expected a map")
    _check(isinstance(h.get("target", ""), str), "target: expected a node name")


def _check_answer(h, buffers):
    for key in ("id", "node", "command", "reason"):
        _check(isinstance(h.get(key), str), f"{key}: expected a string")
    _check(isinstance(h.get("accepted"), bool), "accepted: expected true or false")


_CHECKS = {
    "frame": _check_frame,
    "pose": _check_pose,
    "stimulus": _check_stimulus,
    "shown": _check_shown,
    "stats": _check_stats,
    "control": _check_control,
    "answer": _check_answer,
}


def topic_kind(topic: str) -> str:
    """The message type of a dotted topic: ``stats.tracker`` -> ``stats``."""
    return topic.split(".", 1)[0]


def check_header(kind: str, header, buffers=()):
    """Validate a header of message type ``kind``; raises :class:`WireError` with the reason."""
    _check(isinstance(header, dict), "header: expected a map")
    _check(all(isinstance(k, str) for k in header), "header: keys must be strings")
    if not (header.get("v") == VERSION):
        raise WireError(f"v: unknown schema version {header.get('v')!r}, expected {VERSION}")
    _check(_is_int(header.get("seq")) and header["seq"] >= 0, "seq: expected a non-negative integer")
    _check(_is_int(header.get("frame")), "frame: expected an integer")
    _check(_is_int(header.get("epoch", 0)), "epoch: expected an integer")
    t = header.get("t")
    _check(isinstance(t, dict), "t: expected a map of stage timestamps")
    _check(all(isinstance(k, str) and _is_int(v) for k, v in t.items()), "t: expected integer nanoseconds per stage")
    if kind != "frame":
        if not (len(buffers) == 0):
            raise WireError(f"{kind}: expected no buffers, got {len(buffers)}")
    _CHECKS[kind](header, buffers)


# --------------------------------------------------------------------------------------------
# encode / decode


@dataclass
class Message:
    """A decoded message. ``pixels`` is a read-only array over the received buffer (frames sent
    inline only; a frame in the ring has ``slot`` and ``gen`` and no pixels here)."""

    topic: str
    header: dict
    pixels: np.ndarray | None = None

    @property
    def kind(self) -> str:
        return topic_kind(self.topic)

    @property
    def seq(self) -> int:
        return self.header["seq"]

    @property
    def frame(self) -> int:
        return self.header["frame"]

    @property
    def epoch(self) -> int:
        """The capture start the message's camera frame came from (0 when its publisher set none)."""
        return self.header.get("epoch", 0)

    @property
    def t(self) -> dict:
        return self.header["t"]


def _default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot send {type(obj).__name__} on the wire")


def encode(topic: str, header: dict, pixels: np.ndarray | None = None, check: bool = True) -> list:
    """Encode a message to its multipart form.

    Parameters
    ----------
    topic : str
        Dotted topic (its first part is the message type).
    header : dict
        Header fields, including ``v``, ``seq``, ``frame``, ``t``; not modified. Numpy scalars and arrays
        are sent as numbers and lists.
    pixels : ndarray, optional
        Frame pixels (C-contiguous uint8 or uint16); sent zero-copy as the one buffer.
    check : bool
        Validate the header before sending.

    Returns
    -------
    list
        ``[topic bytes, header bytes]`` plus the pixel buffer (a memoryview, not a copy).
    """
    kind = topic_kind(topic)
    if kind not in _CHECKS:
        raise WireError(f"unknown topic {topic!r} (known: {', '.join(TOPICS)})")
    buffers = []
    if pixels is not None:
        if not pixels.flags.c_contiguous:
            pixels = np.ascontiguousarray(pixels)
        buffers = [pixels]
    if check:
        check_header(kind, header, [memoryview(b).cast("B") for b in buffers])
    try:
        packed = msgpack.packb(header, default=_default, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise WireError(f"{topic}: header cannot be encoded ({exc})") from None
    return [topic.encode("utf-8"), packed] + buffers


def _decode(topic_raw, header_raw, buffers) -> Message:
    """Decode the parts of one message: topic and header as bytes or memoryviews, the raw buffers as
    1-D byte memoryviews. Raises WireError (and, for what :func:`decode` catches, anything else)."""
    try:
        topic = str(topic_raw, "utf-8")
    except UnicodeDecodeError:
        raise WireError("topic: not UTF-8") from None
    kind = topic_kind(topic)
    if not (kind in _CHECKS):
        raise WireError(f"unknown topic {topic[:40]!r}")
    try:
        header = msgpack.unpackb(header_raw, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for corrupt input
        raise WireError(f"{topic}: header is not valid msgpack ({type(exc).__name__})") from None
    check_header(kind, header, buffers)
    pixels = None
    if kind == "frame" and buffers:
        pixels = np.ndarray(header["shape"], DTYPES[header["dtype"]], buffers[0])
    return Message(topic, header, pixels)


def dtype_name(dtype) -> str:
    """The wire's name of a pixel dtype (``uint8``, ``uint16``; anything else as numpy writes it),
    looked up rather than formatted by numpy on every message."""
    name = _DTYPE_NAMES.get(dtype)
    return name if name is not None else str(dtype)


def now_ns() -> int:
    """CLOCK_MONOTONIC in integer nanoseconds, the one clock of every stage stamp."""
    return time.monotonic_ns()


# --------------------------------------------------------------------------------------------
# endpoints
