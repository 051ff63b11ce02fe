"""The wire: message format and every ZeroMQ socket of the rig. No other module imports zmq.

Long because it is the one place for both: the format's checks, and every socket by its role.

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
  carries them inline (:func:`pixels_inline`).

No pickle anywhere. :func:`decode` checks everything (frame count, msgpack, field types, buffer size
against shape x dtype, version) and raises :class:`WireError` with a reason, never anything else.

Sockets
-------
- :class:`Publisher`: binds one endpoint per node (an XPUB, so it sees its subscribers arrive: a run
  starts only when they are connected). Lossy on purpose: at the high-water mark ZeroMQ drops.
- :class:`NewestSubscriber`: connects to upstream publishers and, for data topics, keeps only the
  newest message (drained with NOBLOCK; ZMQ_CONFLATE does not support multipart), counting what it
  skipped from ``seq`` gaps.
- :class:`Collector`: a subscriber that keeps every message it can, in order (stats, the session
  record, monitoring, benches).
"""

from __future__ import annotations

import ipaddress
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np
import zmq

from rig import lockfile
from rig.errors import VfishError

VERSION = 1
TOPICS = ("frame", "pose", "stimulus", "shown", "stats", "control", "answer")
STAGES = ("exposure", "captured", "tracked", "animated", "shown")
DTYPES = {"uint8": np.uint8, "uint16": np.uint16}
_ITEMSIZE = {"uint8": 1, "uint16": 2}
_DTYPE_NAMES = {np.dtype(np.uint8): "uint8", np.dtype(np.uint16): "uint16"}

log = logging.getLogger("vfish.wire")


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


def decode(parts) -> Message:
    """Decode a multipart message (bytes, memoryviews or zmq.Frame objects).

    Raises
    ------
    WireError
        For anything malformed, with the reason; no other exception escapes.
    """
    try:
        _check(isinstance(parts, (list, tuple)), "expected a list of message parts")
        if not (len(parts) >= 2):
            raise WireError(f"expected at least 2 parts (topic, header), got {len(parts)}")
        raw = []
        for p in parts:
            if isinstance(p, zmq.Frame):
                p = p.buffer
            if not isinstance(p, memoryview):
                try:
                    p = memoryview(p)
                except TypeError:
                    raise WireError(f"message part of type {type(p).__name__}: expected bytes") from None
            raw.append(p)
    except WireError:
        raise
    except Exception as exc:  # anything unforeseen in a malformed message is still a WireError
        raise WireError(f"malformed message ({type(exc).__name__}: {exc})") from None
    return _decode_received(raw)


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


def _receive_parts(sock, flags):
    """One multipart from ``sock``: topic and header as bytes (small: a copy is cheaper than a zmq
    Frame), every further part as a zero-copy byte memoryview. Raises zmq.Again when none waits."""
    parts = [sock.recv(flags)]
    while sock.get(zmq.RCVMORE):
        if len(parts) < 2:
            parts.append(sock.recv(zmq.NOBLOCK))
        else:
            parts.append(sock.recv(zmq.NOBLOCK, copy=False).buffer)
    return parts


def _decode_received(parts) -> Message:
    """Decode a list of parts that are bytes or memoryviews (what :func:`_receive_parts` returns;
    :func:`decode` brings any other form to this one)."""
    if len(parts) < 2:
        raise WireError(f"expected at least 2 parts (topic, header), got {len(parts)}")
    try:
        return _decode(parts[0], parts[1], [b if b.format == "B" and b.ndim == 1 else b.cast("B") for b in parts[2:]])
    except WireError:
        raise
    except Exception as exc:  # anything unforeseen in a malformed message is still a WireError
        raise WireError(f"malformed message ({type(exc).__name__}: {exc})") from None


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


def check_endpoint(endpoint: str, allow_remote: bool = False) -> str:
    """Refuse a non-loopback endpoint unless ``allow_remote``; warn when allowed.

    ``ipc://`` and ``inproc://`` endpoints and ``tcp://`` on 127.0.0.0/8, ::1 or localhost are local.
    """
    if endpoint.startswith(("ipc://", "inproc://")):
        return endpoint
    if not endpoint.startswith("tcp://"):
        raise WireError(f"endpoint {endpoint!r}: expected ipc://PATH or tcp://HOST:PORT")
    host = endpoint[len("tcp://") :].rsplit(":", 1)[0].strip("[]")
    local = host == "localhost"
    if not local:
        try:
            local = ipaddress.ip_address(host).is_loopback
        except ValueError:
            local = False
    if not local:
        if not allow_remote:
            raise WireError(
                f"endpoint {endpoint!r} is not on loopback; set [rig] allow_remote = true to use another interface"
            )
        log.warning("endpoint %s is reachable from other machines (allow_remote); use CURVE keys on a shared network", endpoint)
    return endpoint


