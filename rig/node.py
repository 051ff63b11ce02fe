"""The node runtime: what every node process shares (one module, so that every node runs the same way;
hence its length).

A node is one class per process (``capture``, ``tracker``, ``animator``, ``display``) whose ``__init__``
only wires a :class:`NodeRuntime` and whose work is in named methods. The runtime gives it:

- its publishing socket (bound to ``[rig] <name>_endpoint``) and subscribers to upstream nodes that keep
  the newest message and count what they skipped;
- a readiness handshake: :meth:`NodeRuntime.wait_for_downstream` waits until the next node in the run has
  subscribed, then the node tells its supervisor (systemd or the launcher) READY through
  ``$NOTIFY_SOCKET``; what it published before anyone listened is never silently lost;
- ``stats`` at 1 Hz (counts received/processed/skipped/errors, rates, latency p50/p99 over the last
  seconds, node-specific figures) and the systemd watchdog;
- ``control`` commands from ``vfish control``;
- clean exit: SIGTERM and SIGINT set :attr:`stop`, every loop polls with short timeouts, so a node is out
  within a second; :class:`NodeFailure` ends it non-zero with one line. Its sockets live in a ZeroMQ
  context of its own, terminated by :meth:`NodeRuntime.close` after at most :data:`CLOSE_LINGER_MS`:
  frames still queued zero-copy for a subscriber that stopped reading are dropped there, not freed
  under ZeroMQ's I/O thread as the interpreter exits (which crashed the process);
- logging tagged with the node name.

The same node classes run apart under systemd, together under the launcher, or in threads of one process
in tests (pass ``stop`` and ``install_signals=False``).
"""

from __future__ import annotations

import collections
import gc
import logging
import os
import signal
import socket
import sys
import threading
import time

import numpy as np

from rig import ring, wire
from rig.errors import VfishError

#: the order of the loop; each node's downstream is the next one present in the run
PIPELINE = ("capture", "tracker", "animator", "display")
#: the data topic each node publishes and the one it subscribes to
PUBLISHES = {"capture": "frame", "tracker": "pose", "animator": "stimulus", "display": "shown", "trials": "control"}
SUBSCRIBES = {"tracker": ("capture", "frame"), "animator": ("tracker", "pose"), "display": ("animator", "stimulus")}
#: how long (ms) a closing node lets its last messages (the final stats) go out before dropping them
CLOSE_LINGER_MS = 200


#: exit status of a node whose config is wrong (sysexits.h's EX_CONFIG): not restarted
EXIT_CONFIG = 78
#: what a control handler returns when it answers later itself, with :meth:`NodeRuntime.answer` on the
#: request it kept from :attr:`NodeRuntime.request` (work that must not hold up the node's loop)
LATER = object()


class NodeFailure(VfishError):
    """The node cannot work (no camera, no GL, bad input); the process exits non-zero with this line."""


def sd_notify(state: str) -> bool:
    """Send a state (``READY=1``, ``WATCHDOG=1``, ``STOPPING=1``, ``STATUS=...``) to ``$NOTIFY_SOCKET``.

    The protocol of sd_notify(3): one datagram on a unix socket; an address starting with '@' is in the
    abstract namespace. Returns False where there is no supervisor listening.
    """
    address = os.environ.get("NOTIFY_SOCKET")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(address)
            sock.sendall(state.encode("utf-8"))
        return True
    except OSError:
        return False


class LatencyWindow:
    """Samples (ms) over the last ``seconds``, for p50/p99 in stats."""

    def __init__(self, seconds: float = 5.0, maxlen: int = 20000):
        self.seconds = seconds
        self._samples = collections.deque(maxlen=maxlen)

    def add(self, value_ms: float, now: float | None = None):
        self._samples.append(((time.monotonic() if now is None else now), float(value_ms)))

    def summary(self) -> dict:
        cutoff = time.monotonic() - self.seconds
        while self._samples and self._samples[0][0] < cutoff:
            self._samples.popleft()
        if not self._samples:
            return {"n": 0}
        values = np.fromiter((v for _, v in self._samples), dtype=float)
        p50, p99 = np.percentile(values, [50, 99])
        return {"n": int(values.size), "p50": round(float(p50), 3), "p99": round(float(p99), 3), "max": round(float(values.max()), 3)}


