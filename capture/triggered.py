"""Any frame source, triggered by the trigger box: each frame stamped with its pulse.

:class:`TriggeredSource` wraps a :class:`~capture.source.FrameSource` whose camera exposes on the box's
pulses (a V4L2 camera in external-trigger mode, or the sim camera driven by the simulated box). The inner
source's own stamp (``t_exposure_ns``: driver timestamp or arrival) only serves to find the pulse; the
frame handed on carries the pulse's instant, mapped to CLOCK_MONOTONIC through the box's clock fit, and
its global pulse index in ``trigger``. Frames that match no pulse keep the inner stamp and ``trigger = -1``.

Counted and reported exactly (:meth:`TriggeredSource.stats`), each event once:

- ``dropped_frames``: pulse indices that got no frame (the camera missed the trigger or the frame was lost);
- ``camera_gaps``: camera indices missing from the inner source (frames the driver dropped). Counted from
  index 0: by the :class:`~capture.source.CapturedFrame` contract a source numbers every frame its camera
  produced from 0, so a first frame with index k > 0 means frames 0 to k - 1 were lost (the sim camera,
  whose exposures queued before the first read). The V4L2 source numbers its first delivered frame 0, so
  frames lost before that one cannot be seen there;
- ``missed_pulses``: pulse indices whose report never arrived (such frames are paired by interval);
- ``unpaired_frames``: camera indices of frames that matched no pulse (e.g. exposed while the port was away);
- ``suspect_frames``: frames paired across a skipped pulse and followed by an unpaired frame: the signature of
  a frame whose stamp was one period late (labelled with the next pulse) rather than of a missed trigger.
  Timing cannot tell the two apart at the time; driver timestamps make it rare;
- ``acquisitions``: the last pairings that learnt the latency (:attr:`capture.trigger.PulsePairer.acquisitions`):
  at the first frame of a run the pulse is chosen by the earliest rule, which cannot tell a camera that missed
  the first triggers from one with whole periods more latency, so compare ``latency_ms`` with the camera's;
- the clock fit (offset, drift, residual, bound) and the reconnects.

An unpaired frame is not also a dropped frame. Between two paired frames (camera index c0 on pulse p0, c1
on p1) the pulses p0 + 1 to p1 - 1 got no paired frame, but a frame read in between and left unpaired was
exposed on one of them (a triggered camera exposes only on a pulse): it is counted once, as unpaired, and
takes the pulse its camera index gives counted back from the newer pair (``p1 - (c1 - c)``) out of the
dropped frames. The rest are dropped frames, so their count is the skipped pulses less the unpaired frames
that fall on them. Which pulse is the dropped one is exact when the camera index and pulse steps agree; when
the camera also missed a trigger in the same stretch, only the count is. Frames exposed on pulses the host
never heard (the box pulsing on while its port was away) fall outside the skipped pulses and take none.

Counts and indices are kept as ranges (:class:`capture.indexset.IndexSet`), so memory grows with the number of gaps, not their
length.
"""

from __future__ import annotations

import logging

from capture.indexset import IndexSet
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


def without_ranges(first: int, last: int, ranges) -> list[list[int]]:
    """The indices ``first`` to ``last`` inclusive, less those in ``ranges`` (inclusive ``[a, b]`` pairs, any
    order, may overlap), as sorted inclusive ranges: ``without_ranges(10, 20, [[12, 13], [19, 30]])`` is
    ``[[10, 11], [14, 18]]``."""
    out: list[list[int]] = []
    at = int(first)
    for a, b in sorted((int(a), int(b)) for a, b in ranges):
        if b < at:
            continue
        if a > last:
            break
        if a > at:
            out.append([at, a - 1])
        at = max(at, b + 1)
    if at <= last:
        out.append([at, int(last)])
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
        self.dropped_frames = IndexSet()  # pulse indices
        self.camera_gaps = IndexSet()  # camera indices
        self.unpaired_frames = IndexSet()  # camera indices
        self.suspect_frames = IndexSet()  # camera indices
        self._unpaired_since_pair = IndexSet()  # camera indices of the frames left unpaired since the last pair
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
            message = str(exc)
            try:
                self.box.close()  # its I/O thread and port too, not only the camera
            finally:
                self.inner.close()
            raise SourceError(message) from None

    def read(self) -> CapturedFrame | None:
        f = self.inner.read()
        if f is None:  # no frame yet (capture.source.READ_WAIT_S): nothing to pair
            return None
        first_missing = 0 if self._last_camera is None else self._last_camera + 1
        self.camera_gaps.add(first_missing, f.index - 1)  # nothing unless the index jumped (or starts above 0)
        self._last_camera = f.index
        out, pr = pair(f, self.box, self.pairer, self.max_wait_s)
        self.last_pairing = pr
        if not pr:
            self.unpaired_frames.add(f.index)
            self._unpaired_since_pair.add(f.index)
            log.debug("frame %d unpaired: %s", f.index, pr.reason)
            if self._last_jump is not None:
                self.suspect_frames.add(self._last_jump)
                log.warning("frame %d may be labelled one pulse late (its stamp late, not a missed trigger)", self._last_jump)
            self._last_jump = None
        else:
            self._count_dropped(f.index, pr)
            self.paired += 1
            self.inferred += pr.inferred
            self._last_jump = f.index if pr.skipped and f.index == (self._paired_camera + 1 if self._paired_camera is not None else -1) else None
            self._paired_camera = f.index
        return out

    def _count_dropped(self, camera_index: int, pr) -> None:
        """Count the pulses skipped by the pairing ``pr`` of frame ``camera_index`` that got no frame at all.

        Each frame left unpaired since the last pair takes the pulse its camera index gives, counted back
        from this pair (module docstring); the skipped pulses left over are dropped frames.
        """
        if pr.skipped:
            taken = [[pr.trigger - (camera_index - a), pr.trigger - (camera_index - b)]
                     for a, b in self._unpaired_since_pair.ranges()]
            for a, b in without_ranges(pr.skipped.start, pr.skipped.stop - 1, taken):
                self.dropped_frames.add(a, b)
        self._unpaired_since_pair.clear()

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
            "dropped_frame_pulses": self.dropped_frames.ranges(),
            "camera_gaps": len(self.camera_gaps),
            "camera_gap_frames": self.camera_gaps.ranges(),
            "missed_pulses": len(missed),
            "missed_pulse_indices": index_ranges(missed),
            "unpaired_frames": len(self.unpaired_frames),
            "unpaired_frame_indices": self.unpaired_frames.ranges(),
            "suspect_frames": len(self.suspect_frames),
            "suspect_frame_indices": self.suspect_frames.ranges(),
            "latency_ns": self.pairer.latency_ns,
            "acquisitions": [dict(a) for a in self.pairer.acquisitions],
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
