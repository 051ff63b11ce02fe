"""A simulated trigger box: the vfish trigger protocol on a pseudo-terminal, in a thread.

It speaks ``capture/firmware/PROTOCOL.md`` exactly as the firmware does, with faults to order: its clock
drifts (``drift_ppm``), pulses jitter around their schedule (``jitter_us``), chosen pulse reports are
lost on the way (``drop_pulses``: the pulse fires and the camera exposes, only its ``P`` line is not sent),
chosen pulses are missed by the camera (``miss_frames``: the camera takes no frame), and the port goes
away (``disconnect_at``: at those pulses' slots, before they fire, the pty is closed for ``disconnect_s``; the
box resets like an Arduino re-plugged, unless ``reset_on_disconnect`` is False, when it keeps pulsing unheard).

The host opens :attr:`SimTriggerBox.port`, a symlink that always points at the current pty (so a
reconnect finds the new one). The sim camera learns the true exposure instant of each pulse it sees from
:meth:`SimTriggerBox.next_exposure`; every fired pulse, with its truth, is in :attr:`SimTriggerBox.fired`.

Pulse indices in ``drop_pulses``, ``miss_frames`` and ``disconnect_at`` count every pulse fired since the
box was made (the *serial* number), across restarts; :attr:`PulseTruth.index` is the box's own index
(restarting at 0 on each ``START``).
"""

from __future__ import annotations

import os
import pty
import queue
import select
import tempfile
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FIRMWARE = "sim-1.0"


@dataclass(frozen=True)
class PulseTruth:
    """A pulse as it really happened.

    Attributes
    ----------
    serial : int
        Count of every pulse fired since the box was made (0, 1, ...).
    index : int
        The box's index (what it reports; restarts at 0 on START).
    t_ns : int
        True instant, CLOCK_MONOTONIC ns.
    box_us : int
        The box clock at that instant (what it reports).
    boot : int
        Box boot count (a reset starts a new clock).
    reported : bool
        Its ``P`` line was sent.
    seen : bool
        The camera exposed a frame on it.
    connected : bool
        The host's port existed when it fired.
    run : int
        How many STARTs came before it, minus one (0 for the first run).
    """

    serial: int
    index: int
    t_ns: int
    box_us: int
    boot: int
    reported: bool
    seen: bool
    connected: bool
    run: int = 0


