"""Refresh timing of the display: when the next refresh reaches the screen, when to latch for it, and
the refreshes that were missed.

Times are integer nanoseconds of ``time.monotonic_ns()`` (CLOCK_MONOTONIC, the rig's one clock).

- :class:`RefreshClock` knows the monitor's refresh instants. Headless they are a fixed grid at
  ``refresh_hz`` from the first call; in window mode, vsync paces the swaps, the period is measured
  from the swap intervals (started from the monitor's video mode) and the next refresh is the last
  swap plus whole periods. A picture reaches the screen at the first refresh at or after it was ready;
  every refresh between two pictures kept the old one and counts as missed (``round(interval /
  period) - 1`` for a swap interval longer than 1.5 periods).
- :class:`LatchTimer` measures the render time (latch -> finish) and gives the lead at which to latch
  before a refresh: its p99 over the last refreshes plus a margin it learns, larger after a refresh
  that was missed, shrinking back a little with every refresh that was not.

The display **latches late** (ARCHITECTURE.md, ``shown``): ``t_latch = t_next - lead``; at ``t_latch``
it takes the newest stimulus, draws and swaps, so the picture is as fresh as the render time allows.
"""

from __future__ import annotations

import bisect
import collections
import time

import numpy as np

#: an interval longer than this many periods counts as missed refreshes
MISS_FACTOR = 1.5
#: swap intervals kept to measure the monitor's period (window mode)
PERIOD_WINDOW = 120


