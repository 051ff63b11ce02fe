"""Camera frames paired with trigger pulses by sequence and interval: a pulse with no frame is a
dropped frame, a frame that matches no pulse is unpaired (``trigger = -1``), never guessed."""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from capture.trigger.box import TriggerBox

#: every module of the package logs as ``capture.trigger``
log = logging.getLogger("capture.trigger")


@dataclass
class Pairing:
    """The pulse a frame was paired with: truthy when paired.

    Attributes
    ----------
    trigger : int
        Global pulse index, -1 when unpaired.
    t_exposure_ns : int
        The pulse instant (CLOCK_MONOTONIC ns) when paired, else the frame's own stamp.
    reason : str
        Why a frame was not paired (empty when it was).
    inferred : bool
        The pulse's report was lost; its time is interpolated.
    skipped : range
        Global indices of the pulses passed over since the previous pairing (``last paired + 1`` to
        ``trigger - 1``, computed from the indices, so exact however long the gap; empty when unpaired).
        No frame was paired with them: each is a dropped frame or the pulse of a frame left unpaired
        (:class:`capture.triggered.TriggeredSource` tells the two apart).
    bound_ns : float
        Error bound of ``t_exposure_ns`` from the clock fit (nan when unknown or unpaired).
    """

    trigger: int
    t_exposure_ns: int
    reason: str = ""
    inferred: bool = False
    skipped: range = range(0)
    bound_ns: float = float("nan")

    def __bool__(self) -> bool:
        return self.trigger >= 0


