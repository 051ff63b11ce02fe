"""What the page shows, gathered from the wire: node panels, the displays' virtual fish, the trial.

A :class:`ConsoleState` takes decoded message headers as they come (``stats.*``, ``stimulus.*``,
``shown.*``; the camera image is :mod:`console.draw`'s) and gives :meth:`ConsoleState.snapshot`, a
JSON-ready dict the page draws. No sockets here. Times are ``time.monotonic()`` seconds, given by the
caller so tests can choose them.

End-to-end latency is counted as the rig counts it: exposure → ``t.shown`` of the first ``shown`` that
descends from a camera frame (key (epoch, frame)); later refreshes of the same frame are repeats. The
console sees a lossy sample of ``shown`` (it takes the newest), which is enough for a plot.
"""

from __future__ import annotations

import collections
import math

import numpy as np

#: the seconds of history in the latency plots
HISTORY_S = 60
#: a node whose last stats are older than this many stats intervals is shown as down
DOWN_AFTER_INTERVALS = 3


def _percentiles(values) -> dict:
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=float)
    p50, p99 = np.percentile(a, [50, 99])
    return {"n": int(a.size), "p50": round(float(p50), 3), "p99": round(float(p99), 3)}


class SecondSeries:
    """Samples binned by whole second, the last :data:`HISTORY_S` seconds, as p50/p99 per second.

    A second's percentiles are computed once it is over, and kept: the page asks for the whole minute
    of every panel four times a second.
    """

    def __init__(self, seconds: int = HISTORY_S):
        self.seconds = int(seconds)
        self._bins: collections.OrderedDict[int, list] = collections.OrderedDict()
        self._done: dict[int, dict] = {}  # second -> its percentiles, for seconds that are over

    def add(self, now: float, value: float) -> None:
        second = int(math.floor(now))
        self._bins.setdefault(second, []).append(float(value))
        while self._bins and next(iter(self._bins)) <= second - self.seconds:
            old, _ = self._bins.popitem(last=False)
            self._done.pop(old, None)

    def _stats(self, second: int, values: list, now: float) -> dict:
        p = self._done.get(second)
        if p is None:
            p = {"n": 1, "p50": round(values[0], 3), "p99": round(values[0], 3)} if len(values) == 1 else _percentiles(values)
            if second < math.floor(now):
                self._done[second] = p
        return p

    def points(self, now: float) -> list:
        """``[[age_s, p50, p99], ...]`` oldest first, ``age_s`` ≤ 0 (seconds before ``now``)."""
        cutoff = math.floor(now) - self.seconds
        out = []
        for second, values in self._bins.items():
            if second <= cutoff:
                continue
            p = self._stats(second, values, now)
            out.append([round(second - now, 3), p["p50"], p["p99"]])
        return out

    def recent(self, now: float, seconds: float = 5.0) -> dict:
        values = [v for s, vs in self._bins.items() if s > now - seconds - 1 for v in vs]
        return _percentiles(values)


def display_name(topic: str) -> str:
    """The display a ``stimulus.NAME`` or ``shown.NAME`` topic belongs to (``main`` for a bare topic)."""
    kind, _, name = topic.partition(".")
    return name or "main"


