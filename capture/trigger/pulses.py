"""The log of the pulses the box reported: a gap in the indices is a missed pulse, its box time
interpolated from its neighbours and flagged."""

from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

#: every module of the package logs as ``capture.trigger``
log = logging.getLogger("capture.trigger")


@dataclass
class Pulse:
    """One trigger pulse.

    Attributes
    ----------
    index : int
        Global pulse index: the box's index plus the base of its epoch (never repeats across reconnects).
    box_us : int
        The box's clock at the pulse (interpolated for a missed report).
    epoch : int
        Connection the pulse belongs to (0, 1, ...).
    reported : bool
        False for a pulse whose report was lost (inferred from an index gap).
    t_arrival_ns : int
        When its report reached the host (0 when inferred).
    conn : int
        Connection (serial port session) it was reported on: its box clock is mapped by that
        connection's clock fit.
    """

    index: int
    box_us: int
    epoch: int
    reported: bool = True
    t_arrival_ns: int = 0
    conn: int = 0


class PulseLog:
    """Thread-safe log of the pulses of all epochs, in index order, with missed reports filled in.

    Parameters
    ----------
    period_us : float
        Nominal pulse period in box µs (for interval checks).
    keep : int
        Pulses kept for pairing (older ones are forgotten; counts stay).
    interval_tolerance : float
        A reported interval differing from the nominal one by more than this fraction is logged.
    """

    def __init__(self, period_us: float = 0.0, keep: int = 20000, interval_tolerance: float = 0.25):
        self.period_us = float(period_us)
        self.keep = int(keep)
        self.interval_tolerance = float(interval_tolerance)
        self.pulses: deque = deque(maxlen=self.keep)
        self.missed: list[int] = []  # global indices whose report never arrived
        self.bad_intervals: list[tuple[int, float]] = []  # (global index, interval µs)
        self.epoch = -1
        self.base = 0  # global index of box index 0 in the current epoch
        self.next_global = 0
        self.reported = 0
        self.cond = threading.Condition()

    def new_epoch(self) -> int:
        """Start a new epoch: box indices restart at 0 and continue the global count."""
        with self.cond:
            self.epoch += 1
            self.base = self.next_global
            self.cond.notify_all()
            return self.epoch

    def add(self, box_index: int, box_us: int, t_arrival_ns: int, conn: int = 0) -> list[int]:
        """Log a reported pulse; returns the global indices of reports found missing before it."""
        with self.cond:
            g = self.base + int(box_index)
            last = self.pulses[-1] if self.pulses and self.pulses[-1].epoch == self.epoch else None
            missing: list[int] = []
            if g < self.next_global:
                log.warning("trigger box: pulse %d reported out of order (expected %d), ignored", g, self.next_global)
                return missing
            if last is not None and g > last.index + 1:
                n = g - last.index
                anchor = self._anchor_us(box_index=int(box_index), box_us=int(box_us))
                for k in range(1, n):
                    if anchor is not None:  # on the box's schedule: robust to one late neighbour
                        bt = int(round(anchor + (last.index + k - self.base) * self.period_us))
                    else:
                        bt = int(round(last.box_us + (box_us - last.box_us) * k / n))
                    self.pulses.append(Pulse(last.index + k, bt, self.epoch, reported=False, conn=conn))
                    missing.append(last.index + k)
                self.missed.extend(missing)
            elif last is None and g > self.base:
                missing = list(range(self.base, g))  # the first reports of this epoch were lost; times unknown
                self.missed.extend(missing)
            if last is not None and self.period_us > 0:
                interval = (box_us - last.box_us) / (g - last.index)
                if abs(interval - self.period_us) > self.interval_tolerance * self.period_us:
                    self.bad_intervals.append((g, float(interval)))
            self.pulses.append(Pulse(g, int(box_us), self.epoch, True, int(t_arrival_ns), int(conn)))
            self.next_global = g + 1
            self.reported += 1
            self.cond.notify_all()
            return missing

    def _anchor_us(self, box_index: int, box_us: int, n: int = 15) -> float | None:
        """Box time of index 0 of this epoch on the box's fixed schedule (``t_k = anchor + k * period``).

        The median over the newest reported pulses of this epoch (and the one just reported), so one late
        pulse does not move it; None without a nominal period or with fewer than 3 pulses.
        """
        if self.period_us <= 0:
            return None
        values = [box_us - box_index * self.period_us]
        for p in reversed(self.pulses):
            if p.epoch != self.epoch or len(values) > n:
                break
            if p.reported:
                values.append(p.box_us - (p.index - self.base) * self.period_us)
        return float(np.median(values)) if len(values) >= 3 else None

    def snapshot(self, after_index: int = -1, limit: int = 1024) -> list[Pulse]:
        """The pulses with a global index above ``after_index``, oldest first; at most the newest ``limit``.

        Walks back from the newest pulse, so the usual call (a few pulses since the last pairing) is cheap.
        """
        out = []
        with self.cond:
            for p in reversed(self.pulses):
                if p.index <= after_index or len(out) >= limit:
                    break
                out.append(p)
        out.reverse()
        return out

    def last(self) -> Pulse | None:
        with self.cond:
            return self.pulses[-1] if self.pulses else None


# ----------------------------------------------------------------------------------------------
# pairing