class PulsePairer:
    """Pair frames with trigger pulses by sequence and interval; never guess.

    A frame carries its camera index and its own stamp ``t_frame_ns`` (driver timestamp or arrival),
    which lags its exposure by a latency that the pairer learns (median of recent pairs). The frame's
    exposure is expected at ``t_frame_ns - latency``.

    1. The pulse the camera index predicts (the last paired pulse plus the camera index step since that
       frame) is taken when it lies within ``sequence_tolerance`` periods of the expected exposure.
    2. Otherwise (the camera missed a trigger, or a report was lost) the nearest pulse within
       ``tolerance`` periods is taken, provided no second pulse lies within ``1 - tolerance`` periods
       (irregular pulses) and the stamps are steady: at least 8 pairs so far, and the range of recent
       latencies below ``steady`` periods. Stamps that jitter by a good part of a period (arrival times of a process that falls
       behind) cannot tell a missed trigger from a frame one period late, so then the frame is left
       unpaired. Driver timestamps (V4L2) are steady; a simulated camera should stamp its frames as a
       driver does (true exposure plus a fixed readout), not with its arrival time.
    3. Otherwise the frame is unpaired. After ``reacquire_after`` unpaired frames in a row the latency is
       learnt again.

    While the latency is not known (the first frame of a run, or after a re-learn) a frame is *acquired*:

    - after a re-learn a previous pairing exists, so the pulse the camera index predicts (the last
      paired pulse plus the camera index step since that frame) is taken when it is known and
      plausible: before the frame's stamp and within ``max_latency_ns`` of it. When it is not reported
      yet but would be plausible on the nominal period (reports held up), the frame is left unpaired
      rather than guessed, for at most ``reacquire_after`` frames in a row; when it is known to be
      implausible (the sequence broke: pulses the host never heard, a camera restart), the rule below
      applies;
    - at the first frame of a run there is no previous pairing, and the choice is genuinely ambiguous:
      with periodic pulses and an unknown latency, a camera that missed the first k pulses looks
      exactly like one with k periods more latency. The frame pairs with the *earliest* pulse after
      the last one paired that lies before its stamp and within ``max_latency_ns``.

    Every acquisition is recorded in :attr:`acquisitions` (camera index, pulse, learnt latency, how many
    pulses were plausible, the rule), and an ambiguous one (more than one plausible pulse by the
    earliest rule) is logged as a warning naming the latency, to compare with the camera's known one.

    Parameters
    ----------
    period_ns : float
        Nominal pulse period (ns), > 0.
    tolerance, sequence_tolerance, steady : float
        Fractions of a period.
    max_latency_ns : int
        Longest plausible exposure-to-stamp latency.
    latency_window : int
        Pairs in the running latency median.
    reacquire_after : int
        Unpaired frames in a row before the latency is learnt again.

    Attributes
    ----------
    acquisitions : deque of dict
        The last ``ACQUISITIONS_KEPT`` acquisitions, oldest first: ``camera`` (camera index), ``pulse``
        (global pulse index), ``latency_ms`` (the latency learnt from it), ``candidates`` (pulses that were
        plausible: before the stamp, within ``max_latency_ns``) and ``rule`` (``"sequence"`` or
        ``"earliest"``).
    """

    ACQUISITIONS_KEPT = 16

    def __init__(self, period_ns: float, tolerance: float = 0.45, sequence_tolerance: float = 0.6,
                 max_latency_ns: int = 200_000_000, latency_window: int = 31, steady: float = 0.25,
                 reacquire_after: int = 8):
        if not period_ns > 0:
            raise ValueError(f"period_ns: expected > 0, got {period_ns!r}")
        if not 0 < tolerance <= 0.5:
            raise ValueError(f"tolerance: expected in (0, 0.5], got {tolerance!r}")
        if reacquire_after < 1:
            raise ValueError(f"reacquire_after: expected >= 1, got {reacquire_after!r}")
        self.period_ns = float(period_ns)
        self.tolerance = float(tolerance)
        self.sequence_tolerance = float(sequence_tolerance)
        self.steady = float(steady)
        self.max_latency_ns = int(max_latency_ns)
        self.reacquire_after = int(reacquire_after)
        self._lat: deque = deque(maxlen=int(latency_window))
        self.acquisitions: deque = deque(maxlen=self.ACQUISITIONS_KEPT)
        self.reset()

    def reset(self) -> None:
        self.last_trigger = -1
        self.last_camera = None  # camera index of the last paired frame
        self.unpaired_run = 0
        self._holds = 0  # frames in a row left unpaired waiting for the pulse the camera index predicts
        self._lat.clear()

    @property
    def latency_ns(self) -> float | None:
        """Median exposure-to-stamp latency of recent pairs (None before the first pair)."""
        return float(np.median(self._lat)) if self._lat else None

    @property
    def latency_spread_ns(self) -> float:
        """Range (largest minus smallest) of recent latencies (0 with fewer than 3 pairs)."""
        if len(self._lat) < 3:
            return 0.0
        return float(max(self._lat) - min(self._lat))

    def expected_exposure_ns(self, t_frame_ns: int) -> int | None:
        lat = self.latency_ns
        return None if lat is None else int(t_frame_ns - lat)

    def pair(self, camera_index: int, t_frame_ns: int, pulses: list) -> Pairing:
        """Pair one frame.

        Parameters
        ----------
        camera_index : int
            The frame's camera index (gaps are frames the driver dropped).
        t_frame_ns : int
            The frame's own stamp (CLOCK_MONOTONIC ns).
        pulses : list of (index, t_ns, reported) or (index, t_ns, reported, bound_ns)
            Known pulses after the last one paired, index order, times mapped to host ns.
        """
        pulses = [p for p in pulses if p[0] > self.last_trigger]
        choice = None
        lat = self.latency_ns
        if lat is None:
            choice, reason = self._acquire(camera_index, t_frame_ns, pulses)
        else:
            choice, reason = self._match(camera_index, t_frame_ns - lat, pulses)
            reason = f"{reason}; latency {lat / 1e6:.3f} ms"
        if choice is None:
            self.unpaired_run += 1
            if self.unpaired_run >= self.reacquire_after:
                self._lat.clear()  # learn the latency again from the next frame
                self.unpaired_run = 0
            return Pairing(-1, int(t_frame_ns), reason)
        skipped = range(self.last_trigger + 1, int(choice[0]))  # from the indices: exact however long the gap
        self.last_trigger = choice[0]
        self.last_camera = camera_index
        self.unpaired_run = self._holds = 0
        self._lat.append(t_frame_ns - choice[1])
        bound = float(choice[3]) if len(choice) > 3 else float("nan")
        return Pairing(choice[0], int(choice[1]), "", inferred=not choice[2], skipped=skipped, bound_ns=bound)

    def _acquire(self, camera_index: int, t_frame_ns: int, pulses: list):
        """(pulse or None, reason) for a frame while the latency is unknown; records the acquisition.

        See the class docstring: the pulse the camera index predicts from the last pairing when there is
        one and it is plausible, else the earliest plausible pulse.
        """
        plausible = [p for p in pulses if p[1] <= t_frame_ns and t_frame_ns - p[1] <= self.max_latency_ns]
        choice, rule = None, "earliest"
        if self.last_camera is not None and self.last_trigger >= 0:
            predicted = self.last_trigger + max(1, camera_index - self.last_camera)
            choice = next((p for p in plausible if p[0] == predicted), None)
            if choice is not None:
                rule = "sequence"
            elif pulses and pulses[-1][0] < predicted and self._holds < self.reacquire_after:
                newest = pulses[-1]
                t_predicted = newest[1] + (predicted - newest[0]) * self.period_ns
                if t_predicted <= t_frame_ns:
                    self._holds += 1
                    return None, (f"pulse {predicted} (the camera index's, from frame {self.last_camera} on pulse "
                                  f"{self.last_trigger}) not reported yet; latency being learnt again")
        if choice is None and plausible:
            choice = plausible[0]
        if choice is None:
            return None, f"no pulse before the frame within max latency ({self.max_latency_ns / 1e6:g} ms)"
        latency_ms = (t_frame_ns - choice[1]) / 1e6
        self.acquisitions.append({"camera": int(camera_index), "pulse": int(choice[0]),
                                  "latency_ms": round(latency_ms, 3), "candidates": len(plausible), "rule": rule})
        if rule == "earliest" and len(plausible) > 1:
            others = ", ".join(f"{(t_frame_ns - p[1]) / 1e6:.3f}" for p in plausible[1:4])
            log.warning("trigger: frame %d acquired pulse %d with a latency of %.3f ms, the earliest of %d plausible "
                        "pulses (the others give %s%s ms); if the camera's latency is known to be shorter, it missed "
                        "the first triggers and its labels are off by whole periods", camera_index, choice[0],
                        latency_ms, len(plausible), others, ", ..." if len(plausible) > 4 else "")
        return choice, ""

    def _match(self, camera_index: int, t_exp: float, pulses: list):
        """(pulse or None, reason) for a frame expected to have been exposed at ``t_exp``."""
        period = self.period_ns
        if self.last_camera is not None and self.last_trigger >= 0:
            predicted = self.last_trigger + max(1, camera_index - self.last_camera)
            for p in pulses:
                if p[0] == predicted and abs(p[1] - t_exp) <= self.sequence_tolerance * period:
                    return p, ""
        if not pulses:
            return None, "no pulses known"
        ranked = sorted(pulses, key=lambda p: abs(p[1] - t_exp))
        best = ranked[0]
        where = f"nearest: pulse {best[0]} at {(best[1] - t_exp) / 1e6:+.3f} ms"
        if abs(best[1] - t_exp) > self.tolerance * period:
            return None, f"no pulse within {self.tolerance * period / 1e6:.3f} ms of the expected exposure ({where})"
        if len(ranked) > 1 and abs(ranked[1][1] - t_exp) < (1 - self.tolerance) * period:
            return None, (f"ambiguous: {where}, and pulse {ranked[1][0]} at {(ranked[1][1] - t_exp) / 1e6:+.3f} ms "
                          "(irregular pulses)")
        spread = self.latency_spread_ns
        if len(self._lat) < 8:
            return None, f"too few pairs yet ({len(self._lat)}) to trust a jump over a pulse ({where})"
        if spread > self.steady * period:
            return None, (f"stamps too unsteady ({spread / 1e6:.3f} ms spread) to tell a missed trigger from a late "
                          f"frame ({where})")
        return best, ""


