"""Overload, said: which stage of the loop skips more than 1 % of its input, and what to lower.

The live loop sheds load on purpose (each stage takes the newest message), so a machine that cannot
keep up shows no backlog, only skipped input. That must not pass unseen: :class:`OverloadWatch` is fed
each node's cumulative counts from its ``stats`` and says, per stage, when the share of its input it
skipped over the last :attr:`OverloadWatch.window_s` seconds is above :attr:`OverloadWatch.share`.
The launcher prints that on the live line and logs it (:mod:`rig.launcher`).

A stage's input is what reached it plus what it skipped: for the capture node, the frames the camera
produced (published plus camera drops); for the others, the messages received plus those skipped
(``seq`` gaps). A restarted node counts from zero again; its window starts afresh.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

#: what to lower when a stage cannot keep up (the command-line flags of vfish sim / bench latency)
HINTS = {
    "capture": "lower --fps or --size (the camera drops frames: reading or rendering them does not keep up)",
    "tracker": "lower --fps or --size (the tracker cannot track every frame)",
    "animator": "lower --fps (fewer poses) or the display's refresh",
    "display": "lower the display size (--display-size, [display] width_px/height_px) or its refresh",
}


@dataclass(frozen=True)
class Overload:
    """A stage that skipped more than its share of its input over the window."""

    stage: str
    skipped: int
    input: int
    seconds: float

    @property
    def percent(self) -> float:
        return 100.0 * self.skipped / self.input if self.input else 0.0

    @property
    def hint(self) -> str:
        return HINTS.get(self.stage.partition(".")[0], "lower --fps or --size")

    def __str__(self) -> str:
        return (f"{self.stage} is overloaded: it skipped {self.percent:.1f} % of its input over the last {self.seconds:.0f} s "
                f"({self.skipped} of {self.input}); {self.hint}")


def stage_input(name: str, counts: dict, figures: dict) -> tuple[int, int]:
    """(input, skipped) of a node from its stats' ``counts`` and ``figures`` (cumulative)."""
    if name == "capture":
        dropped = int(figures.get("camera_dropped", 0) or 0)
        return int(counts.get("processed", 0)) + dropped, dropped
    skipped = int(counts.get("skipped", 0))
    return int(counts.get("received", 0)) + skipped, skipped


class OverloadWatch:
    """Per stage, the share of its input skipped over the last ``window_s`` seconds.

    Parameters
    ----------
    window_s : float
        The window (s); a stage is judged once its samples span at least 80 % of it.
    share : float
        The skipped share above which a stage is overloaded (0.01: 1 %).
    """

    def __init__(self, window_s: float = 5.0, share: float = 0.01):
        self.window_s = float(window_s)
        self.share = float(share)
        self._samples: dict = collections.defaultdict(collections.deque)

    def update(self, stage: str, t_s: float, input_count: int, skipped: int) -> None:
        """A stage's cumulative counts at time ``t_s`` (s, monotonic): its input and what it skipped of it."""
        samples = self._samples[stage]
        if samples and (input_count < samples[-1][1] or skipped < samples[-1][2]):
            samples.clear()  # the node restarted: its counts began again at zero
        samples.append((float(t_s), int(input_count), int(skipped)))
        while len(samples) > 2 and samples[1][0] <= t_s - self.window_s:
            samples.popleft()

    def overloaded(self) -> list[Overload]:
        """The stages above their share now, in the order they were first seen."""
        out = []
        for stage, samples in self._samples.items():
            if len(samples) < 2:
                continue
            (t0, n0, s0), (t1, n1, s1) = samples[0], samples[-1]
            if t1 - t0 < 0.8 * self.window_s or n1 <= n0:
                continue
            if (s1 - s0) > self.share * (n1 - n0):
                out.append(Overload(stage, s1 - s0, n1 - n0, t1 - t0))
        return out