def setup_logging(name: str, level: str = "info") -> logging.Logger:
    """Log lines ``<node>: <level>: <message>`` on stderr (the journal under systemd)."""
    root = logging.getLogger()
    if not any(getattr(h, "_vfish", False) for h in root.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(f"{name}: %(levelname)s: %(message)s"))
        handler._vfish = True
        root.addHandler(handler)
    root.setLevel(getattr(logging, level.upper(), logging.INFO))
    return logging.getLogger(f"vfish.{name}")


def nodes_in_run(config) -> list[str]:
    """The nodes of this run in pipeline order (``[rig] nodes``), the display as one node
    ``display.NAME`` per name of ``[rig] displays``."""
    out = []
    for n in PIPELINE:
        if n in config.rig.nodes:
            out += [f"display.{d}" for d in config.rig.displays] if n == "display" else [n]
    return out + (["trials"] if "trials" in config.rig.nodes else [])


def control_endpoints(config) -> list[str]:
    """Where commands come from: ``[rig] control_endpoint`` (``vfish control``), and the trials node's
    endpoint where the rig has one."""
    return [config.rig.endpoint("control")] + ([config.rig.endpoint("trials")] if "trials" in config.rig.nodes else [])


def node_kind(name: str) -> str:
    """``display.left`` -> ``display``; the other node names are their own kind."""
    return name.partition(".")[0]


def topics_of(name: str, config) -> tuple[list[str], tuple[str, str] | None]:
    """The data topics node ``name`` publishes, and the (upstream node, topic) it subscribes to:
    the animator publishes ``stimulus.NAME`` for every display, ``display.NAME`` takes ``stimulus.NAME``
    and publishes ``shown.NAME``."""
    kind, _, display = name.partition(".")
    if kind == "display":
        display = display or config.rig.displays[0]
        return [f"shown.{display}"], ("animator", f"stimulus.{display}")
    if kind == "animator":
        return [f"stimulus.{d}" for d in config.rig.displays], SUBSCRIBES[kind]
    return [PUBLISHES[kind]], SUBSCRIBES.get(kind)


def downstream_of(name: str, config) -> str | None:
    kinds = [n for n in PIPELINE if n in config.rig.nodes]
    kind = node_kind(name)
    if kind not in kinds:
        return None
    i = kinds.index(kind)
    return kinds[i + 1] if i + 1 < len(kinds) else None


#: the streams that nodes beside the pipeline read. Under the launcher (which names the nodes of its run
#: in ``$VFISH_RUN_NODES`` and starts the downstream ones first) a publisher counts them among the
#: subscribers it waits for: else theirs could stand in for the launcher's, and what was published
#: before the launcher joined would be missing from the session's files
SIDE_READERS = {"console": ("frame", "pose", "stimulus", "shown"), "trials": ("pose", "stimulus", "shown")}


def side_readers(topic: str) -> int:
    """How many nodes of the launcher's run beside the pipeline read ``topic`` (:data:`SIDE_READERS`)."""
    run = os.environ.get("VFISH_RUN_NODES", "").split(",")
    return sum(1 for node, kinds in SIDE_READERS.items() if node in run and topic.partition(".")[0] in kinds)