class RefreshClock:
    """The monitor's refresh instants, a refresh counter and the missed refreshes.

    Parameters
    ----------
    refresh_hz : float
        The refresh rate (Hz, > 0): headless, the grid's; in window mode, the monitor's video mode,
        the start of the measured period.
    clock : callable, optional
        Returns the time in integer ns (default ``time.monotonic_ns``); tests pass a fake one.

    Attributes
    ----------
    refresh : int
        Refreshes counted so far, missed ones included.
    missed : int
        Refreshes missed so far (the previous picture stayed up).
    last_interval_ns : int or None
        The latest interval between two pictures reaching the screen.
    """

    def __init__(self, refresh_hz: float, clock=time.monotonic_ns):
        hz = float(refresh_hz)
        if not hz > 0:
            raise ValueError(f"refresh_hz must be positive, got {refresh_hz}")
        self.refresh_hz = hz
        self.nominal_ns = int(round(1e9 / hz))
        self._clock = clock
        self.reset()

    def reset(self) -> None:
        """Forget every count, the measured period and the schedule."""
        self.refresh = 0
        self.missed = 0
        self.last_interval_ns = None
        self.period_ns = self.nominal_ns
        self._intervals = collections.deque(maxlen=PERIOD_WINDOW)
        self._last_shown = None  # the refresh instant (ns) of the latest picture
        self._origin = None  # headless: the grid's instant 0

    def missed_in(self, interval_ns: int) -> int:
        """Refreshes missed in one interval between pictures: 0 up to 1.5 periods, else ``round(interval / period) - 1``."""
        if interval_ns <= MISS_FACTOR * self.period_ns:
            return 0
        return max(int(round(interval_ns / self.period_ns)) - 1, 1)

    def _count(self, t_ns: int) -> int:
        missed = 0
        if self._last_shown is not None:
            interval = t_ns - self._last_shown
            if interval < 0:
                raise ValueError(f"t_ns went backwards ({t_ns} after {self._last_shown})")
            self.last_interval_ns = interval
            missed = self.missed_in(interval)
        self._last_shown = t_ns
        self.missed += missed
        self.refresh += 1 + missed
        return missed

    # -- window mode: vsync paces the swaps

    def on_swap(self, t_ns: int) -> int:
        """Record a swap (window mode, vsync) at ``t_ns``; return the refreshes missed since the previous one.

        Intervals within 25 % of one period refine the measured period (their median), so a monitor
        whose real rate differs from its video mode's is paced and counted on its real rate.
        """
        t = int(t_ns)
        if self._last_shown is not None and t >= self._last_shown:
            interval = t - self._last_shown
            if abs(interval - self.period_ns) <= 0.25 * self.period_ns:
                self._intervals.append(interval)
                if len(self._intervals) >= 8:
                    self.period_ns = int(np.median(self._intervals))
        return self._count(t)

    # -- headless: a grid at refresh_hz

    def _grid_after(self, t_ns: int) -> int:
        """Headless: the first grid instant at or after ``t_ns``."""
        k = -(-(t_ns - self._origin) // self.period_ns)
        return self._origin + k * self.period_ns

    def on_shown(self, t_ns: int) -> int:
        """Record a picture ready at ``t_ns`` (headless, after the finish); it reaches the screen at
        ``t_ns`` itself when that is a refresh instant, the next one otherwise. Returns the refreshes
        missed since the previous picture."""
        return self._count(self._grid_after(int(t_ns)) if self._origin is not None else int(t_ns))

    # -- both

    def next_refresh(self, after_ns: int | None = None) -> int:
        """The first refresh instant strictly after ``after_ns`` (default now) and after the refresh
        the latest picture reached.

        Headless, the first call starts the grid one period from now. In window mode the instants
        follow the last swap by whole measured periods; before the first swap there is none known,
        and the answer is ``after_ns`` itself (draw at once).
        """
        now = self._clock() if after_ns is None else int(after_ns)
        if self.headless:
            if self._origin is None:
                self._origin = now + self.period_ns
                return self._origin
            return self._grid_after(max(now, self._last_shown or now) + 1)
        if self._last_shown is None:
            return now
        k = (now - self._last_shown) // self.period_ns + 1
        return self._last_shown + k * self.period_ns

    headless = False

    def stats(self) -> dict:
        """``refresh``, ``missed`` and the measured ``refresh_hz`` for the node's stats."""
        return {"refresh": self.refresh, "missed": self.missed, "refresh_hz": round(1e9 / self.period_ns, 3)}


class HeadlessClock(RefreshClock):
    """A :class:`RefreshClock` on a fixed grid at ``refresh_hz`` (no monitor: tests, CI, ``vfish sim``)."""

    headless = True


class LatchTimer:
    """Render times and the lead before a refresh at which the display latches the newest stimulus.

    Parameters
    ----------
    margin_ns : int
        The least margin added to the render p99 (ns, >= 0); the learned margin never falls below it.
    window : int
        Render times kept (the newest), for the p99.
    settle : int
        The time constant, in refreshes, at which the learned margin shrinks back to its floor: each
        refresh that was on time takes back ``1 / settle`` of the margin above the floor.

    Notes
    -----
    ``lead = p99(render) + margin``, at most one period. A missed refresh (the picture was ready after
    its refresh) adds what it was late by to the margin, at most a quarter period (a stall of the whole
    machine is not what a margin can absorb), and a stimulus that came after the wait the margin leaves
    past the latch adds an eighth of a period (:meth:`on_stimulus_missed`: it would be shown a whole
    refresh late, which is what the margin is there to spare); every good refresh takes back ``1 / settle`` of the
    margin above its floor. So the margin follows the rate of misses: with misses a fraction ``r`` of
    the refreshes, late by ``a`` on average, it settles near ``floor + settle * r * a``. (Taking it
    back only after ``settle`` good refreshes in a row let a busy machine's occasional miss hold the
    margin, and with it the lead, at a whole period for good.)
    """

    def __init__(self, margin_ns: int, window: int = 300, settle: int = 120):
        if int(margin_ns) < 0:
            raise ValueError(f"margin_ns must be >= 0, got {margin_ns}")
        self.floor_ns = int(margin_ns)
        self.margin_ns = int(margin_ns)
        self._renders = collections.deque(maxlen=int(window))
        self._sorted: list[int] = []  # the same renders in order, for the p99 at every refresh without a sort
        self._settle = max(1, int(settle))
        self._p99 = None

    def add(self, render_ns: int) -> None:
        """One render, latch to finish (ns)."""
        r = max(0, int(render_ns))
        if len(self._renders) == self._renders.maxlen:
            del self._sorted[bisect.bisect_left(self._sorted, self._renders[0])]
        self._renders.append(r)
        bisect.insort(self._sorted, r)
        self._p99 = None

    @property
    def p99_ns(self) -> int:
        """p99 of the renders kept (their maximum below 100 of them); 0 before the first."""
        if self._p99 is None:
            a, n = self._sorted, len(self._sorted)
            if n == 0:
                return 0
            if n < 100:
                self._p99 = a[-1]
            else:  # numpy's default (linear) percentile of the sorted renders
                pos = 0.99 * (n - 1)
                lo = int(pos)
                self._p99 = int(a[lo] + (a[min(lo + 1, n - 1)] - a[lo]) * (pos - lo))
        return self._p99

    def lead_ns(self, period_ns: int) -> int:
        """How long before a refresh to latch: render p99 plus the margin, at most ``period_ns``."""
        return min(int(period_ns), self.p99_ns + self.margin_ns)

    def on_stimulus_missed(self, period_ns: int) -> None:
        """The stimulus for a refresh did not come by the end of the wait after the latch (the margin):
        the margin grows by an eighth of a period, so the latch comes earlier and the wait after it is
        longer, as after a late render; the refreshes after give it back as they do."""
        self.margin_ns = min(int(period_ns), self.margin_ns + int(period_ns) // 8)

    def on_refresh(self, late_ns: int, period_ns: int) -> None:
        """Learn from one refresh: ``late_ns`` > 0 when the picture was ready that long after its refresh."""
        if late_ns > 0:
            self.margin_ns = min(int(period_ns), self.margin_ns + min(int(late_ns), int(period_ns) // 4))
            return
        self.margin_ns -= (self.margin_ns - self.floor_ns) // self._settle
