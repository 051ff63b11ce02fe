"""Refresh timing of the display: pacing headless, and missed refreshes from swap timestamps.

Times are integer nanoseconds of ``time.monotonic_ns()`` (CLOCK_MONOTONIC, the rig's one clock).

- Window mode, vsync on: the swap itself paces the loop. Feed every swap's timestamp to
  :meth:`RefreshClock.on_swap`; an interval longer than 1.5 refresh periods means refreshes were
  missed (the previous picture stayed up), ``round(interval / period) - 1`` of them.
- Headless: :meth:`RefreshClock.wait` sleeps until the next refresh instant of a clock at
  ``refresh_hz``, as a monitor would; when the caller comes back too late for one or more instants,
  they count as missed and the schedule moves on (it never bursts to catch up).
"""

from __future__ import annotations

import time

#: an interval longer than this many periods counts as missed refreshes
MISS_FACTOR = 1.5


class RefreshClock:
    """A refresh counter at ``refresh_hz`` that paces headless loops and counts missed refreshes.

    Parameters
    ----------
    refresh_hz : float
        The monitor's refresh rate (Hz, > 0).
    clock : callable, optional
        Returns the time in integer ns (default ``time.monotonic_ns``); tests pass a fake one.
    sleep : callable, optional
        Sleeps for a float number of seconds (default ``time.sleep``).

    Attributes
    ----------
    refresh : int
        Refreshes counted so far (swaps in window mode, ticks headless), missed ones included.
    missed : int
        Refreshes missed so far.
    last_interval_ns : int or None
        The latest interval between swaps (window mode) or between refresh instants used (headless).
    """

    def __init__(self, refresh_hz: float, clock=time.monotonic_ns, sleep=time.sleep):
        hz = float(refresh_hz)
        if not hz > 0:
            raise ValueError(f"refresh_hz must be positive, got {refresh_hz}")
        self.refresh_hz = hz
        self.period_ns = int(round(1e9 / hz))
        self._clock = clock
        self._sleep = sleep
        self.reset()

    def reset(self) -> None:
        """Forget every count and the schedule; the next call starts afresh."""
        self.refresh = 0
        self.missed = 0
        self.last_interval_ns = None
        self._last_swap = None
        self._next = None

    def missed_in(self, interval_ns: int) -> int:
        """Refreshes missed in one swap interval: 0 up to 1.5 periods, else ``round(interval / period) - 1``."""
        if interval_ns <= MISS_FACTOR * self.period_ns:
            return 0
        return max(int(round(interval_ns / self.period_ns)) - 1, 1)

    def on_swap(self, t_ns: int) -> int:
        """Record a swap (window mode) at ``t_ns``; return the refreshes missed since the previous swap."""
        t = int(t_ns)
        missed = 0
        if self._last_swap is not None:
            interval = t - self._last_swap
            if interval < 0:
                raise ValueError(f"t_ns went backwards ({t} after {self._last_swap})")
            self.last_interval_ns = interval
            missed = self.missed_in(interval)
        self._last_swap = t
        self.missed += missed
        self.refresh += 1 + missed
        return missed

    def wait(self) -> int:
        """Headless pacing: sleep until the next refresh instant and return it (ns).

        The first call starts the schedule at the current time. An instant may be used up to half a
        period late (returned at once); instants missed by more than that are counted as missed and
        skipped, never caught up in a burst.
        """
        now = self._clock()
        if self._next is None:
            self._next = now
        missed = 0
        late = now - self.period_ns // 2 - self._next
        if late > 0:
            missed = -(-late // self.period_ns)  # ceil: instants more than half a period gone
            self._next += missed * self.period_ns
        delay = self._next - now
        if delay > 0:
            self._sleep(delay / 1e9)
        tick = self._next
        if self._last_swap is not None:
            self.last_interval_ns = tick - self._last_swap
        self._last_swap = tick
        self._next = tick + self.period_ns
        self.missed += missed
        self.refresh += 1 + missed
        return tick

    def stats(self) -> dict:
        """``refresh``, ``missed`` and ``refresh_hz`` for the ``shown`` message and node stats."""
        return {"refresh": self.refresh, "missed": self.missed, "refresh_hz": self.refresh_hz}
