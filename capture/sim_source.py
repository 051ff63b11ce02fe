"""The sim camera as a frame source: synthetic frames paced at the configured rate.

Frame ``i`` is exposed at ``t0 + i / fps``. The exposure stamp is that scheduled instant, taken before the
frame is rendered, so rendering counts against the capture stage. When rendering (or the consumer)
falls behind by more than a frame period, the camera skips ahead as a real free-running camera drops
frames: the skipped indices are gaps in ``CapturedFrame.index`` and counted in ``dropped``. A read
waits at most :data:`capture.source.READ_WAIT_S` for its frame (or trigger pulse) and returns None
when it is not due by then.
"""

from __future__ import annotations

import time

import numpy as np

from capture.source import READ_WAIT_S, CapturedFrame, FrameSource, SourceError
from rig.config import ConfigError


class SimSource(FrameSource):
    """Synthetic camera (``[capture] source = "sim"``), using :class:`sim.camera.SimCamera`.

    Parameters
    ----------
    config : capture.config.CaptureConfig
    fish : rig.config.FishConfig
    sim : sim.config.SimConfig
    realtime : bool
        Pace frames at ``fps`` (False: render as fast as possible, for tests).
    trigger_box : sim.triggerbox.SimTriggerBox, optional
        Expose on the box's pulses instead: each frame is rendered at its pulse's true instant and
        stamped, like a driver timestamp, :attr:`READOUT_NS` after it; the trigger wrapper
        (capture.triggered) uses that stamp only to find the pulse, and gives the frame the pulse's
        time from the box's clock fit, as it would for a real triggered camera.
    """

    READOUT_NS = 1_000_000

    name = "sim"
    fills = True  # draws into the ring slot it is given

    def __init__(self, config, fish=None, sim=None, realtime: bool = True, trigger_box=None):
        self.config = config
        self.trigger_box = trigger_box
        self.fish = fish
        self.sim_config = sim
        self.realtime = realtime
        self.fps = float(config.fps)
        self.shape = (int(config.height), int(config.width))
        self.dtype = np.uint8
        self.dropped = 0
        self.camera = None
        self._next = 0
        self._t0 = 0
        self._waiting_since = None  # when a triggered read began waiting for a pulse (ns)

    @classmethod
    def check_config(cls, config) -> None:
        """The sim camera's settings from ``[capture]`` and ``[sim]`` (a fish too long for the tank)."""
        from sim.camera import check_settings

        cap = config.capture
        try:
            check_settings(cap.width, cap.height, cap.fps, cap.seed, config.sim)
        except ValueError as exc:
            raise ConfigError(f"sim camera: {exc}") from None

    def open(self) -> None:
        from sim.camera import SimCamera

        try:
            self.camera = SimCamera(
                width=self.shape[1], height=self.shape[0], fps=self.fps, seed=self.config.seed,
                fish=self.fish, sim=self.sim_config,
            )
        except ValueError as exc:
            # a size, rate or seed out of range, or a fish too long for the tank: the config, which no
            # restart of the node can change
            raise ConfigError(f"sim camera: {exc}") from None
        self._next = 0
        self._t0 = time.monotonic_ns()

    def exposure_ns(self, index: int) -> int:
        return self._t0 + int(round(index * 1e9 / self.fps))

    def _read_triggered(self, out=None) -> CapturedFrame | None:
        pulse = self.trigger_box.next_exposure(timeout=READ_WAIT_S)
        if pulse is None:
            now = time.monotonic_ns()
            self._waiting_since = self._waiting_since or now
            if now - self._waiting_since >= self.config.stall_timeout_s * 1e9:
                raise SourceError(f"sim camera: no trigger pulse for {self.config.stall_timeout_s:g} s")
            return None
        self._waiting_since = None
        # exposures we were too late for are gone, as from a camera whose buffers were full: the
        # newest one is taken, the camera indices of the others are gaps (counted as drops downstream)
        while (newer := self.trigger_box.next_exposure(timeout=0)) is not None:
            pulse = newer
            self._next += 1
            self.dropped += 1
        index = self._next
        self._next += 1
        pixels = self.camera.render_at(max(0.0, (pulse.t_ns - self._t0) / 1e9), out)
        return CapturedFrame(pixels=pixels, index=index, t_exposure_ns=pulse.t_ns + self.READOUT_NS, t_captured_ns=time.monotonic_ns())

    def read(self, out=None) -> CapturedFrame | None:
        """The next frame, drawn into ``out`` (a ring slot) when given, else into a buffer of its own."""
        if self.camera is None:
            raise SourceError("sim camera: read() before open()")
        if self.trigger_box is not None:
            return self._read_triggered(out)
        index = self._next
        if self.realtime:
            now = time.monotonic_ns()
            behind = (now - self.exposure_ns(index)) * self.fps / 1e9
            if behind >= 1.0:  # a free-running camera does not wait for us: those frames are gone
                skip = int(behind)
                self.dropped += skip
                index += skip
            wait = self.exposure_ns(index) - time.monotonic_ns()
            if wait > READ_WAIT_S * 1e9:  # a slow rate: not due yet, come back
                time.sleep(READ_WAIT_S)
                return None
            if wait > 0:
                time.sleep(wait / 1e9)
        t_exposure = self.exposure_ns(index)
        # without out, a fresh buffer per frame: earlier frames may still sit in ZeroMQ's queue (sent zero-copy)
        pixels = self.camera.render(index, out)
        self._next = index + 1
        return CapturedFrame(pixels=pixels, index=index, t_exposure_ns=t_exposure, t_captured_ns=time.monotonic_ns())

    def truth(self, index: int):
        return self.camera.truth(index)

    def close(self) -> None:
        self.camera = None
