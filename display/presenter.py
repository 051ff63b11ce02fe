"""One refresh of the display: draw the newest stimulus, swap, stamp ``t.shown``, count missed refreshes.

:class:`Presenter` is what the display node runs once per refresh; it holds the surface, the scene and
the :class:`display.timing.RefreshClock`, and knows nothing of the wire. The node hands it the newest
stimulus it has (never a queue) or ``None`` to show the last one again, and publishes what
:meth:`Presenter.show` returns.

Window mode: draw, swap (vsync blocks until the refresh), ``glFinish``, stamp; missed refreshes come
from the swap intervals. Headless: wait for the clock's next refresh instant, then draw, finish, stamp.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from display import skinning
from display.context import surface_from_config
from display.scene import FishScene
from display.timing import RefreshClock


@dataclass(frozen=True)
class Shown:
    """What reached the screen at one refresh.

    Attributes
    ----------
    t_shown_ns : int
        ``time.monotonic_ns()`` right after the swap and ``glFinish``.
    refresh : int
        Display refresh counter (missed refreshes included).
    missed : int
        Refreshes missed just before this one.
    missed_total : int
        Refreshes missed since the start.
    drew : bool
        False when there was no stimulus yet (only the background is on screen).
    draw_ms : float
        Time from the start of drawing to the stamp (ms).
    """

    t_shown_ns: int
    refresh: int
    missed: int
    missed_total: int
    drew: bool
    draw_ms: float


class Presenter:
    """Show stimuli on a surface, one per refresh.

    Parameters
    ----------
    config : display.config.DisplayConfig
    fish : rig.config.FishConfig
    surface : display.context.Surface, optional
        Default: :func:`display.context.surface_from_config` (``config.mode``: window or headless).
    clock : RefreshClock, optional
        Default: one at ``config.refresh_hz``.
    """

    def __init__(self, config, fish, surface=None, clock=None):
        self.surface = surface if surface is not None else surface_from_config(config)
        self.scene = FishScene(self.surface, config, fish)
        self.clock = clock if clock is not None else RefreshClock(config.refresh_hz)
        self.n_bones = int(len(fish.fractions))
        self.last = None

    @property
    def headless(self) -> bool:
        return self.surface.mode == "headless"

    def show(self, stimulus: dict | None = None) -> Shown:
        """Draw ``stimulus`` (or the last one again when ``None``) and put it on the screen.

        Raises
        ------
        ValueError
            When the stimulus is malformed (naming the key), before anything is drawn; the caller
            counts it and calls ``show(None)`` to keep the refresh going.
        """
        if stimulus is not None:
            skinning.check_stimulus(stimulus, self.n_bones)
            self.last = stimulus
        missed_before = self.clock.missed
        if self.headless:
            self.clock.wait()
        t0 = time.monotonic_ns()
        if self.last is not None:
            self.scene.draw(self.last)
        else:
            self.surface.fbo.use()
            self.scene.background.draw(self.surface.fbo)
        t_shown = self.surface.swap()
        if not self.headless:
            self.clock.on_swap(t_shown)
        missed = self.clock.missed - missed_before
        return Shown(
            t_shown_ns=t_shown,
            refresh=self.clock.refresh,
            missed=missed,
            missed_total=self.clock.missed,
            drew=self.last is not None,
            draw_ms=(t_shown - t0) / 1e6,
        )

    @property
    def should_close(self) -> bool:
        """The window was asked to close (Escape); always False headless."""
        return self.surface.should_close

    def close(self) -> None:
        self.scene.release()
        self.surface.close()
