"""A sim fish that prefers one stimulus: it swims toward the wall that shows it, and lingers there.

``[sim] prefers`` names the stimulus (empty: no preference); ``vfish trial --sim`` turns it into
``[sim] prefer_walls``, where that stimulus is over time: ``"T:WALL, T:WALL, ..."`` — from T seconds
(the camera's time, frame / fps) the preferred stimulus is on WALL (``top``, ``bottom``, ``left``,
``right`` in image terms), or nowhere (``none``), until the next entry.

While a wall is preferred, each new bout is, with probability :data:`STRENGTH`: a turn toward a point
in front of the middle of that wall (away from the tank's other walls), or, once the snout is within a
body length of that wall, a pause (so the fish lingers in front of the stimulus). Otherwise it swims as
:class:`sim.swim.SwimPath` does. The path stays seeded and the same for the same settings.

Coordinates: image pixels, x right, y down, (0, 0) the centre of the top-left pixel; angles ``atan2``
in image coordinates.
"""

from __future__ import annotations

import bisect
import math

from rig import body
from sim.swim import S_AHEAD, SwimPath

WALLS = ("top", "bottom", "left", "right", "none")
#: the share of bouts the preference decides while a wall is preferred
STRENGTH = 0.8
#: a pause in front of the preferred wall lasts this many times ``[sim] pause_s``
LINGER = 3.0


def parse_walls(text: str) -> list[tuple[float, str]]:
    """``"0:none, 12.5:left"`` -> [(0.0, "none"), (12.5, "left")], sorted by time; ValueError naming what
    is wrong."""
    out = []
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        t, sep, wall = item.partition(":")
        try:
            t_s = float(t)
        except ValueError:
            raise ValueError(f"prefer_walls: expected T:WALL entries, got {item!r}") from None
        if sep != ":" or wall.strip() not in WALLS or not math.isfinite(t_s) or t_s < 0:
            raise ValueError(f"prefer_walls: expected T:WALL with T >= 0 s and WALL one of {', '.join(WALLS)}, got {item!r}")
        out.append((t_s, wall.strip()))
    return sorted(out)


def swim_path(sim, tank, seed: int = 1) -> SwimPath:
    """The sim fish's swim path: :class:`PreferringPath` where ``[sim] prefer_walls`` is set."""
    return PreferringPath(sim, tank, seed) if getattr(sim, "prefer_walls", "") else SwimPath(sim, tank, seed)


class PreferringPath(SwimPath):
    """A :class:`sim.swim.SwimPath` whose fish seeks the wall of ``[sim] prefer_walls`` (module docstring)."""

    def __init__(self, sim, tank, seed: int = 1):
        self.walls = parse_walls(sim.prefer_walls)
        self._times = [t for t, _ in self.walls]
        super().__init__(sim, tank, seed)

    def preferred(self, t_s: float) -> str:
        """The wall preferred at time ``t_s`` (``"none"`` before the first entry)."""
        i = bisect.bisect_right(self._times, t_s) - 1
        return self.walls[i][1] if i >= 0 else "none"

    def _target(self, wall: str):
        """A point in front of the middle of ``wall``, 0.6 body lengths in from it (image px)."""
        t, d = self.tank, 0.6 * self.length + self.margin * 0.25
        cx, cy = 0.5 * (t.x0 + t.x1), 0.5 * (t.y0 + t.y1)
        return {"top": (cx, t.y0 + d), "bottom": (cx, t.y1 - d), "left": (t.x0 + d, cy), "right": (t.x1 - d, cy)}[wall]

    def _near(self, wall: str) -> bool:
        s, t = self._s, self.tank
        snout = (s["x"] + S_AHEAD * self.length * math.cos(s["heading"]), s["y"] + S_AHEAD * self.length * math.sin(s["heading"]))
        gap = {"top": snout[1] - t.y0, "bottom": t.y1 - snout[1], "left": snout[0] - t.x0, "right": t.x1 - snout[0]}[wall]
        centre = {"top": s["y"] - t.y0, "bottom": t.y1 - s["y"], "left": s["x"] - t.x0, "right": t.x1 - s["x"]}[wall]
        return min(gap, centre) < 1.0 * self.length

    def _turn_to(self, point) -> float:
        s = self._s
        return float(body.wrap_angle(math.atan2(point[1] - s["y"], point[0] - s["x"]) - s["heading"]))

    def _next_bout(self):
        wall = self.preferred(self._s["t"])
        if wall == "none" or self.rng.uniform() >= STRENGTH:
            return super()._next_bout()
        if self._near(wall):
            if self._s["mode"] in (0, 1):  # a run or a turn ends in a pause in front of the stimulus
                self._start_pause(LINGER * self.sim.pause_s)
            else:  # after a pause there: face along the wall again, staying in front of it
                self._start_turn(self._turn_to(self._target(wall)) * 0.5 + self.rng.choice([-1.0, 1.0]) * 0.6)
            return
        self._start_turn(self._turn_to(self._target(wall)))

    def _away_from_walls(self) -> float:
        wall = self.preferred(self._s["t"])
        if wall != "none" and self.rng.uniform() < STRENGTH:
            return self._turn_to(self._target(wall))
        return super()._away_from_walls()