# ----------------------------------------------------------------------------------------------
# the box


def pair(frame, box: TriggerBox, pairer: PulsePairer, max_wait_s: float = 0.5):
    """Pair one camera frame with its pulse: the frame with ``t_exposure_ns`` and ``trigger`` set.

    Waits (at most ``max_wait_s``, not at all while the box is away) until the box has reported a pulse
    at or after the frame's expected exposure, so a frame that arrives before its pulse report is not
    left unpaired.

    Parameters
    ----------
    frame : capture.source.CapturedFrame
        As the camera gave it: ``t_exposure_ns`` is its own stamp (driver timestamp or arrival).
    box : TriggerBox
    pairer : PulsePairer
        Keeps the state between frames (last pulse, latency).

    Returns
    -------
    (CapturedFrame, Pairing)
        The frame stamped with the pulse instant and global pulse index, or unchanged with
        ``trigger = -1`` when no pulse matches; and the pairing, which says why and which pulses it passed.
    """
    from capture.source import CapturedFrame

    t_ref = int(frame.t_exposure_ns)
    expected = pairer.expected_exposure_ns(t_ref)
    if expected is None:
        wait_for = t_ref - pairer.max_latency_ns
    else:
        wait_for = expected - int(pairer.tolerance * pairer.period_ns)
    box.wait_for_pulse(wait_for, max_wait_s)
    pr = pairer.pair(frame.index, t_ref, box.pulse_times(pairer.last_trigger))
    if not pr:
        return CapturedFrame(frame.pixels, frame.index, frame.t_exposure_ns, frame.t_captured_ns, -1), pr
    return CapturedFrame(frame.pixels, frame.index, pr.t_exposure_ns, frame.t_captured_ns, pr.trigger), pr
