"""The photodiode on a display, through the trigger box: its edges out in ``stats.capture``, and in the
sim, the headless display's marker flips into the simulated box.

The trigger box timestamps the edges of a photodiode taped over the display's marker (``[display]
marker``: a corner square turning white and black in turn with each new stimulus) on input channel 0.
:class:`PhotodiodeLink` puts the newest :data:`KEPT` of them (level, CLOCK_MONOTONIC ns through the box's
clock fit, box µs, box epoch) in the capture node's stats figure ``photodiode_edges``, which ``vfish bench
photon`` pairs with the display's ``shown`` messages. With the simulated box (``[capture] trigger =
"sim"``) it also listens to the ``shown.NAME`` of the displays whose marker is on and tells the box of
each flip, which reports it ``[sim] panel_lag_ms`` after ``t.shown``, as a monitor's panel would light.
"""

from __future__ import annotations

#: edges kept in the stats figure (about 4 s at 60 Hz: stats are lossy, the bench keeps every new one)
KEPT = 256


class PhotodiodeLink:
    """The capture node's link to the photodiode (nothing to do without a trigger box).

    Parameters
    ----------
    runtime : rig.node.NodeRuntime
        The capture node's runtime (its figures; a subscriber to the displays in the sim).
    source : capture.source.FrameSource
        The camera source; a trigger-box source has ``box`` (and ``sim_box`` in the sim).
    config : rig.config.Config
    """

    def __init__(self, runtime, source, config):
        self.runtime = runtime
        self.box = getattr(source, "box", None)
        self.sim_box = getattr(source, "sim_box", None)
        self.lag_ns = int(round(config.sim.panel_lag_ms * 1e6))
        self.shown = None
        self._levels: dict[str, int] = {}
        self._newest = None  # the newest edge put in the figure
        marked = [d for d in config.rig.displays if config.named("display", d).marker]
        if self.sim_box is not None and marked and "display" in config.rig.nodes:
            self.shown = runtime.subscribe([f"display.{d}" for d in marked], ["shown."], hwm=16)

    def step(self) -> None:
        """Tell the sim box of new flips; put new edges in the stats figure. Call once per frame."""
        if self.shown is not None:
            for msg in self.shown.receive_latest(0, limit=16):
                level = msg.header.get("marker")
                if level is None or "shown" not in msg.t:
                    continue
                if self._levels.get(msg.topic, 0) != level:
                    self.sim_box.photodiode(int(level), msg.t["shown"], self.lag_ns)
                self._levels[msg.topic] = level
        if self.box is not None and self.box.edges and self.box.edges[-1] is not self._newest:
            self._newest = self.box.edges[-1]
            edges = [e for e in list(self.box.edges)[-KEPT:] if e.channel == 0]
            self.runtime.figures["photodiode_edges"] = [[e.level, e.t_ns, e.box_us, e.epoch] for e in edges]