class SimTriggerBox:
    """The simulated box; a context manager (``start()`` / ``close()``).

    Parameters
    ----------
    rate_hz : float
        Initial pulse rate (the host's ``RATE`` overrides it).
    drift_ppm : float
        Box clock rate error: positive runs fast (a 16 MHz ceramic resonator is within ~±2000 ppm).
    jitter_us : float
        Standard deviation of pulse instants around their schedule (µs).
    drop_pulses : iterable of int
        Serial numbers of pulses whose report is lost.
    miss_frames : iterable of int
        Serial numbers of pulses the camera misses.
    disconnect_at : iterable of int
        Serial numbers of pulses at whose slot the port goes away, before the pulse fires.
    disconnect_s : float
        How long the port stays away.
    reset_on_disconnect : bool
        The box resets (stops, index and clock restart) when the port goes away.
    boot_offset_us : int
        Box clock at construction (µs).
    seed : int
        Random seed of the jitter.
    """

    def __init__(self, rate_hz: float = 200.0, drift_ppm: float = 0.0, jitter_us: float = 0.0, *,
                 drop_pulses=(), miss_frames=(), disconnect_at=(), disconnect_s: float = 0.3,
                 reset_on_disconnect: bool = True, boot_offset_us: int = 1_000_000, seed: int = 0):
        if not 0 < rate_hz <= 10_000:
            raise ValueError(f"rate_hz: expected in (0, 10000], got {rate_hz!r}")
        if jitter_us < 0:
            raise ValueError(f"jitter_us: expected >= 0, got {jitter_us!r}")
        if abs(drift_ppm) >= 1e5:
            raise ValueError(f"drift_ppm: expected |drift| < 100000, got {drift_ppm!r}")
        if disconnect_s < 0:
            raise ValueError(f"disconnect_s: expected >= 0, got {disconnect_s!r}")
        self.rate_mhz = int(round(rate_hz * 1000))
        self.drift = float(drift_ppm) * 1e-6
        self.jitter_us = float(jitter_us)
        self.drop_pulses = set(int(i) for i in drop_pulses)
        self.miss_frames = set(int(i) for i in miss_frames)
        self.disconnect_at = set(int(i) for i in disconnect_at)
        self.disconnect_s = float(disconnect_s)
        self.reset_on_disconnect = bool(reset_on_disconnect)
        self.boot_offset_us = int(boot_offset_us)
        self.rng = np.random.default_rng(seed)
        self.fired: list[PulseTruth] = []
        self.disconnects: list[tuple[int, int]] = []  # (serial of the slot, t_ns)
        self.starts: list[int] = []  # host ns of each START
        self.reboots: list[int] = []  # serial of the next pulse at each reboot()
        self._pending_reboot = False
        self.commands: list[str] = []
        self._exposures: queue.Queue = queue.Queue()
        self._dir = Path(tempfile.mkdtemp(prefix="vfish-simbox-"))
        self.port = str(self._dir / "tty")
        self._master = self._slave = None
        self._stop = threading.Event()
        self._thread = None
        self._boot = -1
        self._serial = 0
        self._lock = threading.Lock()
        self._reboot()

    # -- clock and state ---------------------------------------------------------------------

    def _reboot(self) -> None:
        self._boot += 1
        self._t_boot_ns = time.monotonic_ns()
        self._running = False
        self._index = 0
        self._next_us = 0.0

    def box_us(self, t_ns: int) -> int:
        """The box clock (µs) at host time ``t_ns``."""
        return int(self.boot_offset_us + (t_ns - self._t_boot_ns) * (1.0 + self.drift) / 1000.0)

    def host_ns(self, box_us: float) -> int:
        """Host time (ns) at which the box clock shows ``box_us`` (inverse of :meth:`box_us`)."""
        return int(self._t_boot_ns + (box_us - self.boot_offset_us) * 1000.0 / (1.0 + self.drift))

    @property
    def period_us(self) -> float:
        return 1e9 / self.rate_mhz

    # -- public ------------------------------------------------------------------------------

    def start(self) -> "SimTriggerBox":
        """Create the pty and start the box's thread."""
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name="sim-triggerbox", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._close_pty()
        try:
            self._dir.rmdir()
        except OSError:
            pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def next_exposure(self, timeout: float | None = None) -> PulseTruth | None:
        """The next pulse the camera sees (blocks up to ``timeout`` s); None on timeout."""
        try:
            return self._exposures.get(timeout=timeout)
        except queue.Empty:
            return None

    def reboot(self) -> None:
        """Reset the box without the port going away (a watchdog or brown-out reset): it stops, its index
        and clock start again, and it greets the host as the firmware does at boot."""
        self._pending_reboot = True

    def edge(self, channel: int = 0, level: int = 1, t_ns: int | None = None) -> int:
        """Report an input edge (a photodiode seeing the display) at host time ``t_ns`` (now by default).

        Returns the box time reported (µs).
        """
        if channel not in (0, 1) or level not in (0, 1):
            raise ValueError(f"channel, level: expected 0 or 1, got {channel!r}, {level!r}")
        box = self.box_us(time.monotonic_ns() if t_ns is None else int(t_ns))
        self._write(f"E {channel} {level} {box}")
        return box

    def photodiode(self, level: int, t_shown_ns: int, panel_lag_ns: int = 0) -> int:
        """The photodiode on channel 0 sees a display's marker turn white (1) or black (0): the edge,
        ``panel_lag_ns`` after the picture's ``t.shown`` (the panel's own lag; ``[sim] panel_lag_ms``).

        Returns the box time reported (µs).
        """
        return self.edge(0, int(level), int(t_shown_ns) + int(panel_lag_ns))

    # -- pty ---------------------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = pty.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        link = self._dir / "tty.new"
        if link.is_symlink():
            link.unlink()
        link.symlink_to(os.ttyname(slave))
        os.replace(link, self.port)
        self._inbuf = b""

    def _close_pty(self) -> None:
        try:
            os.unlink(self.port)
        except FileNotFoundError:
            pass
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def _write(self, line: str) -> None:
        if self._master is None:
            return
        data = (line + "\n").encode("ascii")
        try:
            os.write(self._master, data)
        except OSError:  # nobody reading and the buffer is full: a real box loses the line
            pass

    # -- the box's loop ----------------------------------------------------------------------

    def _run(self) -> None:
        reconnect_at = None
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if self._pending_reboot:
                self._pending_reboot = False
                self.reboots.append(self._serial)
                self._reboot()
                self._write(f"VFT 1 {FIRMWARE}")
            if reconnect_at is not None and now >= reconnect_at:
                self._open_pty()
                reconnect_at = None
            due = self.host_ns(self._next_us) if self._running else None
            timeout = 0.05 if due is None else max(0.0, (due - now) / 1e9)
            if reconnect_at is not None:
                timeout = min(timeout, max(0.0, (reconnect_at - now) / 1e9))
            fds = [self._master] if self._master is not None else []
            if fds:
                ready, _, _ = select.select(fds, [], [], timeout)
                if ready:
                    self._read_commands()
            elif timeout > 0:
                self._stop.wait(timeout)
            if self._running and time.monotonic_ns() >= self.host_ns(self._next_us):
                if self._serial in self.disconnect_at and self._master is not None:
                    self.disconnect_at.discard(self._serial)
                    self.disconnects.append((self._serial, self.host_ns(self._next_us)))  # the slot's instant
                    self._close_pty()
                    reconnect_at = time.monotonic_ns() + int(self.disconnect_s * 1e9)
                    if self.reset_on_disconnect:
                        self._reboot()
                        continue
                self._fire()

    def _fire(self) -> None:
        """Fire the due pulse at its scheduled instant.

        The box's hardware timing is exact: the pulse (and the camera's exposure) happens at its scheduled
        box time, jittered by ``jitter_us``; when this thread wakes late, only the report is late, as a
        real box's serial line may be. So the truth never depends on how busy the test machine is.
        """
        box = int(round(self._next_us))
        t = self.host_ns(box)
        serial = self._serial
        connected = self._master is not None
        reported = connected and serial not in self.drop_pulses
        truth = PulseTruth(serial, self._index, t, box, self._boot, reported, serial not in self.miss_frames, connected,
                           len(self.starts) - 1)
        with self._lock:
            self.fired.append(truth)
        if truth.seen:
            self._exposures.put(truth)
        if reported:
            self._write(f"P {self._index} {box}")
        self._index += 1
        self._serial += 1
        # next slot on the box's fixed schedule, jittered (kept after this pulse: indices stay in time order)
        self._slot_us += self.period_us
        jitter = self.rng.normal(0.0, self.jitter_us) if self.jitter_us > 0 else 0.0
        self._next_us = max(self._slot_us + jitter, float(box) + 1.0)

    def _read_commands(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: the host side is not open (yet)
            self._stop.wait(0.01)
            return
        self._inbuf += data
        *lines, self._inbuf = self._inbuf.split(b"\n")
        for raw in lines:
            line = raw.decode("ascii", "replace").strip()
            if line:
                self.commands.append(line)
                self._command(line)

    def _command(self, line: str) -> None:
        parts = line.split()
        cmd, args = parts[0].upper(), parts[1:]
        now_us = self.box_us(time.monotonic_ns())
        if cmd == "HELLO":
            self._write(f"VFT 1 {FIRMWARE}")
        elif cmd == "PING" and len(args) == 1 and args[0].isdigit():
            self._write(f"PONG {args[0]} {now_us}")
        elif cmd == "RATE" and len(args) == 1 and args[0].isdigit() and 1 <= int(args[0]) <= 10_000_000:
            self.rate_mhz = int(args[0])
            self._write(f"OK RATE {self.rate_mhz} {int(round(self.period_us))}")
        elif cmd == "START":
            self._index = 0
            self._running = True
            self._slot_us = float(now_us) + self.period_us
            self._next_us = self._slot_us
            self.starts.append(time.monotonic_ns())
            self._write(f"OK START {now_us}")
        elif cmd == "STOP":
            n = self._index
            self._running = False
            self._write(f"OK STOP {n}")
        elif cmd == "STATUS":
            self._write(f"STATUS {int(self._running)} {self.rate_mhz} {self._index} {now_us} 0")
        else:
            self._write(f"ERR bad command {line[:40]}")
