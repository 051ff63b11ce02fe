"""Latency from the ``t`` chains of messages: per stage, end to end, and staleness.

Stages (ARCHITECTURE.md): ``capture`` = captured - exposure, ``tracker`` = tracked - captured,
``animator`` = animated - tracked, ``display`` = shown - animated. **End to end** is counted once per
camera frame: exposure -> ``shown`` of the first stimulus that descends from it. Later refreshes that
show the same frame's descendants are repeats, reported as staleness (shown - exposure of the frame on
screen), not latency. Without a display the chain ends at the last stage present, named in
``end_stage``.

Frames are keyed on (epoch, frame): a restarted capture node counts its frames from 0 again in a new,
larger epoch (the monotonic ns of its start), so its frame 0 is a new frame, not an old one.
"""

from __future__ import annotations

import collections

import numpy as np

STAGE_PAIRS = {
    "capture": ("exposure", "captured"),
    "tracker": ("captured", "tracked"),
    "animator": ("tracked", "animated"),
    "display": ("animated", "shown"),
}
ORDER = ("exposure", "captured", "tracked", "animated", "shown")


class ChainLatency:
    """Accumulates latency samples (ms) from messages of the pose, stimulus and shown topics.

    Parameters
    ----------
    end_stage : str
        The stamp that ends the chain (``shown`` with a display; else ``animated`` or ``tracked``).
    maxlen : int
        Samples kept per figure (the newest), so memory is bounded over hours.
    """

    def __init__(self, end_stage: str = "shown", maxlen: int = 2_000_000):
        self.end_stage = end_stage
        self.samples = {name: collections.deque(maxlen=maxlen) for name in (*STAGE_PAIRS, "end_to_end", "staleness")}
        self._last_frame = {name: (-1 << 62, -1 << 62) for name in (*STAGE_PAIRS, "end_to_end")}
        self.frames_ended = 0

    def add(self, t: dict, frame: int, epoch: int = 0) -> None:
        """Account for one message's stage stamps ``t`` (ns) descending from camera frame ``frame`` of the
        capture start ``epoch``."""
        key = (epoch, frame)
        for stage, (a, b) in STAGE_PAIRS.items():
            if a in t and b in t and key > self._last_frame[stage]:
                self._last_frame[stage] = key
                self.samples[stage].append((t[b] - t[a]) / 1e6)
        end = t.get(self.end_stage)
        if end is not None and "exposure" in t:
            if key > self._last_frame["end_to_end"]:
                self._last_frame["end_to_end"] = key
                self.samples["end_to_end"].append((end - t["exposure"]) / 1e6)
                self.frames_ended += 1
            elif self.end_stage == "shown":
                self.samples["staleness"].append((end - t["exposure"]) / 1e6)

    def array(self, name: str) -> np.ndarray:
        return np.asarray(self.samples[name], dtype=float)

    def percentiles(self, name: str, qs=(50, 99)) -> list[float] | None:
        a = self.array(name)
        if a.size == 0:
            return None
        return [float(v) for v in np.percentile(a, qs)]


def end_stage_for(nodes) -> str:
    """The last stamp of a run with these nodes."""
    for node, stamp in (("display", "shown"), ("animator", "animated"), ("tracker", "tracked"), ("capture", "captured")):
        if node in nodes:
            return stamp
    return "captured"
