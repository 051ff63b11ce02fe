"""Association time: per phase and zone, how long the live fish's head was where (ARCHITECTURE.md, Trials).

Input is one sample per camera frame: its exposure time (s from the trial's start) and the head point
in tank mm (NaN where the fish was not tracked). Each frame stands for the time until the next frame
(or the phase's end), at most :func:`max_gap_s` (a longer gap, frames dropped or skipped, is untracked
beyond that), so dropped frames do not bias the times: a short gap in the tracking (up to 0.5 s, in
which the fish swims about a body length at most) is bridged by the frame before it. Per phase and zone:

- ``time_in_zone_s``: the time of the frames whose head is in the zone;
- ``entries``: how often the head came into the zone: a frame inside after a tracked frame outside, or
  the phase's first tracked frame inside (an untracked stretch does not end a visit);
- ``first_entry_s``: from the phase's start to its first entry (empty: none);
- ``distance_mm``: the path the head swam (between consecutive tracked frames), ``mean_speed_mm_s`` that
  over the tracked time; ``untracked_s``: the phase's time without a tracked head (lost, skipped or
  never seen frames); these three are the phase's, repeated on its rows;
- ``preference_index`` = (t_A - t_B) / (t_A + t_B), t_A the time in the zones of the displays that
  show stimulus A in the phase (by stimulus, not side); empty where the phase does not show both or the
  fish visited neither.

Sums of times and distances are exact (``math.fsum``, correctly rounded), so that :class:`PhaseTally`,
which scores a running phase frame by frame in constant memory and time, gives the same figures to the
last bit as :func:`score_phase` over all its frames.
"""

from __future__ import annotations

import math

import numpy as np

from trials.zones import Zone, membership

#: the columns of trials.csv (ARCHITECTURE.md, Files: Trials)
COLUMNS = ("trial", "phase", "zone", "display", "stimulus", "time_in_zone_s", "entries", "first_entry_s", "distance_mm",
           "mean_speed_mm_s", "preference_index", "untracked_s")


def score_phase(t_s, head_mm, period_s: float, phase, zones: list[Zone], pair=(), trial: int = 1) -> list[dict]:
    """The rows of trials.csv for one phase.

    Parameters
    ----------
    t_s : array (n,)
        Exposure times (s from the trial's start) of the frames, in order.
    head_mm : array (n, 2)
        Head points in tank mm, NaN where untracked.
    period_s : float
        The camera's frame period (s).
    phase : trials.protocol.PhaseRun
        Its times select the frames (t0 <= t < t1); its ``show`` names each zone's stimulus.
    zones : list of Zone
    pair : (A, B)
        The stimuli of the preference index.
    """
    t = np.asarray(t_s, float)
    head = np.asarray(head_mm, float).reshape(-1, 2)
    sel = (t >= phase.t0) & (t < phase.t1)
    t, head = t[sel], head[sel]
    weight = frame_weights(t, phase.t1, period_s)
    found = np.all(np.isfinite(head), axis=1)
    inside = membership(zones, head)
    tracked_s = math.fsum(weight[found])
    untracked = max(0.0, phase.seconds - tracked_s)
    d = np.diff(head[found], axis=0)
    distance = math.fsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]))
    speed = distance / tracked_s if tracked_s > 0 else 0.0
    rows = []
    for j, z in enumerate(zones):
        zin = inside[found, j]
        before = np.r_[False, zin[:-1]]
        entries_at = np.flatnonzero(zin & ~before)
        time_in = math.fsum(weight[found][zin])
        first = float(t[found][entries_at[0]] - phase.t0) if len(entries_at) else None
        rows.append(_row(trial, phase, z, time_in, len(entries_at), first, distance, speed, untracked))
    return _with_index(rows, pair)


def _row(trial, phase, zone, time_in, entries, first, distance, speed, untracked) -> dict:
    return {"trial": trial, "phase": phase.name, "zone": zone.name, "display": zone.display,
            "stimulus": phase.show.get(zone.display, "") if zone.display else "", "time_in_zone_s": time_in,
            "entries": entries, "first_entry_s": first, "distance_mm": distance, "mean_speed_mm_s": speed,
            "untracked_s": untracked}


def _with_index(rows, pair) -> list[dict]:
    pi = preference_index(rows, pair)
    for r in rows:
        r["preference_index"] = pi
    return rows


def max_gap_s(period_s: float) -> float:
    """The longest time one frame stands for: 4 camera periods, at least 0.5 s."""
    return max(4.0 * period_s, 0.5)


def frame_weights(t_s, t_end: float, period_s: float) -> np.ndarray:
    """The time (s) each frame stands for: until the next frame (the last: until ``t_end``, at most one
    period), at most :func:`max_gap_s`."""
    t = np.asarray(t_s, float)
    if t.size == 0:
        return np.zeros(0)
    nxt = np.r_[t[1:], min(t_end, t[-1] + period_s)]
    return np.clip(nxt - t, 0.0, max_gap_s(period_s))


