"""What ``summary.json`` says, so that a biologist can read it: when the run was (wall clock, ISO 8601),
how its monotonic times convert, whether it went well, and each figure with the span it covers.

- ``status``: ``"ok"``, or one line saying what failed (``"failed: node tracker exited with status 1
  while starting: ..."``), or ``"no frames: ..."`` for a run stopped before its first camera frame.
- ``started`` / ``ended``: local wall-clock time with its UTC offset, to the millisecond.
- ``clock``: every ``*_ns`` time in the session's CSVs is CLOCK_MONOTONIC (ns since boot);
  ``wall_ns = t_ns + clock.offset_ns`` gives nanoseconds since 1970-01-01 UTC.
- ``latency_ms``: over the whole run, one sample per camera frame (``latency_ms_span`` says so), and, per node in
  ``stages``, ``latency_ms_last_5s``: the node's own figure from its last stats message (its last 5 s
  only, the figure ``vfish status`` shows live).
- Milliseconds to 0.01, seconds to 0.001, rates to 0.1.

:class:`LatencySeries` keeps each stage's latency against the exposure time of its frame, for the
report's plots over time (:mod:`rig.report`).
"""

from __future__ import annotations

import collections
import datetime as dt
import time

from rig.latency import STAGE_PAIRS

#: samples kept per stage for the plots over time (the newest; ~10 h at 200 fps would be 7 M)
SERIES_MAXLEN = 1_000_000
#: the span of the figures a node reports in its stats (rig.node.LatencyWindow)
STATS_WINDOW_S = 5


class Clock:
    """The two clocks read together at the start of a run: the wall clock and CLOCK_MONOTONIC."""

    def __init__(self):
        self.monotonic_ns = time.monotonic_ns()
        self.wall_ns = time.time_ns()

    @property
    def offset_ns(self) -> int:
        """Add to a monotonic time (ns) to get wall-clock ns since 1970-01-01 UTC."""
        return self.wall_ns - self.monotonic_ns

    def iso(self, monotonic_ns: int | None = None) -> str:
        """The wall-clock time of ``monotonic_ns`` (default: now), ISO 8601 with the local UTC offset."""
        mono = time.monotonic_ns() if monotonic_ns is None else monotonic_ns
        return iso_time(mono + self.offset_ns)


def iso_time(wall_ns: int) -> str:
    return dt.datetime.fromtimestamp(wall_ns / 1e9).astimezone().isoformat(timespec="milliseconds")


class LatencySeries:
    """Per stage (``capture``, ``tracker``, ``animator``, ``display``, ``end_to_end``): (exposure time ns,
    latency ms) of the first message of each camera frame, as :class:`rig.latency.ChainLatency` counts
    them, for plots over time. Frames are keyed on (epoch, frame)."""

    def __init__(self, end_stage: str = "shown", maxlen: int = SERIES_MAXLEN):
        self.end_stage = end_stage
        self.samples = {name: collections.deque(maxlen=maxlen) for name in (*STAGE_PAIRS, "end_to_end")}
        self._last = {name: (-1 << 62, -1 << 62) for name in self.samples}

    def add(self, t: dict, frame: int, epoch: int = 0) -> None:
        exposure = t.get("exposure")
        if exposure is None:
            return
        key = (epoch, frame)
        pairs = [*STAGE_PAIRS.items(), ("end_to_end", ("exposure", self.end_stage))]
        for stage, (a, b) in pairs:
            if a in t and b in t and key > self._last[stage]:
                self._last[stage] = key
                self.samples[stage].append((exposure, (t[b] - t[a]) / 1e6))


def _round(value, digits):
    return round(value, digits) if isinstance(value, float) else value


def rounded_figure(figure: dict, digits: int = 2) -> dict:
    """A latency figure (``n``, ``p50`` ... ``max``, ms) rounded to ``digits`` decimals."""
    return {k: (_round(v, digits) if k != "n" else v) for k, v in figure.items()}


def run_status(failed_node: str | None = None, reason: str = "", stop_failures: dict | None = None, error: BaseException | None = None,
               frames: int = 0) -> str:
    """``ok``, or one line saying what went wrong, in the words the command line prints."""
    if failed_node:
        return f"failed: node {failed_node} failed: {reason or 'no output'}"
    if error is not None and not isinstance(error, KeyboardInterrupt):
        return f"failed: {error}"
    if stop_failures:
        return "failed: " + "; ".join(f"node {n} " + ("had to be killed: it did not stop within 2 s of SIGTERM" if code == -9
                                                        else f"did not stop cleanly (status {code})")
                                      for n, code in stop_failures.items())
    if frames == 0:
        return "no frames: the run stopped before its first camera frame"
    return "ok"


def readable(summary: dict, clock: Clock, status: str, frames: int, ended_ns: int | None = None) -> dict:
    """``summary`` (what :func:`rig.run_summary.finish` gathered) with the wall clock, the clock offset,
    the status and each figure's span; numbers rounded. Keys of the old summary stay where they were."""
    ended_ns = time.monotonic_ns() if ended_ns is None else ended_ns
    out = {"status": status, "started": clock.iso(clock.monotonic_ns), "ended": clock.iso(ended_ns),
           "clock": {"offset_ns": clock.offset_ns, "monotonic_ns_at_start": clock.monotonic_ns,
                     "how": "every *_ns time in this folder is CLOCK_MONOTONIC; wall-clock ns since 1970-01-01 UTC = t_ns + offset_ns"},
           "frames": frames}
    for key, value in summary.items():
        if key == "latency_ms":
            out["latency_ms_span"] = "the whole run: one sample per camera frame and stage (n of them)"
            out[key] = {name: rounded_figure(f) for name, f in value.items()}
        elif key == "stages":
            out[key] = {name: _readable_stage(stage) for name, stage in value.items()}
        elif key in ("duration_s",):
            out[key] = _round(float(value), 3)
        elif key == "camera_fps_achieved":
            out[key] = _round(float(value), 1)
        else:
            out[key] = value
    return out


def _readable_stage(stage: dict) -> dict:
    stage = dict(stage)
    figures = dict(stage.get("figures", {}))
    last = figures.pop("latency_ms", None)
    stage["figures"] = figures
    if last is not None:
        stage[f"latency_ms_last_{STATS_WINDOW_S}s"] = {"span": f"the node's last stats message: its last {STATS_WINDOW_S} s only",
                                                       **rounded_figure(last)}
    return stage
