"""Any frame source, triggered by the trigger box: each frame stamped with its pulse.

:class:`TriggeredSource` wraps a :class:`~capture.source.FrameSource` whose camera exposes on the box's
pulses (a V4L2 camera in external-trigger mode, or the sim camera driven by the simulated box). The inner
source's own stamp (``t_exposure_ns``: driver timestamp or arrival) only serves to find the pulse; the
frame handed on carries the pulse's instant, mapped to CLOCK_MONOTONIC through the box's clock fit, and
its global pulse index in ``trigger``. Frames that match no pulse keep the inner stamp and ``trigger = -1``.

Counted and reported exactly (:meth:`TriggeredSource.stats`):

- ``dropped_frames``: pulse indices that got no frame (the camera missed the trigger or the frame was lost);
- ``camera_gaps``: camera indices missing from the inner source (frames the driver dropped);
- ``missed_pulses``: pulse indices whose report never arrived (such frames are paired by interval);
- ``unpaired_frames``: camera indices of frames that matched no pulse (e.g. exposed while the port was away);
- ``suspect_frames``: frames paired across a skipped pulse and followed by an unpaired frame: the signature of
  a frame whose stamp was one period late (labelled with the next pulse) rather than of a missed trigger.
  Timing cannot tell the two apart at the time; driver timestamps make it rare;
- the clock fit (offset, drift, residual, bound) and the reconnects.
"""

from __future__ import annotations

import logging

from capture.source import CapturedFrame, FrameSource, SourceError
from capture.trigger import PulsePairer, TriggerBox, TriggerError, pair

log = logging.getLogger(__name__)


def index_ranges(indices) -> list[list[int]]:
    """Sorted indices as inclusive ``[first, last]`` ranges: ``[1, 2, 3, 7] -> [[1, 3], [7, 7]]``."""
    out: list[list[int]] = []
    for i in sorted(set(int(v) for v in indices)):
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


class TriggeredSource(FrameSource):
    """A frame source whose frames are paired with trigger-box pulses.

    Parameters
    ----------
    inner : FrameSource
        The camera (exposing on the pulses).
    box : TriggerBox
        The trigger box (opened here if it is not yet).
    rate_hz : float
        Pulse rate.
    max_wait_s : float, optional
        Longest wait for a frame's pulse report (default: two periods + 0.5 s). Only a box that is connected
        but silent makes a frame wait that long: a lost report is resolved by the next one, a period later,
        and while the port is away frames do not wait at all.
    pairer : PulsePairer, optional
    """

    def __init__(self, inner: FrameSource, box: TriggerBox, rate_hz: float, *, max_wait_s: float | None = None,
                 pairer: PulsePairer | None = None):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz: expected > 0, got {rate_hz!r}")
        self.inner = inner
        self.box = box
        self.rate_hz = float(rate_hz)
        self.period_ns = 1e9 / self.rate_hz
        self.max_wait_s = float(max_wait_s) if max_wait_s is not None else 2.0 / self.rate_hz + 0.5
        self.pairer = pairer or PulsePairer(self.period_ns)
        self.name = f"{getattr(inner, 'name', 'source')}+trigger"
        self.paired = 0
        self.inferred = 0
        self.dropped_frames: list[int] = []
        self.camera_gaps: list[int] = []
        self.unpaired_frames: list[int] = []
        self.suspect_frames: list[int] = []
        self._paired_camera = None
        self._last_jump = None  # camera index of the last frame paired across a skipped pulse
        self._last_camera = None
        self.last_pairing = None  # the Pairing of the last frame read (its bound_ns: the exposure's error bound)

    def open(self) -> None:
        self.inner.open()
        self.shape, self.dtype, self.fps = self.inner.shape, self.inner.dtype, self.rate_hz
        try:
            if not self.box.connected:
                self.box.open()
            self.box.start(self.rate_hz)
        except TriggerError as exc:
            self.inner.close()
            raise SourceError(str(exc)) from None

    def read(self) -> CapturedFrame:
        f = self.inner.read()
        if self._last_camera is not None and f.index > self._last_camera + 1:
            self.camera_gaps.extend(range(self._last_camera + 1, f.index))
        self._last_camera = f.index
        out, pr = pair(f, self.box, self.pairer, self.max_wait_s)
        self.last_pairing = pr
        self.dropped_frames.extend(pr.skipped)
        if not pr:
            self.unpaired_frames.append(f.index)
            log.debug("frame %d unpaired: %s", f.index, pr.reason)
            if self._last_jump is not None:
                self.suspect_frames.append(self._last_jump)
                log.warning("frame %d may be labelled one pulse late (its stamp late, not a missed trigger)", self._last_jump)
            self._last_jump = None
        else:
            self.paired += 1
            self.inferred += pr.inferred
            self._last_jump = f.index if pr.skipped and f.index == (self._paired_camera + 1 if self._paired_camera is not None else -1) else None
            self._paired_camera = f.index
        return out

    def close(self) -> None:
        try:
            self.box.close()
        finally:
            self.inner.close()

    def stats(self) -> dict:
        """Exact counts with index ranges, the box's counts and its clock fit."""
        box = self.box.stats()
        missed = list(self.box.pulses.missed)
        return {
            "paired": self.paired,
            "inferred": self.inferred,
            "dropped_frames": len(self.dropped_frames),
            "dropped_frame_pulses": index_ranges(self.dropped_frames),
            "camera_gaps": len(self.camera_gaps),
            "camera_gap_frames": index_ranges(self.camera_gaps),
            "missed_pulses": len(missed),
            "missed_pulse_indices": index_ranges(missed),
            "unpaired_frames": len(self.unpaired_frames),
            "unpaired_frame_indices": index_ranges(self.unpaired_frames),
            "suspect_frames": len(self.suspect_frames),
            "suspect_frame_indices": index_ranges(self.suspect_frames),
            "latency_ns": self.pairer.latency_ns,
            "reconnects": box["reconnects"],
            "clock": box["clock"],
            "box": box,
        }


def trigger_for(config, sim_options: dict | None = None):
    """The trigger box ``[capture] trigger`` names, unopened: ``(TriggerBox, SimTriggerBox or None)``.

    ``"serial"``: the box on ``serial_port`` at ``serial_baud``. ``"sim"``: a :class:`sim.triggerbox.SimTriggerBox`
    at ``fps``, started, and a TriggerBox on its pty; the sim camera takes its exposures from
    ``sim_box.next_exposure()`` and renders at each pulse's true time. ``"none"``: ``(None, None)``.
    ``sim_options`` go to SimTriggerBox (drift_ppm, jitter_us, faults, seed).
    """
    if config.trigger == "none":
        return None, None
    if config.trigger == "serial":
        return TriggerBox(config.serial_port, config.serial_baud), None
    if config.trigger == "sim":
        from sim.triggerbox import SimTriggerBox

        sim_box = SimTriggerBox(rate_hz=float(config.fps), **(sim_options or {})).start()
        return TriggerBox(sim_box.port, config.serial_baud), sim_box
    raise ValueError(f"config.trigger: expected none, serial or sim, got {config.trigger!r}")
