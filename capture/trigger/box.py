"""The trigger box on its serial port: connecting, syncing the clock, reading pulse reports on an I/O
thread, reconnecting with back-off and syncing again when the box restarts.

:class:`TriggerBox` is one connection state machine driven by its I/O thread; it is longer than most
classes because its states share the port, the clock fit and the pulse log."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

from capture.trigger.clock import ClockFit, FitResult
from capture.trigger.protocol import (
    PROTOCOL_VERSION,
    Message,
    TriggerError,
    format_rate,
    parse_line,
)
from capture.trigger.pulses import PulseLog

#: every module of the package logs as ``capture.trigger``
log = logging.getLogger("capture.trigger")


@dataclass
class Edge:
    """An input edge the box reported (photodiode on channel 0, aux on 1; level 1 rising, 0 falling).

    ``t_ns`` is its CLOCK_MONOTONIC time through the clock fit when it arrived (0 without a fit yet).
    """

    channel: int
    level: int
    box_us: int
    epoch: int
    t_ns: int = 0


def _open_serial(port: str, baud: int):
    import serial

    return serial.Serial(port, baud, timeout=0.02, write_timeout=0.5)


class TriggerBox:
    """The trigger box on a serial port: set the rate, start, stop, and log pulses and edges.

    One I/O thread owns the port: it sends ``HELLO`` until the box answers (an Arduino Uno reboots when
    its port opens, for about 1.5 s), then ``PING`` every ``ping_interval_s`` for the clock fit; when the
    port goes away it reopens it with exponential back-off and restores the wanted state (rate, running)
    in a new epoch. The back-off carries over lost-and-reopened cycles (a port that opens but fails on
    every read is reopened at ``backoff_s[0]``, then twice that, ... up to ``backoff_s[1]``) and starts
    again only once the box has answered on the new connection (its ``HELLO`` reply or a ``PONG``); the
    warning about it is logged once per back-off step, then at most once a minute.
    ``reconnects`` counts the reopened connections on which the box answered.

    A greeting (``VFT``) that answers no ``HELLO``, after the first one on a connection, is the box
    booting again under the open port (watchdog, brown-out), started or not: a new clock and epoch.

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyACM0``, or the simulated box's pty link).
    baud : int
        Baud rate.
    ping_interval_s : float
        Round trips for the clock fit.
    sync_pings : int
        Round trips collected after (re)connecting before ``START`` is sent.
    reconnect : bool
        Reopen the port when it goes away.
    backoff_s : (float, float)
        First and longest wait between reopen attempts.
    reply_timeout_s : float
        How long ``open`` and ``start`` wait for the box (``start`` also allows the sync round trips:
        ``reply_timeout_s + sync_pings * ping_interval_s``). ``close`` waits at most
        ``CLOSE_STOP_WAIT_S`` for ``STOP`` to be confirmed.
    serial_factory : callable, optional
        ``(port, baud) -> serial-like`` (tests).
    """

    CLOSE_STOP_WAIT_S = 0.3  # a node must stop within 1 s of SIGTERM
    CLOSE_JOIN_S = 0.25  # per join of the I/O thread in close (it reads with a 0.02 s timeout)
    HELLO_REPLY_WINDOW_S = 0.5  # a greeting this soon after a HELLO may be its reply
    REPEAT_WARNING_S = 60.0  # at the longest back-off, the reconnect warning at most this often

    def __init__(self, port: str, baud: int = 115200, *, ping_interval_s: float = 0.05, sync_pings: int = 8,
                 reconnect: bool = True, backoff_s: tuple = (0.05, 2.0), reply_timeout_s: float = 4.0,
                 clock_window: int = 200, serial_factory=None):
        if not port:
            raise ValueError("port: expected a serial device path")
        if ping_interval_s <= 0:
            raise ValueError(f"ping_interval_s: expected > 0, got {ping_interval_s!r}")
        self.port = str(port)
        self.baud = int(baud)
        self.ping_interval_s = float(ping_interval_s)
        self.sync_pings = int(sync_pings)
        self.reconnect = bool(reconnect)
        self.backoff_s = (float(backoff_s[0]), float(backoff_s[1]))
        self.reply_timeout_s = float(reply_timeout_s)
        self.serial_factory = serial_factory or _open_serial
        self.clock = ClockFit(clock_window)
        self.pulses = PulseLog()
        self.edges: deque = deque(maxlen=10000)
        self.version = ""
        self.rate_hz = 0.0
        self.reconnects = 0
        self.reboots = 0
        self.epoch_starts: list[int] = []  # global index of the first pulse of each started epoch
        self.box_lost_lines = 0
        self.bad_lines = 0
        self.error = ""
        self._want_running = False
        self._started_epoch = -1
        self._serial = None
        self._connected = threading.Event()
        self._hello = threading.Event()
        self._started = threading.Event()
        self._stopped = threading.Event()
        self._stop_thread = threading.Event()
        self._write_lock = threading.Lock()
        self._pings: dict = {}
        self._hello_conn = -1
        self.hello_interval_s = 0.25
        self._old_fits: dict = {}
        self._conn = 0
        self._start_lock = threading.Lock()
        self._start_sent = -1
        self._ping_token = 0
        self._epoch_pongs = 0
        self._thread = None
        self._hellos: deque = deque(maxlen=64)  # send times (monotonic s) of HELLOs on this connection
        self._answered = False  # the box answered on the current connection (HELLO reply or PONG)
        self._reopened = False  # the current connection is a reopen (not the one open() made)
        self._reopen_wait_s = 0.0  # wait before the next reopen: grows until the box answers again
        self._warned_wait_s = None  # back-off step of the last reconnect warning
        self._next_warning = 0.0
        self._suppressed = 0
        self._lost_lock = threading.Lock()

    # -- public -----------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port and check that a vfish trigger box answers ``HELLO``.

        Raises
        ------
        TriggerError
            One line: the port cannot be opened, or nothing answered in ``reply_timeout_s``.
        """
        self._connect_once(raise_errors=True)
        self._reopened = False
        self._reopen_wait_s = 0.0
        self._stop_thread.clear()
        self._thread = threading.Thread(target=self._run, name="trigger-box", daemon=True)
        self._thread.start()
        if not self._hello.wait(self.reply_timeout_s):
            self.close()
            raise TriggerError(f"trigger box {self.port}: no answer to HELLO within {self.reply_timeout_s:g} s "
                               "(wrong port or baud, or not a vfish trigger box?)")

    def start(self, rate_hz: float) -> None:
        """Set the pulse rate and start pulses; waits until the box confirms."""
        cmd = format_rate(rate_hz)
        self.rate_hz = float(rate_hz)
        self.pulses.period_us = 1e6 / self.rate_hz
        with self._start_lock:
            self._want_running = True
            self._started.clear()
            self._started_epoch = -1
            self._start_sent = -1
        if self._connected.is_set():
            self._send(cmd)
            self._maybe_start()
        wait = self.reply_timeout_s + self.sync_pings * self.ping_interval_s
        if not self._started.wait(wait):
            with self._start_lock:
                self._want_running = False  # nobody waits for it any more: the I/O thread must not start it
            why = self._start_failure()
            if self._connected.is_set():
                self._send("STOP")  # in case START got through and only its reply was lost
            raise TriggerError(f"trigger box {self.port}: START not confirmed within {wait:.3g} s ({why})")

    def _start_failure(self) -> str:
        """Why ``START`` was not confirmed, in a few words."""
        if not self._connected.is_set():
            return "the port is not connected"
        if self._epoch_pongs < self.sync_pings:
            return f"{self._epoch_pongs} of {self.sync_pings} clock round trips answered"
        return "START sent, no OK START"

    def stop(self, timeout_s: float | None = None) -> bool:
        """Stop pulses; waits up to ``timeout_s`` (default ``reply_timeout_s``) for the box to confirm.

        Returns True when the box confirmed (or the port is not connected: nothing to stop).
        """
        self._want_running = False
        self._stopped.clear()
        if not self._connected.is_set():
            return True
        self._send("STOP")
        return self._stopped.wait(self.reply_timeout_s if timeout_s is None else float(timeout_s))

    def close(self) -> None:
        """Stop pulses if running, end the I/O thread and close the port, in well under a second.

        Waits at most ``CLOSE_STOP_WAIT_S`` for ``OK STOP`` (a hung box is logged, not waited for), then
        ends the I/O thread (joined for at most ``2 * CLOSE_JOIN_S``) and closes the port.
        """
        if self._want_running and self._connected.is_set():
            wait = min(self.CLOSE_STOP_WAIT_S, self.reply_timeout_s)
            if not self.stop(timeout_s=wait):
                log.warning("trigger box %s: STOP not confirmed within %g s; closing the port anyway (the box may "
                            "still be pulsing)", self.port, wait)
        self._stop_thread.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(self.CLOSE_JOIN_S)
            if thread.is_alive():  # stuck in a read or write: closing the port ends it
                self._close_port()
                thread.join(self.CLOSE_JOIN_S)
        self._close_port()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def running(self) -> bool:
        """Pulses wanted and the current epoch started."""
        return self._want_running and self._started.is_set() and self._connected.is_set()

    def fit(self) -> FitResult:
        return self.clock.result

    def pulse_times(self, after_index: int = -1) -> list[tuple[int, int, bool, float]]:
        """Known pulses after ``after_index`` as ``(index, t_ns, reported, bound_ns)``, mapped with the current fit.

        Pulses of the current connection are mapped with the current fit; pulses of an earlier
        connection (whose box clock may have restarted) with the last fit of that connection.
        """
        out = []
        fit = self.clock.result
        for p in self.pulses.snapshot(after_index):
            f = fit if p.conn == self._conn else self._old_fits.get(p.conn)
            if f:
                out.append((p.index, f.to_ns(p.box_us), p.reported, f.bound_at(p.box_us)))
        return out

    def wait_for_pulse(self, t_ns: int, timeout_s: float) -> bool:
        """Wait until a pulse at or after host time ``t_ns`` is known, or the box is not running.

        Returns True when such a pulse is known.
        """
        deadline = time.monotonic() + timeout_s
        with self.pulses.cond:
            while True:
                last = self.pulses.pulses[-1] if self.pulses.pulses else None
                fit = self.clock.result
                if last is not None and last.conn == self._conn and fit and fit.to_ns(last.box_us) >= t_ns:
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or not self.running:
                    return False
                self.pulses.cond.wait(min(left, 0.05))

    def stats(self) -> dict:
        """Counts and the clock fit, for the node's stats."""
        return {
            "connected": self.connected,
            "epoch": self.pulses.epoch,
            "reconnects": self.reconnects,
            "reboots": self.reboots,
            "pulses_reported": self.pulses.reported,
            "missed_pulses": len(self.pulses.missed),
            "bad_intervals": len(self.pulses.bad_intervals),
            "box_lost_lines": self.box_lost_lines,
            "bad_lines": self.bad_lines,
            "clock": self.clock.result.as_dict(),
            "error": self.error,
        }

    # -- I/O thread --------------------------------------------------------------------------

    def _connect_once(self, raise_errors: bool) -> bool:
        try:
            self._serial = self.serial_factory(self.port, self.baud)
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass on posix) or OSError
            if raise_errors:
                raise TriggerError(f"trigger box {self.port}: cannot open ({_short(exc)})") from None
            return False
        self._new_clock()
        self._buffer = b""
        self._answered = False
        self._hellos.clear()
        self._connected.set()
        self._send_hello()
        self._send("STOP")
        if self.rate_hz > 0:
            self._send(format_rate(self.rate_hz))
        return True

    def _new_clock(self) -> None:
        """A new box clock (a new connection, or the box rebooted): keep the last fit for its pulses, start
        a new fit (with the last drift as its prior) and a new pulse epoch."""
        last = self.clock.result
        if last:
            self._old_fits[self._conn] = last
        self._conn += 1
        self.clock.reset(prior_slope=last.slope if last and last.n >= 20 else None)
        self.pulses.new_epoch()
        self._epoch_pongs = 0
        self._pings.clear()

    def _rebooted(self, why: str) -> None:
        """The box restarted under us (its clock and index began again): sync afresh and START again."""
        self.reboots += 1
        log.warning("trigger box %s: the box restarted (%s); syncing its clock again", self.port, why)
        with self._start_lock:
            self._started.clear()
            self._started_epoch = -1
            self._start_sent = -1
            self._new_clock()
            self._hello_conn = self._conn
            self._hellos.clear()
        with self.pulses.cond:
            self.pulses.cond.notify_all()

    def _close_port(self) -> None:
        self._connected.clear()
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except Exception as exc:  # closing a port that already went away: nothing left to do
                log.debug("trigger box %s: close: %s", self.port, _short(exc))

    def _run(self) -> None:
        next_ping = 0.0
        next_hello = time.monotonic() + self.hello_interval_s  # the connection has just sent one
        while not self._stop_thread.is_set():
            if not self._connected.is_set():
                if not self.reconnect:
                    return
                self._reconnect_loop()
                next_ping = 0.0
                next_hello = time.monotonic() + self.hello_interval_s
                continue
            now = time.monotonic()
            if self._hello_conn != self._conn:
                # a board that resets when the port opens (Arduino Uno) misses the first HELLO: ask again
                if now >= next_hello:
                    self._send_hello()
                    next_hello = now + self.hello_interval_s
            elif now >= next_ping:
                self._ping()
                next_ping = now + (self.ping_interval_s if self._epoch_pongs >= self.sync_pings else 0.005)
            try:
                s = self._serial
                data = s.read(max(1, s.in_waiting))
            except Exception as exc:  # the port went away (SerialException / OSError: EIO)
                self._lost(exc)
                continue
            t = time.monotonic_ns()
            if data:
                self._feed(data, t)

    def _lost(self, exc) -> None:
        if self._stop_thread.is_set():
            return
        with self._lost_lock:
            if not self._connected.is_set():
                return  # already handled (a read and a write can both fail on one loss)
            self._started.clear()
            self._close_port()
        if self._answered:
            log.warning("trigger box %s: port lost (%s); reconnecting", self.port, _short(exc))
        else:
            self._warn_failing(exc)
        with self.pulses.cond:
            self.pulses.cond.notify_all()

    def _warn_failing(self, exc) -> None:
        """A reopened port failed before the box answered: warn once per back-off step, then once a minute."""
        wait, now = self._reopen_wait_s, time.monotonic()
        if wait == self._warned_wait_s and now < self._next_warning:
            self._suppressed += 1
            log.debug("trigger box %s: port failed again (%s)", self.port, _short(exc))
            return
        more = f"; {self._suppressed} more failures since the last warning" if self._suppressed else ""
        log.warning("trigger box %s: port failed again before the box answered (%s); reopening in %.3g s%s",
                    self.port, _short(exc), wait, more)
        self._warned_wait_s, self._next_warning, self._suppressed = wait, now + self.REPEAT_WARNING_S, 0

    def _box_answered(self) -> None:
        """The box answered on the current connection: the back-off starts again from nothing."""
        if self._answered:
            return
        self._answered = True
        self._reopen_wait_s = 0.0
        self._warned_wait_s, self._suppressed = None, 0
        if self._reopened:
            self.reconnects += 1
            log.warning("trigger box %s: reconnected (epoch %d)", self.port, self.pulses.epoch)

    def _reconnect_loop(self) -> None:
        """Reopen the port, waiting the back-off first; it grows with every reopen until the box answers."""
        while not self._stop_thread.is_set():
            wait = self._reopen_wait_s
            if wait > 0 and self._stop_thread.wait(wait):
                return
            self._reopen_wait_s = min(max(2.0 * wait, self.backoff_s[0]), self.backoff_s[1])
            if self._connect_once(raise_errors=False):
                if self._stop_thread.is_set():  # close() ran meanwhile: it must not leave this port open
                    self._close_port()
                    return
                self._reopened = True
                log.debug("trigger box %s: port reopened (epoch %d); waiting for the box", self.port, self.pulses.epoch)
                return

    def _feed(self, data: bytes, t_ns: int) -> None:
        self._buffer += data
        *lines, self._buffer = self._buffer.split(b"\n")
        for raw in lines:
            line = raw.decode("ascii", "replace").strip()
            if not line:
                continue
            try:
                msg = parse_line(line)
            except ValueError as exc:
                self.bad_lines += 1
                log.warning("trigger box %s: %s", self.port, exc)
                continue
            self._dispatch(msg, t_ns)

    def _dispatch(self, msg: Message, t_ns: int) -> None:
        k, f = msg.kind, msg.fields
        if k == "P":
            if self._started.is_set():
                last = self.pulses.last()
                if last is not None and last.conn == self._conn and last.reported and (
                        int(f[1]) < last.box_us or self.pulses.base + int(f[0]) < last.index):
                    self._rebooted("its pulse index or clock went back")
                    return
                self.pulses.add(int(f[0]), int(f[1]), t_ns, self._conn)
        elif k == "PONG":
            sent = self._pings.pop(int(f[0]), None)
            if sent is not None:
                self._box_answered()
                self.clock.add(int(f[1]), sent, t_ns)
                self._epoch_pongs += 1
                self._maybe_start()
        elif k == "E":
            fit = self.clock.result
            box_us = int(f[2])
            self.edges.append(Edge(int(f[0]), int(f[1]), box_us, self.pulses.epoch, fit.to_ns(box_us) if fit else 0))
        elif k == "VFT":
            reply = self._hello_reply()
            if self._hello_conn == self._conn and not reply:
                self._rebooted("it said hello unasked")  # the firmware greets at boot, started or not
                return
            self._box_answered()
            self.version = " ".join(f)
            if f and f[0] != str(PROTOCOL_VERSION):
                self.error = f"protocol version {f[0]}, expected {PROTOCOL_VERSION}"
                log.error("trigger box %s: %s", self.port, self.error)
            self._hello_conn = self._conn
            self._hello.set()
        elif k == "OK" and f:
            if f[0] == "START":
                self._started_epoch = self.pulses.epoch
                self.epoch_starts.append(self.pulses.base)
                self._started.set()
                with self.pulses.cond:
                    self.pulses.cond.notify_all()
            elif f[0] == "STOP":
                self._stopped.set()
        elif k == "L":
            self.box_lost_lines += int(f[0])
        elif k == "ERR":
            self.error = " ".join(f)
            log.error("trigger box %s: %s", self.port, self.error)

    def _maybe_start(self) -> None:
        """Send START once per epoch, when pulses are wanted and the clock fit has its sync round trips.

        Every START begins a new pulse epoch (the box restarts its index at 0), so global indices continue.
        """
        with self._start_lock:
            if not (self._want_running and self._connected.is_set() and self._epoch_pongs >= self.sync_pings):
                return
            if self._start_sent == self._conn:
                return
            if self._started_epoch >= 0 or self.pulses.next_global > self.pulses.base:
                self.pulses.new_epoch()
            self._start_sent = self._conn
        self._send(format_rate(self.rate_hz))
        self._send("START")

    def _send_hello(self) -> None:
        self._hellos.append(time.monotonic())
        self._send("HELLO")

    def _hello_reply(self) -> bool:
        """Whether a greeting arriving now answers a ``HELLO`` sent on this connection (consumes that one).

        A ``HELLO`` counts for ``HELLO_REPLY_WINDOW_S``: one a booting board ignored is forgotten then.
        """
        now = time.monotonic()
        while self._hellos and now - self._hellos[0] > self.HELLO_REPLY_WINDOW_S:
            self._hellos.popleft()
        if self._hellos:
            self._hellos.popleft()
            return True
        return False

    def _ping(self) -> None:
        self._ping_token = (self._ping_token + 1) % 1_000_000
        if len(self._pings) > 64:  # unanswered pings (lost lines): forget the oldest
            self._pings.clear()
        self._pings[self._ping_token] = time.monotonic_ns()
        self._send(f"PING {self._ping_token}")

    def _send(self, line: str) -> None:
        with self._write_lock:
            s = self._serial
            if s is None:
                return
            try:
                s.write((line + "\n").encode("ascii"))
                return
            except Exception as exc:  # port gone while writing
                error = exc
        self._lost(error)

    _buffer = b""


def _short(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