def pixels_inline(endpoint: str) -> bool:
    """Whether frames published on ``endpoint`` carry their pixels inline: a ``tcp://`` endpoint may
    reach another host, which cannot see this one's frame ring."""
    return endpoint.startswith("tcp://")


def _prepare_ipc(endpoint: str):
    if endpoint.startswith("ipc://"):
        path = Path(endpoint[len("ipc://") :])
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)


def ipc_lock_path(endpoint: str) -> str | None:
    """The lock file of an ipc endpoint, ``PATH.lock`` beside its socket (None for tcp)."""
    return endpoint[len("ipc://") :] + ".lock" if endpoint.startswith("ipc://") else None


def _claim_ipc(endpoint: str):
    """Lock ``PATH.lock`` beside an ipc endpoint for as long as the returned descriptor is open (None for
    tcp): binding an ipc path replaces the socket file of whoever bound it before, so a second rig with
    the same runtime directory would silently take over the first one's endpoints, and remove them when
    it stops. The lock refuses it instead (:mod:`rig.lockfile`)."""
    lock_path = ipc_lock_path(endpoint)
    if lock_path is None:
        return None
    try:
        return lockfile.claim(lock_path)
    except lockfile.LockBusy as exc:
        raise WireError(f"cannot bind {endpoint}: another process (pid {exc.holder}) publishes there; is a second "
                        f"rig running with the same [rig] runtime_dir?") from None
    except OSError as exc:
        raise WireError(f"cannot bind {endpoint}: cannot lock {lock_path}: {exc.strerror or exc}") from None