class ConsoleState:
    """Everything but the camera image, updated from message headers.

    Parameters
    ----------
    nodes : sequence of str
        The nodes of the rig, in pipeline order (their panels, even before their first stats).
    displays : dict
        Display name -> (width_mm, height_mm) of its visible picture.
    stats_interval_s : float
        ``[rig] stats_interval_s``: a node silent for :data:`DOWN_AFTER_INTERVALS` of them is down.
    """

    def __init__(self, nodes, displays: dict, stats_interval_s: float = 1.0):
        self.nodes = list(nodes)
        self.displays = {name: {"width_mm": float(w), "height_mm": float(h)} for name, (w, h) in displays.items()}
        self.interval = float(stats_interval_s)
        self.stats: dict[str, dict] = {}
        self.seen: dict[str, float] = {}
        self.node_latency: dict[str, SecondSeries] = {}
        self.end_to_end: dict[str, SecondSeries] = {}
        self.fish: dict[str, dict] = {}
        self._last_frame: dict[str, tuple] = {}
        self.trial: dict | None = None
        self.answers: collections.deque = collections.deque(maxlen=20)

    # -- input ---------------------------------------------------------------------------------

    def on_stats(self, header: dict, now: float) -> None:
        name = header.get("name", "")
        if name not in self.nodes:
            self.nodes.append(name)
        self.stats[name] = header
        self.seen[name] = now
        lat = (header.get("figures") or {}).get("latency_ms") or {}
        if lat.get("n"):
            self.node_latency.setdefault(name, SecondSeries()).add(now, lat["p50"])
        if name in ("trials", "trial"):
            self.trial = dict(header.get("figures") or {})

    def on_stimulus(self, topic: str, header: dict, now: float) -> None:
        name = display_name(topic)
        self.displays.setdefault(name, {"width_mm": 0.0, "height_mm": 0.0})
        self.fish[name] = {
            "x_mm": header.get("x_mm"), "y_mm": header.get("y_mm"), "depth_mm": header.get("depth_mm"),
            "heading": header.get("heading"), "behaviour": header.get("behaviour"),
            "blank": bool(header.get("blank", False)), "frame": header.get("frame"), "at": now,
        }

    def on_shown(self, topic: str, header: dict, now: float) -> float | None:
        """Count a ``shown``; returns its end-to-end latency (ms) when it is the first of its frame."""
        name = display_name(topic)
        t = header.get("t") or {}
        key = (header.get("epoch"), header.get("frame"))
        if "exposure" not in t or "shown" not in t or self._last_frame.get(name) == key:
            return None
        self._last_frame[name] = key
        ms = (t["shown"] - t["exposure"]) / 1e6
        self.end_to_end.setdefault(name, SecondSeries()).add(now, ms)
        return ms

    def on_answer(self, answer: dict) -> None:
        self.answers.append(answer)

    # -- output --------------------------------------------------------------------------------

    def node_panel(self, name: str, now: float) -> dict:
        s = self.stats.get(name)
        if s is None:
            return {"name": name, "state": "down", "seen": False}
        counts, figures, rates = s.get("counts", {}), s.get("figures", {}), s.get("rates", {})
        up = now - self.seen.get(name, -1e9) < DOWN_AFTER_INTERVALS * self.interval
        lat = figures.get("latency_ms") or {}
        rate = rates.get("processed_hz", 0.0) or rates.get("published_hz", 0.0)
        extra = {k: v for k, v in figures.items() if k != "latency_ms" and isinstance(v, (int, float, str, bool))}
        return {
            "name": name, "state": "up" if up else "down", "seen": True, "pid": s.get("pid"),
            "rate_hz": rate, "rates": rates,
            "skipped": counts.get("skipped", 0), "errors": counts.get("errors", 0) + counts.get("errors_wire", 0),
            "p50_ms": lat.get("p50") if lat.get("n") else None, "p99_ms": lat.get("p99") if lat.get("n") else None,
            "history": self.node_latency[name].points(now) if name in self.node_latency else [],
            "figures": extra,
        }

    def snapshot(self, now: float) -> dict:
        """The page's view: ``nodes`` (panels), ``end_to_end`` (per display), ``displays`` (each with its
        virtual fish), ``trial`` (or None), ``answers`` (the latest command answers, newest last)."""
        e2e = {name: {"recent": series.recent(now), "history": series.points(now)} for name, series in self.end_to_end.items()}
        displays = {}
        for name, screen in self.displays.items():
            fish = self.fish.get(name)
            displays[name] = {**screen, "fish": None if fish is None else {**fish, "age_s": round(now - fish["at"], 3)}}
        return {
            "nodes": [self.node_panel(n, now) for n in self.nodes],
            "end_to_end": e2e,
            "displays": displays,
            "trial": self.trial_view(),
            "answers": list(self.answers),
        }

    def trial_view(self) -> dict | None:
        """The trial's phase, time left, time in each zone and preference index, from the trials node's
        stats figures (None when no trial runs)."""
        f = self.trial
        if not f or not f.get("phase"):
            return None
        keys = ("trial", "phase", "time_left_s", "phase_time_left_s", "time_in_zone_s", "preference_index", "protocol")
        return {k: f[k] for k in keys if k in f}