def preference_index(rows: list[dict], pair) -> float | None:
    """(t_A - t_B) / (t_A + t_B) over a phase's rows (by stimulus), or None (see the module docstring)."""
    if len(pair) != 2:
        return None
    a, b = pair
    shown = {r["stimulus"] for r in rows if r["display"]}
    if a not in shown or b not in shown:
        return None
    ta = sum(r["time_in_zone_s"] for r in rows if r["display"] and r["stimulus"] == a)
    tb = sum(r["time_in_zone_s"] for r in rows if r["display"] and r["stimulus"] == b)
    return (ta - tb) / (ta + tb) if ta + tb > 0 else None


def score_trial(t_s, head_mm, period_s: float, phases, zones, pair=(), trial: int = 1) -> list[dict]:
    """:func:`score_phase` for every phase of a trial, in order."""
    return [row for p in phases for row in score_phase(t_s, head_mm, period_s, p, zones, pair, trial)]


class ExactSum:
    """A running sum of floats kept exactly (Shewchuk's non-overlapping partials, a few floats whatever
    the count): :meth:`value` is ``math.fsum`` of every value added."""

    __slots__ = ("partials",)

    def __init__(self):
        self.partials: list[float] = []

    def add(self, x: float) -> None:
        partials, i = self.partials, 0
        for y in partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                partials[i] = lo
                i += 1
            x = hi
        partials[i:] = [x]

    def value(self, extra: float = 0.0) -> float:
        """The correctly rounded sum, with ``extra`` added (not kept)."""
        return math.fsum(self.partials + [extra])


class PhaseTally:
    """One phase's figures as its frames come, by :func:`score_phase`'s rule, in constant memory: feed
    it the frames with ``phase.t0 <= t < phase.t1`` in order (:meth:`add`); :meth:`rows` equals
    ``score_phase`` over the frames so far. A frame's weight waits for the next frame (the newest
    stands until the phase's end, at most one period)."""

    def __init__(self, phase, zones: list[Zone], period_s: float):
        self.phase, self.zones, self.period_s = phase, zones, float(period_s)
        self.gap = max_gap_s(period_s)
        self.tracked = ExactSum()
        self.distance = ExactSum()
        self.time_in = [ExactSum() for _ in zones]
        self.entries = [0] * len(zones)
        self.first: list[float | None] = [None] * len(zones)
        self.frames = 0
        self._last_t = None  # the newest frame: its time and zones (None: untracked), its weight not yet known
        self._last_in = None
        self._head = None  # the newest tracked frame: its head and zones
        self._head_in = None

    def add(self, t: float, head, inside) -> None:
        """A frame at ``t`` (s): ``head`` (x, y) tank mm and ``inside`` its zones (bools, as
        :func:`trials.zones.membership`), or both None where the fish was not tracked."""
        if self._last_t is not None:
            self._weigh(min(max(t - self._last_t, 0.0), self.gap))
        self.frames += 1
        if inside is not None:
            if self._head is not None:
                dx, dy = head[0] - self._head[0], head[1] - self._head[1]
                self.distance.add(math.sqrt(dx * dx + dy * dy))
            before = self._head_in
            for j, zin in enumerate(inside):
                if zin and not (before is not None and before[j]):
                    self.entries[j] += 1
                    if self.first[j] is None:
                        self.first[j] = t - self.phase.t0
            self._head, self._head_in = head, inside
        self._last_t, self._last_in = t, inside

    def _weigh(self, w: float) -> None:
        if self._last_in is None:
            return
        self.tracked.add(w)
        for j, zin in enumerate(self._last_in):
            if zin:
                self.time_in[j].add(w)

    def rows(self, pair=(), trial: int = 1) -> list[dict]:
        """The phase's rows of trials.csv so far."""
        w = 0.0  # the newest frame's weight, until the phase's end (at most one period)
        if self._last_t is not None and self._last_in is not None:
            w = min(max(min(self.phase.t1, self._last_t + self.period_s) - self._last_t, 0.0), self.gap)
        tracked_s = self.tracked.value(w)
        untracked = max(0.0, self.phase.seconds - tracked_s)
        distance = self.distance.value()
        speed = distance / tracked_s if tracked_s > 0 else 0.0
        rows = []
        for j, z in enumerate(self.zones):
            time_in = self.time_in[j].value(w if self._last_in is not None and self._last_in[j] else 0.0)
            rows.append(_row(trial, self.phase, z, time_in, self.entries[j], self.first[j], distance, speed, untracked))
        return _with_index(rows, pair)


def format_row(row: dict) -> dict:
    """A row as trials.csv writes it: seconds and mm to 4 decimals, the index to 4, None empty."""
    out = {}
    for k in COLUMNS:
        v = row.get(k)
        if v is None:
            out[k] = ""
        elif isinstance(v, float):
            out[k] = f"{v:.4f}"
        else:
            out[k] = v
    return out