class NodeRuntime:
    """Sockets, stats, readiness, control and shutdown for one node.

    Parameters
    ----------
    name : str
        Node name (``capture``, ``tracker``, ``animator``, ``display``).
    config : rig.config.Config
        The effective rig config.
    stop : threading.Event, optional
        Set to stop the node; created if not given.
    install_signals : bool
        Install SIGTERM/SIGINT handlers that set ``stop`` (only in the main thread of a process).
    """

    def __init__(self, name: str, config, stop: threading.Event | None = None, install_signals: bool = True):
        self.name = name
        self.config = config
        self.log = setup_logging(name, config.rig.log_level) if install_signals else logging.getLogger(f"vfish.{name}")
        self.stop = stop or threading.Event()
        if install_signals and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._on_signal)
            signal.signal(signal.SIGINT, self._on_signal)
        self.started = time.monotonic()
        rig = config.rig
        hwm = rig.hwm
        self._context = wire.new_context()
        self.input = self.control = None
        try:
            self.publisher = wire.Publisher(rig.endpoint(name), hwm=hwm, allow_remote=rig.allow_remote, context=self._context,
                                            record=True)  # the session reads the record channel: nothing lost to a stall
            self.topics, subscribes = topics_of(name, config)
            if subscribes is not None:
                upstream, topic = subscribes
                self.input = wire.NewestSubscriber([rig.endpoint(upstream)], [topic], hwm=hwm, allow_remote=rig.allow_remote,
                                                   context=self._context)
            self.control = wire.Collector(control_endpoints(config), ["control."], hwm=100, allow_remote=rig.allow_remote,
                                      context=self._context)
        except BaseException:
            wire.close_context(self._context, linger_ms=0)
            raise
        #: command -> handler(**args); what a handler returns (a line of text) goes into its answer
        self.control_handlers = {"mark": self.mark}
        self.request = None  # the header of the command being carried out (while its handler runs)
        self.last_frame = -1  # the camera frame of the newest message published (a mark's)
        self._ring = None  # the frame ring's reader, made at the first frame that is in it
        self._ring_logged = 0.0
        self._extra = []  # subscribers made by subscribe(), closed with the node
        #: the capture start (``epoch`` of the wire) the node's newest frame descends from: the capture
        #: node sets its own at each start, the others take it from what they receive
        self.epoch = 0
        self.counts = {"received": 0, "processed": 0, "published": 0, "skipped": 0, "errors": 0}
        self.figures: dict = {}
        self.latency = LatencyWindow()
        self._last_stats = 0.0
        self._rate_base = (time.monotonic(), dict(self.counts))
        self.rates: dict = {}
        watchdog_us = int(os.environ.get("WATCHDOG_USEC", "0") or 0)
        self._watchdog_s = watchdog_us / 2e6 if watchdog_us else 0.0
        self._last_watchdog = 0.0

    def _on_signal(self, signum, frame):
        self.stop.set()

    # -- readiness ---------------------------------------------------------------------------

    def wait_for_downstream(self) -> bool:
        """Wait (up to ``[rig] ready_timeout_s``) until the next node of the run subscribes to our topic.

        A supervisor that records the stream (the launcher) names its topics in
        ``$VFISH_MONITOR_TOPICS``; it is waited for too, and with it the launcher's other readers of the
        topic (:func:`side_readers`). Returns True when all have subscribed; False
        (with a warning naming who is missing) when they did not in time — the node then starts anyway,
        and the missing start shows in the downstream node's ``first_seq``.
        """
        nxt = downstream_of(self.name, self.config)
        ok = True
        for topic in self.topics:  # the animator: each display's stimulus.NAME, by that display
            monitored = topic.partition(".")[0] in os.environ.get("VFISH_MONITOR_TOPICS", "").split(",")
            needed = (1 if nxt else 0) + (1 + side_readers(topic) if monitored else 0)
            if needed == 0:
                continue
            if not self.publisher.wait_for_subscribers(topic, needed, self.config.rig.ready_timeout_s, stop=self.stop):
                ok = False
                if not self.stop.is_set():
                    self.log.warning("%d of %d %s subscribers after %.0f s (%s): starting anyway", self.publisher.subscribers(topic),
                                     needed, topic, self.config.rig.ready_timeout_s, nxt or "monitor")
        return ok

    def ready(self) -> None:
        """Tell the supervisor this node is up (``READY=1``)."""
        sd_notify(f"READY=1\nMAINPID={os.getpid()}\nSTATUS={self.name} running")
        self.log.info("ready (publishing on %s)", self.publisher.endpoint)

    # -- the loop ------------------------------------------------------------------------------

    def receive(self, timeout_ms: int = 50):
        """The newest upstream message (or None after ``timeout_ms``), counted; its ``epoch`` becomes the
        node's (:attr:`epoch`)."""
        msg = self.input.receive_newest(timeout_ms)
        if msg is not None:
            self.counts["received"] += 1
            self.epoch = msg.epoch
        return msg

    def subscribe(self, nodes, topics, hwm: int | None = None):
        """A second subscriber (newest first) to ``topics`` of ``nodes`` (node names, e.g. ``display.left``),
        in the node's context, closed with it: the animator hears each display's ``shown.NAME``."""
        rig = self.config.rig
        sub = wire.NewestSubscriber([rig.endpoint(n) for n in nodes], list(topics), hwm=hwm or rig.hwm,
                                    allow_remote=rig.allow_remote, context=self._context)
        self._extra.append(sub)
        return sub

    def pixels(self, msg, in_place: bool = False):
        """The pixels of a ``frame`` message: inline, or a generation-checked copy out of the frame ring
        (:mod:`rig.ring`). None when the slot was rewritten before the copy was complete (counted in
        ``counts["dropped"]``: a frame that is never tracked) or the ring is not there (counted in
        ``counts["ring_missing"]``, logged at most every 5 s).

        ``in_place``: the ring slot itself, read-only, instead of a copy (:meth:`rig.ring.RingReader.view`);
        the caller keeps nothing of it and asks :meth:`pixels_intact` before it uses what it computed."""
        if msg.pixels is not None:
            return msg.pixels
        if self._ring is None:
            self._ring = ring.RingReader(ring.ring_name(self.config.rig.resolved_runtime_dir()))
        pixels = self._ring.view(msg.header) if in_place else self._ring.read(msg.header)
        if pixels is None:
            self.counts["dropped"] = self._ring.dropped
            self.counts["ring_missing"] = self._ring.missing
            now = time.monotonic()
            if self._ring.missing and self._ring.last_error and now - self._ring_logged >= 5.0:
                self._ring_logged = now
                self.log.warning("frame %d not read: %s (%d so far)", msg.frame, self._ring.last_error, self._ring.missing)
                self._ring.last_error = ""
        return pixels

    def pixels_intact(self, msg) -> bool:
        """After ``pixels(msg, in_place=True)``: whether the ring slot still held the frame; False (counted
        in ``counts["dropped"]``) when capture began rewriting it meanwhile, and the pixels may have been torn."""
        if msg.pixels is not None or self._ring is None:
            return True
        if self._ring.held(msg.header):
            return True
        self.counts["dropped"] = self._ring.dropped
        return False

    def publish(self, topic: str, fields: dict, frame: int, t: dict, pixels=None, epoch: int | None = None,
                check: bool = True) -> dict:
        """Publish a data message descending from camera frame (``epoch``, ``frame``); ``epoch`` defaults
        to the node's :attr:`epoch` (the capture start of the newest upstream message); ``check``: see
        :meth:`rig.wire.Publisher.publish`."""
        header = self.publisher.publish(topic, fields, frame, t, pixels, epoch=self.epoch if epoch is None else epoch, check=check)
        self.last_frame = frame
        self.counts["published"] += 1
        return header

    def housekeeping(self) -> None:
        """Stats at the configured interval, control commands, the watchdog. Call it every loop."""
        now = time.monotonic()
        if now - self._last_stats >= self.config.rig.stats_interval_s:
            self._last_stats = now
            self.publish_stats(now)
        if self._watchdog_s and now - self._last_watchdog >= self._watchdog_s:
            self._last_watchdog = now
            sd_notify("WATCHDOG=1")
        for msg in self.control.receive_waiting(timeout_ms=0, limit=10):
            self.handle_control(msg)

    def handle_control(self, msg) -> None:
        """Carry out a command (:mod:`rig.control`) whose ``target`` is this node, and answer it on
        ``answer.<command>``: accepted with what the handler returned, or refused with the reason (a
        handler that returns :data:`LATER` answers itself once its work is done). A
        command for another node is left alone; one without a target (an older sender) is carried out
        by every node that has a handler for it."""
        h = msg.header
        command, target, args = h["command"], h.get("target"), h.get("args", {})
        if target is not None and target != self.name:
            return
        handler = self.control_handlers.get(command)
        if handler is None:
            if target is not None:
                self.answer(h, False, f"{self.name} has no command {command!r} (it has: {', '.join(self.control_handlers)})")
            return
        self.request = h  # for a handler that answers later (LATER)
        try:
            done = handler(**args)
        except (TypeError, ValueError, VfishError) as exc:
            self.counts["errors"] += 1
            self.log.warning("control %s refused: %s", command, exc)
            self.answer(h, False, str(exc))
            return
        finally:
            self.request = None
        self.log.info("control: %s %s", command, args)
        if done is not LATER:
            self.answer(h, True, done if isinstance(done, str) else "")

    def answer(self, request: dict, accepted: bool, reason: str) -> None:
        """Publish the answer to a command (``answer.<command>``, on this node's endpoint)."""
        command = request["command"]
        try:
            self.publisher.publish(f"answer.{command}", {"id": str(request.get("id", "")), "node": self.name, "command": command,
                                                          "accepted": bool(accepted), "reason": str(reason)}, frame=-1, t={})
        except wire.WireError as exc:
            self.log.warning("control %s: the answer could not be sent (%s)", command, exc)

    def mark(self, label: str) -> str:
        """``vfish control mark LABEL``: the moment, in this node's log with its newest camera frame."""
        self.log.info("mark %r at camera frame %d", label, self.last_frame)
        return f"marked at camera frame {self.last_frame}"

    def publish_stats(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        # malformed messages dropped by the wire: upstream data and control commands alike
        self.counts["errors_wire"] = self.control.errors + (self.input.errors if self.input is not None else 0)
        if self.input is not None:
            self.counts["skipped"] = self.input.skipped()
            self.figures["first_seq"] = max((c.first_seq for c in self.input.counters.values()), default=-1)
            self.figures["upstream_restarts"] = sum(c.restarts for c in self.input.counters.values())
        t0, base = self._rate_base
        dt = max(1e-6, now - t0)
        self.rates = {f"{k}_hz": round((self.counts[k] - base.get(k, 0)) / dt, 2) for k in ("received", "processed", "published")}
        self._rate_base = (now, dict(self.counts))
        fields = {
            "name": self.name,
            "pid": os.getpid(),
            "uptime_s": round(now - self.started, 3),
            "rates": self.rates,
            "counts": dict(self.counts),
            "figures": {**self.figures, "latency_ms": self.latency.summary()},
        }
        self.publisher.publish(f"stats.{self.name}", fields, frame=-1, t={})

    def serve(self, step) -> None:
        """The life of a node that reacts to its input: wait for downstream, say READY, run ``step``."""
        self.wait_for_downstream()
        self.ready()
        self.run(step)

    def run(self, step) -> None:
        """Call ``step()`` and :meth:`housekeeping` until :attr:`stop` is set. ``step`` must return
        within ~0.1 s (poll with timeouts) so the node stops within a second."""
        while not self.stop.is_set():
            step()
            self.housekeeping()

    def close(self) -> None:
        """Publish the last stats, close every socket and terminate the node's ZeroMQ context, which
        waits at most :data:`CLOSE_LINGER_MS` for what is still queued (safe to call twice)."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        sd_notify("STOPPING=1")
        try:
            self.publish_stats()
        except wire.WireError:
            pass
        for sock in (self.input, self.control, *self._extra):
            if sock is not None:
                sock.close()
        if self._ring is not None:
            self._ring.close()
        self.publisher.close(linger_ms=CLOSE_LINGER_MS)
        wire.close_context(self._context, linger_ms=0)


def take_priority() -> int | None:
    """Raise this process's priority to ``VFISH_NICE`` (set by the launcher: the node's ``Nice=`` of
    its systemd unit), never lowering it below the priority it started with; the nice value taken, or
    None (no ``VFISH_NICE``, or no permission: raising a priority needs root or ``RLIMIT_NICE``, and
    the node then runs at the launcher's priority, as every node did before)."""
    want = os.environ.get("VFISH_NICE", "")
    try:
        target = int(want)
    except ValueError:
        return None
    current = os.getpriority(os.PRIO_PROCESS, 0)
    if target >= current:
        return current
    try:
        os.setpriority(os.PRIO_PROCESS, 0, target)
    except OSError:
        return None
    return target


def run_node(node_cls, argv=None, prog=None) -> int:
    """The ``main`` of every node: parse ``--config``, build the node, run it, exit cleanly.

    Exit status 0 after SIGTERM/SIGINT; with a one-line reason, :data:`EXIT_CONFIG` when the config
    is what is wrong (no restart can help: the launcher and systemd do not restart it), 1 when the node
    cannot work otherwise (no camera, no display: a restart may find it).
    """
    import argparse

    from rig.config import ConfigError, load_config

    parser = argparse.ArgumentParser(prog=prog or f"vfish node {node_cls.name}", description=(node_cls.__doc__ or "").strip().splitlines()[0])
    parser.add_argument("--config", help="rig config TOML (default: every default)")
    args = parser.parse_args(argv)
    name = node_cls.name
    take_priority()  # before the node makes any thread: a thread keeps the priority it was made with
    try:
        config = load_config(args.config)
        node = node_cls(config)
    except VfishError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG if isinstance(exc, ConfigError) else 1
    # what the node built as it started (its modules, numba's compiled tracker, GL) is left out of every
    # collection from here: the interpreter's teardown collected it all once more after close(), which
    # took a starved process past the launcher's 2 s between SIGTERM and SIGKILL (the tracker's ~0.4 s of
    # CPU); the loop's own collections no longer walk it either. What start-up left over (the warm-up's
    # tracker) is collected first.
    gc.collect()
    gc.freeze()
    try:
        node.run()
    except VfishError as exc:  # one line on stderr (the node's log goes there too, so it is not logged twice)
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG if isinstance(exc, ConfigError) else 1
    finally:
        node.close()
    return 0
