"""The display's refresh loop without the wire: plan the next refresh, latch late, draw, swap, stamp.

:class:`Presenter` is what the display node runs, once per refresh; it holds the surface, the scene,
the :class:`display.timing.RefreshClock` and the :class:`display.timing.LatchTimer`, and knows nothing
of sockets. One refresh:

1. :meth:`Presenter.plan` gives the next refresh ``t_next`` and its latch ``t_latch = t_next - lead``
   (the render p99 plus a learned margin), what the ``shown`` message announces;
2. :meth:`Presenter.wait_for_latch` sleeps until ``t_latch``;
3. the caller takes the newest stimulus it has (never a queue) and hands it to :meth:`Presenter.show`
   (``None``: the same picture again), which checks it (:func:`display.skinning.check_stimulus`, a
   ``ValueError`` naming the key, before anything is drawn), draws, finishes and puts it on the screen.

``t.shown`` is the refresh at which the picture reaches the screen: in window mode the stamp after the
vsync'd swap; headless, ``max(finish, t_next)`` (the loop sleeps until then, as a swap would block), so
headless figures stand for a real monitor. Missed refreshes are counted against the real refresh.

Headless, the framebuffer keeps its picture: a refresh repaints only what changed
(:meth:`display.scene.FishScene.draw`), and the same stimulus again draws nothing at all.

The photodiode marker (``[display] marker``): a small square in a corner that turns white and black
in turn with each new stimulus, for ``vfish bench photon``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from display import skinning
from display.context import surface_from_config
from display.scene import FishScene
from display.timing import HeadlessClock, LatchTimer, RefreshClock

#: longest single sleep while waiting for a latch, so a stop request is seen in time (s)
WAIT_STEP_S = 0.05


@dataclass(frozen=True)
class Refresh:
    """The next refresh: ``t_next`` when it reaches the screen, ``t_latch`` when to take the stimulus (ns)."""

    t_next: int
    t_latch: int


@dataclass(frozen=True)
class Shown:
    """What reached the screen at one refresh.

    Attributes
    ----------
    t_shown_ns : int
        When the picture reached the screen (see the module docstring).
    refresh : int
        Display refresh counter (missed refreshes included).
    missed : int
        Refreshes missed just before this one.
    missed_total : int
        Refreshes missed since the start.
    drew : bool
        False when there was no stimulus yet (only the background is on screen).
    render_ms : float
        From the latch to the finish of the drawing (ms).
    late_ms : float
        How long after its planned refresh the picture was ready (ms); > 0 means that refresh was missed.
    marker : int or None
        The photodiode marker's level (1 white, 0 black) when ``[display] marker`` is on.
    """

    t_shown_ns: int
    refresh: int
    missed: int
    missed_total: int
    drew: bool
    render_ms: float
    late_ms: float
    marker: int | None = None


def clock_for(config, surface) -> RefreshClock:
    """The refresh clock of a surface: headless at ``[display] refresh_hz``; a window at its monitor's
    video mode (``surface.refresh_hz``), or ``refresh_hz`` where the mode does not say."""
    if surface.mode == "headless":
        return HeadlessClock(config.refresh_hz)
    return RefreshClock(getattr(surface, "refresh_hz", None) or config.refresh_hz)


class Presenter:
    """Show stimuli on a surface, one per refresh, latching late.

    Parameters
    ----------
    config : display.config.DisplayConfig
    fish : rig.config.FishConfig
    surface : display.context.Surface, optional
        Default: :func:`display.context.surface_from_config` (``config.mode``: window or headless).
    clock : RefreshClock, optional
        Default: :func:`clock_for`. Its time source is the presenter's (tests pass a fake one).
    sleep : callable, optional
        Sleeps a float number of seconds (default ``time.sleep``; tests pass one that moves a fake clock).
    """

    def __init__(self, config, fish, surface=None, clock=None, sleep=time.sleep):
        self.surface = surface if surface is not None else surface_from_config(config)
        self.scene = FishScene(self.surface, config, fish)
        self.clock = clock if clock is not None else clock_for(config, self.surface)
        self.timer = LatchTimer(int(round(config.latch_margin_ms * 1e6)))
        self._now = self.clock._clock
        self._sleep = sleep
        self.n_bones = int(len(fish.fractions))
        self.last = None
        self.marker = 0 if config.marker else None
        self._marker_px = int(config.marker_px)
        self._marker_corner = config.marker_corner
        self._plan = None
        self._picture = False  # the framebuffer holds this presenter's picture, marker included

    @property
    def headless(self) -> bool:
        return self.surface.mode == "headless"

    def plan(self) -> Refresh:
        """The next refresh and its latch, planned once per refresh (the same answer until :meth:`show`).

        ``t_next`` is the first refresh after now and after the one the last picture reached;
        ``t_latch`` is ``lead`` before it, or now where that has passed (a display that fell behind
        draws at once and learns a larger margin if it is late).
        """
        if self._plan is None:
            now = self._now()
            t_next = self.clock.next_refresh(now)
            t_latch = max(now, t_next - self.timer.lead_ns(self.clock.period_ns))
            self._plan = Refresh(int(t_next), int(t_latch))
        return self._plan

    def wait_for_latch(self, stop=None) -> bool:
        """Sleep until the planned ``t_latch``; False when ``stop`` (a threading.Event) was set first."""
        t_latch = self.plan().t_latch
        while True:
            if stop is not None and stop.is_set():
                return False
            delay = t_latch - self._now()
            if delay <= 0:
                return True
            self._sleep(min(delay / 1e9, WAIT_STEP_S))

    def wait_deadline(self) -> int:
        """How long (ns, an instant) a display whose stimulus for ``t_next`` has not come by ``t_latch``
        may wait for it: until the render p99 no longer fits before the refresh (``t_next - render p99``:
        the margin is spent, not the refresh). Where the lead is a whole period and the p99 does not fit
        anyway (a busy machine), the margin's floor (``[display] latch_margin_ms``): a typical render
        still fits, and the stimulus caught is a period fresher than the one before it."""
        plan = self.plan()
        return min(plan.t_next, max(plan.t_latch + self.timer.floor_ns, plan.t_next - self.timer.p99_ns))

    def _draw_marker(self) -> None:
        w, h = self.surface.size
        s = max(1, min(self._marker_px, w, h))
        x = 0 if self._marker_corner.endswith("left") else w - s
        y = h - s if self._marker_corner.startswith("top") else 0  # GL rows count from the bottom
        level = float(self.marker)
        self.surface.fbo.clear(level, level, level, 1.0, viewport=(x, y, s, s))

    def show(self, stimulus: dict | None = None) -> Shown:
        """Draw ``stimulus`` (a new one; ``None``: the last one again; one with ``blank`` true: the empty
        tank) for the planned refresh and put it on the screen.

        Raises
        ------
        ValueError
            When the stimulus is malformed (naming the key), before anything is drawn; the caller
            counts it and calls ``show(None)`` to keep the refresh going.
        """
        if stimulus is not None:
            blank = bool(stimulus.get("blank"))
            if not blank:
                skinning.check_stimulus(stimulus, self.n_bones)
            self.last = None if blank else stimulus
            if self.marker is not None:
                self.marker ^= 1
        plan = self.plan()
        t0 = self._now()
        # headless, the framebuffer keeps its picture: the same stimulus again needs no drawing
        drawn = stimulus is not None or not self._picture or not self.scene.partial or self.surface.painter is not self.scene
        if drawn:
            if self.last is not None:
                self.scene.draw(self.last)
            else:
                self.scene.draw_empty()
            if self.marker is not None:
                self._draw_marker()
            self.surface.ctx.finish()
            self._picture = True
        t_ready = self._now()
        missed_before = self.clock.missed
        if self.headless:
            t_shown = max(t_ready, plan.t_next)
            while (left_ns := t_shown - self._now()) > 0:  # as a vsync'd swap blocks until the refresh
                self._sleep(left_ns / 1e9)  # one reading of the clock: what is left is never negative
            self.surface.swap()
            self.clock.on_shown(t_ready)
            late = t_ready - plan.t_next
        else:
            t_shown = self.surface.swap()
            self.clock.on_swap(t_shown)
            # a swap more than half a period after the refresh it was drawn for came a refresh later
            late = t_shown - plan.t_next - self.clock.period_ns // 2 if self.clock.refresh > 1 else 0
        if drawn:  # the render p99 is of refreshes that draw
            self.timer.add(t_ready - t0)
        self.timer.on_refresh(late, self.clock.period_ns)
        self._plan = None
        return Shown(
            t_shown_ns=int(t_shown),
            refresh=self.clock.refresh,
            missed=self.clock.missed - missed_before,
            missed_total=self.clock.missed,
            drew=self.last is not None,
            render_ms=(t_ready - t0) / 1e6,
            late_ms=max(0, late) / 1e6,
            marker=self.marker,
        )

    def warm_up(self, frames: int = 3) -> None:
        """Draw the fish at rest a few times, without a swap (nothing reaches the screen): the shaders
        compile here, not on the first stimuli (llvmpipe took 100-200 ms over its first frames). The
        last draws seed the render times the latch is planned from."""
        rest = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * (self.n_bones - 1)}
        for i in range(int(frames)):
            t0 = self._now()
            self.scene.draw(rest)
            self.surface.ctx.finish()
            if i >= 1:
                self.timer.add(self._now() - t0)
        self.scene.draw_empty()
        self.surface.ctx.finish()
        self._picture = False  # no marker yet

    @property
    def should_close(self) -> bool:
        """The window was asked to close (Escape); always False headless."""
        return self.surface.should_close

    def close(self) -> None:
        self.scene.release()
        self.surface.close()