class Publisher:
    """A node's one publishing socket (XPUB bound to its endpoint). Lossy at the high-water mark.

    Parameters
    ----------
    endpoint : str
        Where to bind (``ipc://...`` or ``tcp://127.0.0.1:PORT``).
    hwm : int
        Send high-water mark (messages); beyond it ZeroMQ drops, and the subscriber counts the gap.
    allow_remote : bool
        Allow a non-loopback endpoint.
    context : zmq.Context, optional
    """

    def __init__(self, endpoint: str, hwm: int = 4, allow_remote: bool = False, context=None):
        self.endpoint = check_endpoint(endpoint, allow_remote)
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.XPUB)
        self._sock.setsockopt(zmq.SNDHWM, int(hwm))
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.XPUB_VERBOSER, 1)
        _prepare_ipc(self.endpoint)
        try:
            self._lock = _claim_ipc(self.endpoint)
        except WireError:
            self._sock.close(0)
            raise
        try:
            self._sock.bind(self.endpoint)
        except zmq.ZMQError as exc:
            self._sock.close(0)
            self._release()
            raise WireError(f"cannot bind {self.endpoint}: {exc}") from None
        if self.endpoint.startswith("ipc://"):  # in /run/vfish, the group's nodes and users may connect
            lockfile.share_with_group(self.endpoint[len("ipc://"):])
        self.subscriptions: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.sent = 0

    def poll_subscriptions(self, timeout_ms: int = 0) -> None:
        """Read subscription events (a subscriber connected or left)."""
        while self._sock.poll(timeout_ms, zmq.POLLIN):
            timeout_ms = 0
            event = self._sock.recv()
            if not event:
                continue
            prefix = event[1:].decode("utf-8", "replace")
            delta = 1 if event[0] == 1 else -1
            self.subscriptions[prefix] = max(0, self.subscriptions.get(prefix, 0) + delta)

    def subscribers(self, topic: str) -> int:
        """How many subscriptions would receive ``topic`` (prefix match)."""
        self.poll_subscriptions()
        return sum(n for prefix, n in self.subscriptions.items() if topic.startswith(prefix))

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout_s: float = 10.0, stop=None) -> bool:
        """Wait until ``count`` subscribers receive ``topic``; False on timeout or when ``stop`` is set."""
        deadline = time.monotonic() + timeout_s
        while self.subscribers(topic) < count:
            if (stop is not None and stop.is_set()) or time.monotonic() >= deadline:
                return False
            self.poll_subscriptions(50)
        return True

    def next_seq(self, topic: str) -> int:
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        return seq

    def send_parts(self, parts: list) -> None:
        """Send an encoded multipart without blocking (dropped by ZeroMQ at the high-water mark)."""
        try:
            self._sock.send_multipart(parts, flags=zmq.NOBLOCK, copy=False)
            self.sent += 1
        except zmq.Again:
            pass

    def publish(self, topic: str, fields: dict, frame: int, t: dict, pixels=None, epoch: int = 0) -> dict:
        """Stamp ``v``, ``seq`` and ``epoch``, encode and send. Returns the header sent (a new dict)."""
        header = {**fields, "v": VERSION, "seq": self.next_seq(topic), "frame": int(frame), "epoch": int(epoch), "t": dict(t)}
        if pixels is None:
            self.send_parts(encode(topic, header))
            return header
        # frames, the hot path: the pixels themselves must match the header; the header's other fields
        # are checked by every subscriber's decode
        if fields.get("dtype") != _DTYPE_NAMES.get(pixels.dtype) or fields.get("shape") != list(pixels.shape):
            raise WireError(f"{topic}: header says {fields.get('shape')} {fields.get('dtype')}, pixels are {list(pixels.shape)} {pixels.dtype}")
        if topic != "frame" or not pixels.flags.c_contiguous:
            self.send_parts(encode(topic, header, pixels, check=False))
            return header
        try:
            packed = msgpack.packb(header, use_bin_type=True)  # plain Python values: no default hook
        except (TypeError, ValueError, OverflowError):
            self.send_parts(encode(topic, header, pixels, check=False))  # numpy scalars in the fields
            return header
        # the three parts sent one by one, without send_multipart's per-part checks; PUB never blocks
        # (it drops at the high-water mark)
        sock = self._sock
        try:
            sock.send(b"frame", zmq.SNDMORE | zmq.NOBLOCK)
            sock.send(packed, zmq.SNDMORE | zmq.NOBLOCK)
            sock.send(pixels, zmq.NOBLOCK, copy=False)
            self.sent += 1
        except zmq.Again:
            pass
        return header

    def close(self, linger_ms: int = 0) -> None:
        self._sock.close(linger_ms)
        if self._lock is not None:  # ipc, and still ours: nobody else can have bound the path since
            try:
                os.unlink(self.endpoint[len("ipc://") :])
            except OSError:
                pass
        self._release()

    def _release(self) -> None:
        """Give up the endpoint's lock (:func:`_claim_ipc`); the lock file stays for the next rig."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


@dataclass
class TopicCounter:
    """Per-topic counts of a subscriber: received, skipped (``seq`` gaps), restarts of the publisher."""

    received: int = 0
    skipped: int = 0
    restarts: int = 0
    last_seq: int = -1
    first_seq: int = -1

    def count(self, seq: int) -> int:
        """Account for a message with ``seq``; returns how many were skipped before it.

        The first message sets ``first_seq``: a subscriber that joined late sees ``first_seq > 0``
        (what it missed before it joined is not counted as skipped, but it is visible).
        """
        gap = 0
        if self.first_seq < 0:
            self.first_seq = seq
        elif self.last_seq >= 0:
            if seq <= self.last_seq:
                self.restarts += 1
            else:
                gap = seq - self.last_seq - 1
        self.skipped += gap
        self.received += 1
        self.last_seq = seq
        return gap


class _Subscriber:
    """A SUB socket connected to publishers, with per-topic counts and malformed messages counted.

    Parameters
    ----------
    endpoints : list of str
        Publisher endpoints to connect to.
    topics : list of str
        Topic prefixes to subscribe to.
    hwm : int
        Receive high-water mark (messages): memory never grows with backlog.
    """

    def __init__(self, endpoints, topics, hwm: int, context=None, allow_remote: bool = False):
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.SUB)
        self._sock.setsockopt(zmq.RCVHWM, int(hwm))
        self._sock.setsockopt(zmq.LINGER, 0)
        for ep in endpoints:
            _prepare_ipc(ep)
            self._sock.connect(check_endpoint(ep, allow_remote))
        for topic in topics:
            self._sock.setsockopt(zmq.SUBSCRIBE, topic.encode("utf-8"))
        self.counters: dict[str, TopicCounter] = {}
        self.errors = 0
        self.last_error = ""
        self._last_error_log = 0.0

    def _note_error(self, exc: WireError):
        self.errors += 1
        self.last_error = str(exc)
        now = time.monotonic()
        if now - self._last_error_log > 5.0:
            self._last_error_log = now
            log.warning("dropped a malformed message (%d so far): %s", self.errors, exc)

    def skipped(self, prefix: str = "") -> int:
        return sum(c.skipped for t, c in self.counters.items() if t.startswith(prefix))

    def received(self, prefix: str = "") -> int:
        return sum(c.received for t, c in self.counters.items() if t.startswith(prefix))

    def close(self) -> None:
        self._sock.close(0)


class NewestSubscriber(_Subscriber):
    """Subscriber for the live path: each receive returns the newest message, the rest are skipped.

    A consumer that was held up resumes with the newest message, never with a backlog: no queue of
    the live path holds more than one message of latency. What it skipped (drained and discarded here,
    or dropped by ZeroMQ at the high-water mark) is counted from ``seq`` gaps.
    """

    def __init__(self, endpoints, topics, hwm: int = 4, context=None, allow_remote: bool = False):
        super().__init__(endpoints, topics, hwm, context, allow_remote)
        self._timeout_ms = None

    def receive_newest(self, timeout_ms: int = 100) -> Message | None:
        """Wait up to ``timeout_ms`` for a message, then drain: return the newest decodable one.

        Messages drained and discarded, and those ZeroMQ dropped, are counted as skipped from the
        ``seq`` gaps. Malformed messages are counted in ``errors`` and dropped.
        """
        latest = self.receive_latest(timeout_ms, limit=1)
        return latest[-1] if latest else None

    def receive_latest(self, timeout_ms: int = 100, limit: int = 1) -> list[Message]:
        """Wait up to ``timeout_ms``, drain, and return the newest ``limit`` messages, oldest first.

        For a monitor of several streams on one socket (the console's view of every display's
        ``shown``); the live path takes only the newest (:meth:`receive_newest`). Older messages are
        skipped and counted; memory stays bounded by the high-water mark and ``limit``.
        """
        sock = self._sock
        timeout_ms = int(timeout_ms)
        if timeout_ms != self._timeout_ms:
            # the first receive waits through RCVTIMEO, set only when the timeout changes (no poller per call)
            sock.setsockopt(zmq.RCVTIMEO, timeout_ms)
            self._timeout_ms = timeout_ms
        limit = max(1, int(limit))
        kept = []
        drained = 0
        try:
            kept.append(_receive_parts(sock, 0))
            drained = 1
            while sock.get(zmq.EVENTS) & zmq.POLLIN:
                kept.append(_receive_parts(sock, zmq.NOBLOCK))
                drained += 1
                if len(kept) > limit:
                    del kept[0]
        except zmq.Again:
            pass
        discarded = drained - len(kept)
        out = []
        for parts in kept:
            try:
                msg = _decode_received(parts)
            except WireError as exc:
                self._note_error(exc)
                continue
            counter = self.counters.get(msg.topic)
            if counter is None:
                counter = self.counters[msg.topic] = TopicCounter()
                counter.count(msg.seq)
                # the ones drained before the first we keep were skipped by us: count them
                counter.skipped += discarded
                counter.first_seq = msg.seq - discarded
            else:
                counter.count(msg.seq)
            discarded = 0
            out.append(msg)
        return out


class Collector(_Subscriber):
    """Subscriber that keeps every message it can, in order (stats, the launcher's session record,
    monitoring, benches): a large high-water mark, and :meth:`receive_waiting`."""

    def __init__(self, endpoints, topics, hwm: int = 100000, context=None, allow_remote: bool = False):
        super().__init__(endpoints, topics, hwm, context, allow_remote)

    def receive_waiting(self, timeout_ms: int = 100, limit: int = 10000) -> list[Message]:
        """Every message waiting (after up to ``timeout_ms`` for the first), in order, up to ``limit``."""
        out = []
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return out
        while len(out) < limit:
            try:
                parts = self._sock.recv_multipart(flags=zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            try:
                msg = decode(parts)
            except WireError as exc:
                self._note_error(exc)
                continue
            self.counters.setdefault(msg.topic, TopicCounter()).count(msg.seq)
            out.append(msg)
        return out


def new_context():
    """A ZeroMQ context of its own (one I/O thread), for the sockets of one node: see :func:`close_context`."""
    return zmq.Context()


def close_context(context, linger_ms: int = 0) -> None:
    """Close the sockets still open in ``context`` (with ``linger_ms``) and terminate it.

    Returns once ZeroMQ has sent or dropped every queued message, which takes at most the longest
    linger of its sockets (closed sockets keep the linger they were closed with). After it no I/O
    thread holds a zero-copy frame, so the process can free the frames' memory and exit.
    """
    context.destroy(linger=int(linger_ms))


def send_control(endpoint: str, command: str, args: dict, wait_s: float = 2.0, settle_s: float = 0.3,
                 allow_remote: bool = False, extra: dict | None = None) -> int:
    """Publish one ``control.<command>`` message to the nodes subscribed at ``endpoint``.

    Binds the control endpoint briefly, waits up to ``wait_s`` for subscribers (and ``settle_s`` after
    the last one arrived), sends, and returns how many subscribers it reached. ``extra``: more header
    fields (the command's ``target`` and ``id``, :mod:`rig.control`).
    """
    pub = Publisher(endpoint, hwm=100, allow_remote=allow_remote)
    try:
        deadline = time.monotonic() + wait_s
        last_change, last_count = time.monotonic(), 0
        while time.monotonic() < deadline:
            pub.poll_subscriptions(20)
            n = pub.subscribers(f"control.{command}")
            if n != last_count:
                last_change, last_count = time.monotonic(), n
            if n > 0 and time.monotonic() - last_change >= settle_s:
                break
        if last_count:
            pub.publish(f"control.{command}", {"command": command, "args": args, **(extra or {})}, frame=-1, t={"sent": now_ns()})
        return last_count
    finally:
        pub.close(linger_ms=1000)
