"""The wire: every ZeroMQ socket of the rig, by its role. No other module imports zmq.

The message format (``[topic][msgpack header][buffer ...]``, its checks, :class:`Message`, :func:`encode`
and :func:`decode`) is :mod:`rig.message`; its public names are importable from here too.

Sockets
-------
- :class:`Publisher`: binds one endpoint per node (an XPUB, so it sees its subscribers arrive: a run
  starts only when they are connected). Lossy on purpose: at the high-water mark ZeroMQ drops.
- :class:`NewestSubscriber`: connects to upstream publishers and, for data topics, keeps only the
  newest message (drained with NOBLOCK; ZMQ_CONFLATE does not support multipart), counting what it
  skipped from ``seq`` gaps.
- :class:`Collector`: a subscriber that keeps every message it can, in order (stats, the session
  record, monitoring, benches).
- The record channel (:func:`record_endpoint`): a node's second XPUB, beside its ipc endpoint, sending the
  same messages with a large high-water mark (:data:`RECORD_HWM`), read by the session record alone, so
  that a stalled launcher loses nothing while the live path keeps its small one.

Over 400 lines because it is the one module that imports zmq: every socket role, the endpoint checks
and the record channel stay in one place (the message format already went to :mod:`rig.message`).
"""

from __future__ import annotations

import ipaddress
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack
import zmq

from rig import lockfile
from rig.message import (  # noqa: F401  (the format's names, importable from the wire)
    _DTYPE_NAMES,
    DTYPES,
    STAGES,
    TOPICS,
    VERSION,
    Message,
    WireError,
    _check,
    _decode,
    check_header,
    dtype_name,
    encode,
    now_ns,
    topic_kind,
)

log = logging.getLogger("vfish.wire")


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


#: the record channel's send high-water mark (messages): what a stalled session may fall behind by before
#: its publisher drops for it too (a few MB of headers; about 100 s of frames at 200 fps)
RECORD_HWM = 20000


def record_endpoint(endpoint: str) -> str:
    """The record channel beside a node's ``ipc://PATH`` endpoint, ``ipc://PATH.record``: the same messages,
    with a large high-water mark, for the session record only (the live path keeps its small one). A
    ``tcp://`` endpoint has none: its record reader uses the lossy endpoint itself (gaps counted)."""
    return endpoint + ".record" if endpoint.startswith("ipc://") else endpoint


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
    record : bool
        Also bind :func:`record_endpoint` (ipc only): every message goes there too, with
        :data:`RECORD_HWM`, so that the session record loses nothing when it stalls a while; its
        subscribers count in :meth:`subscribers`.
    """

    def __init__(self, endpoint: str, hwm: int = 4, allow_remote: bool = False, context=None, record: bool = False):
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
        self._record = None
        self.record_dropped = 0
        if record and self.endpoint.startswith("ipc://"):  # the endpoint's lock covers its record path too
            self._record = self._ctx.socket(zmq.XPUB)
            self._record.setsockopt(zmq.SNDHWM, RECORD_HWM)
            self._record.setsockopt(zmq.LINGER, 0)
            self._record.setsockopt(zmq.XPUB_VERBOSER, 1)
            try:
                self._record.bind(record_endpoint(self.endpoint))
            except zmq.ZMQError as exc:
                self.close()
                raise WireError(f"cannot bind {record_endpoint(self.endpoint)}: {exc}") from None
            lockfile.share_with_group(record_endpoint(self.endpoint)[len("ipc://"):])
        self.subscriptions: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.sent = 0

    def poll_subscriptions(self, timeout_ms: int = 0) -> None:
        """Read subscription events (a subscriber connected or left), of the record channel's too."""
        socks = [self._sock] if self._record is None else [self._sock, self._record]
        while True:
            ready = [s for s in socks if s.poll(0, zmq.POLLIN)]
            if not ready and timeout_ms:
                zmq.select(socks, [], [], timeout_ms / 1000)
                timeout_ms = 0
                continue
            if not ready:
                return
            timeout_ms = 0
            for sock in ready:
                event = sock.recv()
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
        if self._record is not None and len(parts) == 2:  # headers only: its memory stays small however far behind
            try:
                self._record.send_multipart(parts, flags=zmq.NOBLOCK, copy=False)
            except zmq.Again:
                self.record_dropped += 1

    def publish(self, topic: str, fields: dict, frame: int, t: dict, pixels=None, epoch: int = 0, check: bool = True) -> dict:
        """Stamp ``v``, ``seq`` and ``epoch``, encode and send. Returns the header sent (a new dict).
        ``check=False`` leaves the header's check to the subscribers' decode (which always checks): for
        a producer whose fields are well-formed by construction (the tracker's poses)."""
        header = {**fields, "v": VERSION, "seq": self.next_seq(topic), "frame": int(frame), "epoch": int(epoch), "t": dict(t)}
        if pixels is None:
            if topic == "frame":  # a frame in the ring, the hot path: checked by every subscriber's decode
                try:
                    self.send_parts([b"frame", msgpack.packb(header, use_bin_type=True)])
                    return header
                except (TypeError, ValueError, OverflowError):
                    pass  # numpy scalars in the fields: the general encoder below
            self.send_parts(encode(topic, header, check=check))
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
        paths = [self.endpoint]
        if self._record is not None:
            self._record.close(linger_ms)
            self._record = None
            paths.append(record_endpoint(self.endpoint))
        if self._lock is not None:  # ipc, and still ours: nobody else can have bound the path since
            for path in paths:
                try:
                    os.unlink(path[len("ipc://") :])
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
        if timeout_ms <= 0:  # every loop of every node asks its control socket: no poller, no system call
            if not self._sock.get(zmq.EVENTS) & zmq.POLLIN:
                return out
        elif not self._sock.poll(timeout_ms, zmq.POLLIN):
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
