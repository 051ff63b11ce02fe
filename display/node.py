"""The display node: renders the newest stimulus at every refresh and reports what reached the screen.

Subscribes: ``stimulus`` (newest only; never queued).
Publishes: ``shown`` after each buffer swap (and finish): the ``seq`` of the stimulus shown, ``refresh``
(display frame counter), ``missed`` (refreshes missed so far), and the stimulus's whole ``t`` chain plus
``t.shown``; and ``stats.display``.
Config: ``[display]`` (mode window|headless, monitor, size in pixels and mm, refresh rate, look),
``[fish]``, ``[rig]``.

Window mode swaps once per refresh with vsync and detects missed refreshes from the swap intervals;
headless mode (tests, CI, ``vfish sim``) is paced by the clock.
"""

from __future__ import annotations

from display.context import DisplayError, create_surface
from display.scene import FishScene
from display.timing import RefreshClock
from rig.config import ConfigError
from rig.errors import VfishError
from rig.node import NodeFailure, NodeRuntime, run_node


def check(config) -> None:
    """Raise ConfigError where the display cannot work with ``config``: its image files (texture,
    background, silhouettes) and body outline, read as the node reads them (no window, no GL); run by
    ``vfish config check`` and before a rig starts."""
    from display.mesh import FishShape
    from display.texture import read_image

    d = config.display
    try:
        FishShape.from_config(d)
        for key, what in (("texture", "texture"), ("background_image", "background")):
            if getattr(d, key):
                read_image(getattr(d, key), what)
    except VfishError as exc:
        raise ConfigError(f"[display] {exc}") from None


class DisplayNode:
    """Display node: ``stimulus`` messages to pictures on the monitor and ``shown`` messages."""

    name = "display"

    def __init__(self, config, stop=None, install_signals=True):
        check(config)  # a missing image is the config's fault: exit 78, not restarted (before any window or socket)
        self.config = config
        self.runtime = NodeRuntime(self.name, config, stop=stop, install_signals=install_signals)
        dc = config.display
        try:
            self.surface = create_surface(dc.mode, (dc.width_px, dc.height_px), monitor=dc.monitor, vsync=dc.vsync,
                                          fullscreen=dc.fullscreen)
            self.scene = FishScene(self.surface, dc, config.fish)
        except DisplayError as exc:
            self.runtime.close()
            raise NodeFailure(f"display: {exc}") from None
        self.clock = RefreshClock(dc.refresh_hz)
        self.headless = dc.mode == "headless"
        self.current = None
        self._last_frame_shown = None

    def step(self) -> None:
        if self.headless:
            self.clock.wait()
        msg = self.runtime.receive(timeout_ms=0)
        if msg is not None:
            self.current = msg
        if self.current is None:
            if not self.headless:  # keep the swap chain going at the monitor's rate
                self.scene.background.draw(self.surface.fbo)
                self.clock.on_swap(self.surface.swap())
            return
        stim = self.current
        try:
            self.scene.draw(stim.header)
        except ValueError as exc:  # a stimulus that decodes but cannot be drawn: counted, dropped
            self.runtime.counts["errors"] += 1
            self.runtime.log.warning("stimulus %d dropped: %s", stim.seq, exc)
            self.current = None
            return
        t_shown = self.surface.swap()
        if not self.headless:
            self.clock.on_swap(t_shown)
        if self.surface.should_close:
            self.runtime.stop.set()
        t = {**stim.t, "shown": t_shown}
        self.runtime.publish("shown", {"stimulus_seq": stim.seq, "refresh": self.clock.refresh, "missed": self.clock.missed},
                             frame=stim.frame, t=t)
        if msg is not None:
            self.runtime.counts["processed"] += 1
            if "animated" in stim.t:
                self.runtime.latency.add((t_shown - stim.t["animated"]) / 1e6)
        self.runtime.figures["missed"] = self.clock.missed
        self.runtime.figures["refresh"] = self.clock.refresh

    def warm_up(self, frames: int = 3) -> None:
        """Draw the fish at rest a few times, then the empty tank, without a swap (nothing reaches the
        screen): the renderer compiles its shaders here, before READY, not on the first stimuli of
        the run (llvmpipe took 100-200 ms over its first few frames)."""
        rest = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * (self.config.fish.n_bones - 1)}
        for _ in range(int(frames)):
            self.scene.draw(rest)
            self.surface.ctx.finish()
        self.scene.background.draw(self.surface.fbo)
        self.surface.ctx.finish()

    def run(self) -> None:
        self.warm_up()
        self.runtime.serve(self.step)

    def close(self) -> None:
        self.scene.release()
        self.surface.close()
        self.runtime.close()


def main(argv=None) -> int:
    return run_node(DisplayNode, argv)
