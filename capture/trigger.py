"""The serial trigger box, host side: line protocol, clock fit, pulse log and frame-to-pulse pairing.

The box (``capture/firmware/vfish_trigger``, protocol in ``capture/firmware/PROTOCOL.md``) fires the
camera's trigger input at a rate the host sets and reports every pulse as ``P <index> <t_us>`` with its
own microsecond clock. The host

- maps box microseconds to CLOCK_MONOTONIC nanoseconds with a running linear fit (:class:`ClockFit`)
  of ``PING``/``PONG`` round trips (offset, drift, residual and an error bound are reported);
- keeps a log of pulses (:class:`PulseLog`): a gap in the reported indices is a *missed pulse* (a
  report lost on the way; the box fires every index), whose box time is interpolated from its
  neighbours and flagged;
- pairs each camera frame with its pulse (:class:`PulsePairer`) by sequence and interval, so the frame's
  ``t_exposure_ns`` is the pulse instant and its ``trigger`` the pulse index; a pulse that gets no frame
  is a *dropped frame*, a frame that matches no pulse is *unpaired* (``trigger = -1``), never guessed;
- reconnects with back-off when the port goes away (:class:`TriggerBox`), and syncs again when the box
  restarts under it (it greets at boot, or its index or clock goes back). Each connection is an
  *epoch*: the box restarts its index at 0 on ``START`` and may have rebooted, so the clock fit starts
  again and pulse indices of the new epoch continue after the last one of the previous epoch (global
  indices never repeat). Frames exposed while the box was unreachable match no pulse and stay unpaired.

Only this module (and the serial port it opens) talks to pyserial.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from rig.errors import VfishError

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1


class TriggerError(VfishError):
    """The trigger box cannot be opened, does not answer, or answered what it should not."""


# ----------------------------------------------------------------------------------------------
# protocol


@dataclass(frozen=True)
class Message:
    """One parsed line from the box.

    Attributes
    ----------
    kind : str
        ``"P"`` pulse, ``"E"`` input edge, ``"PONG"``, ``"OK"``, ``"ERR"``, ``"VFT"`` (hello), ``"L"``
        (lines lost by the box), ``"STATUS"``.
    fields : tuple of str
        The remaining space-separated fields.
    """

    kind: str
    fields: tuple


def parse_line(line: str) -> Message:
    """Parse one protocol line (without its newline).

    Raises
    ------
    ValueError
        For an empty line, an unknown kind or a malformed pulse/edge/pong line (naming the line).
    """
    parts = line.strip().split()
    if not parts:
        raise ValueError("line: empty")
    kind, rest = parts[0], tuple(parts[1:])
    expected = {"P": 2, "E": 3, "PONG": 2, "L": 1}
    if kind in expected:
        if len(rest) != expected[kind] or not all(_is_int(f) for f in rest):
            raise ValueError(f"line {line!r}: expected {kind} followed by {expected[kind]} integers")
    elif kind not in ("OK", "ERR", "VFT", "STATUS"):
        raise ValueError(f"line {line!r}: unknown message {kind!r}")
    return Message(kind, rest)


def _is_int(s: str) -> bool:
    return s.lstrip("-").isdigit()


def format_rate(rate_hz: float) -> str:
    """The ``RATE`` command for a pulse rate in Hz (sent as integer millihertz)."""
    if not (0.001 <= rate_hz <= 10_000.0):
        raise ValueError(f"rate_hz: expected 0.001 to 10000 Hz, got {rate_hz!r}")
    return f"RATE {int(round(rate_hz * 1000))}"


# ----------------------------------------------------------------------------------------------
# clock fit


@dataclass
class FitResult:
    """A fit of box microseconds to host CLOCK_MONOTONIC nanoseconds: ``t_ns = t0_ns + slope * (box_us - x0_us)``.

    Falsy when there was no usable fit; ``reason`` then says why.

    Attributes
    ----------
    ok : bool
    reason : str
    x0_us, t0_ns : int
        Reference point of the fit (box µs, host ns).
    slope : float
        Host ns per box µs (1000 for a perfect box clock).
    drift_ppm : float
        How fast the box clock runs, in parts per million (positive: the box clock runs fast).
    offset_ns : int
        Host time at box time 0 (``t_ns(0)``).
    residual_ns : float
        RMS of the fit residuals of the samples used.
    bound_ns : float
        Error bound of a mapped time within the samples' span: the largest residual plus the largest half
        round trip of the samples used (each sample's box time lies within its round trip, and the error
        of a line is linear in between). Outside the span it grows: :meth:`bound_at`.
    n : int
        Samples used.
    x_min_us, x_max_us : int
        Box-time span of the samples used.
    """

    ok: bool
    reason: str = ""
    x0_us: int = 0
    t0_ns: int = 0
    slope: float = 1000.0
    drift_ppm: float = 0.0
    offset_ns: int = 0
    residual_ns: float = float("nan")
    bound_ns: float = float("nan")
    n: int = 0
    x_min_us: int = 0
    x_max_us: int = 0

    def __bool__(self) -> bool:
        return self.ok

    def bound_at(self, box_us) -> float:
        """Error bound (ns) of the mapped time of ``box_us``: ``bound_ns`` within the samples' span, and
        ``bound_ns * (1 + 2 d / span)`` at a distance ``d`` outside it (a linear error bounded at both ends)."""
        span = self.x_max_us - self.x_min_us
        d = max(self.x_min_us - int(box_us), int(box_us) - self.x_max_us, 0)
        if span <= 0:
            return float("inf")
        return float(self.bound_ns * (1.0 + 2.0 * d / span))

    def to_ns(self, box_us) -> int:
        """Host CLOCK_MONOTONIC ns of a box time (µs)."""
        return int(self.t0_ns + round(self.slope * (int(box_us) - self.x0_us)))

    def as_dict(self) -> dict:
        return {
            "ok": self.ok, "reason": self.reason, "offset_ns": self.offset_ns, "drift_ppm": self.drift_ppm,
            "residual_ns": self.residual_ns, "bound_ns": self.bound_ns, "n": self.n,
        }


class ClockFit:
    """Running linear fit of box µs -> host CLOCK_MONOTONIC ns from round trips.

    A sample is a ``PING`` sent at host ``t_send_ns`` answered by ``PONG`` with box time ``box_us``
    received at ``t_recv_ns``: the box read its clock somewhere in between, estimated at the midpoint
    with an error of at most half the round trip. The fit uses the last ``window`` samples, of which
    the better half by round trip (the ones least delayed by the USB stack and the scheduler).

    Parameters
    ----------
    window : int
        Samples kept (>= 2).
    prior_ppm : float
        Slope prior of :func:`fit_clock` (0: none).
    """

    def __init__(self, window: int = 200, prior_ppm: float = 3000.0):
        if window < 2:
            raise ValueError(f"window: expected >= 2, got {window!r}")
        self.window = int(window)
        self.prior_slope = 1000.0
        self.prior_ppm = float(prior_ppm)
        self._samples: deque = deque(maxlen=self.window)
        self._fit = FitResult(False, "no round trips yet")
        self._lock = threading.Lock()

    def reset(self, prior_slope: float | None = None) -> None:
        """Forget every sample (a new connection: the box may have rebooted).

        ``prior_slope``: the slope the last fit found (the box's resonator is the same), as the new prior.
        """
        with self._lock:
            if prior_slope is not None:
                self.prior_slope = float(prior_slope)
            self._samples.clear()
            self._fit = FitResult(False, "no round trips yet")

    def add(self, box_us: int, t_send_ns: int, t_recv_ns: int) -> FitResult:
        """Add one round trip and refit; returns the new fit."""
        if t_recv_ns < t_send_ns:
            raise ValueError(f"t_recv_ns: expected >= t_send_ns, got {t_recv_ns} < {t_send_ns}")
        with self._lock:
            self._samples.append((int(box_us), (int(t_send_ns) + int(t_recv_ns)) // 2, (int(t_recv_ns) - int(t_send_ns)) / 2))
            self._fit = fit_clock(np.array(self._samples, dtype=float).reshape(-1, 3), self.prior_slope, self.prior_ppm)
            return self._fit

    @property
    def result(self) -> FitResult:
        with self._lock:
            return self._fit

    def __len__(self) -> int:
        return len(self._samples)


def fit_clock(samples: np.ndarray, prior_slope: float = 1000.0, prior_ppm: float = 3000.0) -> FitResult:
    """Line through round-trip samples: least squares, with a prior on the slope.

    Right after connecting, the samples span a few tens of ms and a free slope would be wild (a 1 ms
    round trip over 40 ms is a 2.5 % slope error), so the slope has a Gaussian prior: ``prior_slope``
    (nominal 1000 ns per box µs, or the drift measured on the previous connection) with a standard
    deviation of ``prior_ppm`` (a 16 MHz ceramic resonator is within a few thousand ppm). The samples'
    noise is taken as their median half round trip. Over seconds the data decide alone.

    Parameters
    ----------
    samples : ndarray, shape (n, 3), float
        Columns box µs, host midpoint ns, half round trip ns.
    prior_slope : float
        Host ns per box µs expected before any data.
    prior_ppm : float
        Standard deviation of the prior in ppm; 0 for plain least squares.

    Returns
    -------
    FitResult
        Falsy with a reason for fewer than 2 samples or all samples at one box time.
    """
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3:
        raise ValueError(f"samples: expected shape (n, 3), got {samples.shape}")
    if prior_ppm < 0:
        raise ValueError(f"prior_ppm: expected >= 0, got {prior_ppm!r}")
    if len(samples) < 2:
        return FitResult(False, f"{len(samples)} round trip(s), need 2")
    half = samples[:, 2]
    keep = half <= np.median(half) if len(samples) >= 6 else np.ones(len(samples), bool)
    s = samples[keep]
    x0, t0 = s[0, 0], s[0, 1]
    x = s[:, 0] - x0
    y = s[:, 1] - t0
    if np.ptp(x) <= 0:
        return FitResult(False, "every round trip at the same box time")
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    sxy = float(np.sum((x - xm) * (y - ym)))
    if prior_ppm > 0:
        noise = max(float(np.median(s[:, 2])), 1000.0)  # ns
        tau = prior_ppm * 1e-6 * prior_slope  # ns per µs
        w_data, w_prior = 1.0 / noise**2, 1.0 / tau**2
        slope = (sxy * w_data + prior_slope * w_prior) / (sxx * w_data + w_prior)
    else:
        slope = sxy / sxx
    intercept = ym - slope * xm
    res = y - (intercept + slope * x)
    t0_ns = int(round(t0 + intercept))
    fit = FitResult(
        True,
        x0_us=int(x0),
        t0_ns=t0_ns,
        slope=float(slope),
        drift_ppm=float((1000.0 / slope - 1.0) * 1e6),
        residual_ns=float(np.sqrt(np.mean(res**2))),
        bound_ns=float(np.max(np.abs(res)) + np.max(s[:, 2])),
        n=int(len(s)),
        x_min_us=int(s[:, 0].min()),
        x_max_us=int(s[:, 0].max()),
    )
    fit.offset_ns = fit.to_ns(0)
    return fit


# ----------------------------------------------------------------------------------------------
# pulse log


@dataclass
class Pulse:
    """One trigger pulse.

    Attributes
    ----------
    index : int
        Global pulse index: the box's index plus the base of its epoch (never repeats across reconnects).
    box_us : int
        The box's clock at the pulse (interpolated for a missed report).
    epoch : int
        Connection the pulse belongs to (0, 1, ...).
    reported : bool
        False for a pulse whose report was lost (inferred from an index gap).
    t_arrival_ns : int
        When its report reached the host (0 when inferred).
    conn : int
        Connection (serial port session) it was reported on: its box clock is mapped by that
        connection's clock fit.
    """

    index: int
    box_us: int
    epoch: int
    reported: bool = True
    t_arrival_ns: int = 0
    conn: int = 0


class PulseLog:
    """Thread-safe log of the pulses of all epochs, in index order, with missed reports filled in.

    Parameters
    ----------
    period_us : float
        Nominal pulse period in box µs (for interval checks).
    keep : int
        Pulses kept for pairing (older ones are forgotten; counts stay).
    interval_tolerance : float
        A reported interval differing from the nominal one by more than this fraction is logged.
    """

    def __init__(self, period_us: float = 0.0, keep: int = 20000, interval_tolerance: float = 0.25):
        self.period_us = float(period_us)
        self.keep = int(keep)
        self.interval_tolerance = float(interval_tolerance)
        self.pulses: deque = deque(maxlen=self.keep)
        self.missed: list[int] = []  # global indices whose report never arrived
        self.bad_intervals: list[tuple[int, float]] = []  # (global index, interval µs)
        self.epoch = -1
        self.base = 0  # global index of box index 0 in the current epoch
        self.next_global = 0
        self.reported = 0
        self.cond = threading.Condition()

    def new_epoch(self) -> int:
        """Start a new epoch: box indices restart at 0 and continue the global count."""
        with self.cond:
            self.epoch += 1
            self.base = self.next_global
            self.cond.notify_all()
            return self.epoch

    def add(self, box_index: int, box_us: int, t_arrival_ns: int, conn: int = 0) -> list[int]:
        """Log a reported pulse; returns the global indices of reports found missing before it."""
        with self.cond:
            g = self.base + int(box_index)
            last = self.pulses[-1] if self.pulses and self.pulses[-1].epoch == self.epoch else None
            missing: list[int] = []
            if g < self.next_global:
                log.warning("trigger box: pulse %d reported out of order (expected %d), ignored", g, self.next_global)
                return missing
            if last is not None and g > last.index + 1:
                n = g - last.index
                anchor = self._anchor_us(box_index=int(box_index), box_us=int(box_us))
                for k in range(1, n):
                    if anchor is not None:  # on the box's schedule: robust to one late neighbour
                        bt = int(round(anchor + (last.index + k - self.base) * self.period_us))
                    else:
                        bt = int(round(last.box_us + (box_us - last.box_us) * k / n))
                    self.pulses.append(Pulse(last.index + k, bt, self.epoch, reported=False, conn=conn))
                    missing.append(last.index + k)
                self.missed.extend(missing)
            elif last is None and g > self.base:
                missing = list(range(self.base, g))  # the first reports of this epoch were lost; times unknown
                self.missed.extend(missing)
            if last is not None and self.period_us > 0:
                interval = (box_us - last.box_us) / (g - last.index)
                if abs(interval - self.period_us) > self.interval_tolerance * self.period_us:
                    self.bad_intervals.append((g, float(interval)))
            self.pulses.append(Pulse(g, int(box_us), self.epoch, True, int(t_arrival_ns), int(conn)))
            self.next_global = g + 1
            self.reported += 1
            self.cond.notify_all()
            return missing

    def _anchor_us(self, box_index: int, box_us: int, n: int = 15) -> float | None:
        """Box time of index 0 of this epoch on the box's fixed schedule (``t_k = anchor + k * period``).

        The median over the newest reported pulses of this epoch (and the one just reported), so one late
        pulse does not move it; None without a nominal period or with fewer than 3 pulses.
        """
        if self.period_us <= 0:
            return None
        values = [box_us - box_index * self.period_us]
        for p in reversed(self.pulses):
            if p.epoch != self.epoch or len(values) > n:
                break
            if p.reported:
                values.append(p.box_us - (p.index - self.base) * self.period_us)
        return float(np.median(values)) if len(values) >= 3 else None

    def snapshot(self, after_index: int = -1, limit: int = 1024) -> list[Pulse]:
        """The pulses with a global index above ``after_index``, oldest first; at most the newest ``limit``.

        Walks back from the newest pulse, so the usual call (a few pulses since the last pairing) is cheap.
        """
        out = []
        with self.cond:
            for p in reversed(self.pulses):
                if p.index <= after_index or len(out) >= limit:
                    break
                out.append(p)
        out.reverse()
        return out

    def last(self) -> Pulse | None:
        with self.cond:
            return self.pulses[-1] if self.pulses else None


# ----------------------------------------------------------------------------------------------
# pairing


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


@dataclass
class Edge:
    """An input edge the box reported (photodiode on channel 0, aux on 1; level 1 rising, 0 falling).

    ``t_ns`` is its CLOCK_MONOTONIC time through the clock fit when it arrived (0 without a fit yet).
    """

    channel: int
    level: int
    box_us: int
    epoch: int
    t_ns: int = 0


def _open_serial(port: str, baud: int):
    import serial

    return serial.Serial(port, baud, timeout=0.02, write_timeout=0.5)


class TriggerBox:
    """The trigger box on a serial port: set the rate, start, stop, and log pulses and edges.

    One I/O thread owns the port: it sends ``HELLO`` until the box answers (an Arduino Uno reboots when
    its port opens, for about 1.5 s), then ``PING`` every ``ping_interval_s`` for the clock fit; when the
    port goes away it reopens it with exponential back-off and restores the wanted state (rate, running)
    in a new epoch. The back-off carries over lost-and-reopened cycles (a port that opens but fails on
    every read is reopened at ``backoff_s[0]``, then twice that, ... up to ``backoff_s[1]``) and starts
    again only once the box has answered on the new connection (its ``HELLO`` reply or a ``PONG``); the
    warning about it is logged once per back-off step, then at most once a minute.
    ``reconnects`` counts the reopened connections on which the box answered.

    A greeting (``VFT``) that answers no ``HELLO``, after the first one on a connection, is the box
    booting again under the open port (watchdog, brown-out), started or not: a new clock and epoch.

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyACM0``, or the simulated box's pty link).
    baud : int
        Baud rate.
    ping_interval_s : float
        Round trips for the clock fit.
    sync_pings : int
        Round trips collected after (re)connecting before ``START`` is sent.
    reconnect : bool
        Reopen the port when it goes away.
    backoff_s : (float, float)
        First and longest wait between reopen attempts.
    reply_timeout_s : float
        How long ``open`` and ``start`` wait for the box (``start`` also allows the sync round trips:
        ``reply_timeout_s + sync_pings * ping_interval_s``). ``close`` waits at most
        ``CLOSE_STOP_WAIT_S`` for ``STOP`` to be confirmed.
    serial_factory : callable, optional
        ``(port, baud) -> serial-like`` (tests).
    """

    CLOSE_STOP_WAIT_S = 0.3  # a node must stop within 1 s of SIGTERM
    CLOSE_JOIN_S = 0.25  # per join of the I/O thread in close (it reads with a 0.02 s timeout)
    HELLO_REPLY_WINDOW_S = 0.5  # a greeting this soon after a HELLO may be its reply
    REPEAT_WARNING_S = 60.0  # at the longest back-off, the reconnect warning at most this often

    def __init__(self, port: str, baud: int = 115200, *, ping_interval_s: float = 0.05, sync_pings: int = 8,
                 reconnect: bool = True, backoff_s: tuple = (0.05, 2.0), reply_timeout_s: float = 4.0,
                 clock_window: int = 200, serial_factory=None):
        if not port:
            raise ValueError("port: expected a serial device path")
        if ping_interval_s <= 0:
            raise ValueError(f"ping_interval_s: expected > 0, got {ping_interval_s!r}")
        self.port = str(port)
        self.baud = int(baud)
        self.ping_interval_s = float(ping_interval_s)
        self.sync_pings = int(sync_pings)
        self.reconnect = bool(reconnect)
        self.backoff_s = (float(backoff_s[0]), float(backoff_s[1]))
        self.reply_timeout_s = float(reply_timeout_s)
        self.serial_factory = serial_factory or _open_serial
        self.clock = ClockFit(clock_window)
        self.pulses = PulseLog()
        self.edges: deque = deque(maxlen=10000)
        self.version = ""
        self.rate_hz = 0.0
        self.reconnects = 0
        self.reboots = 0
        self.epoch_starts: list[int] = []  # global index of the first pulse of each started epoch
        self.box_lost_lines = 0
        self.bad_lines = 0
        self.error = ""
        self._want_running = False
        self._started_epoch = -1
        self._serial = None
        self._connected = threading.Event()
        self._hello = threading.Event()
        self._started = threading.Event()
        self._stopped = threading.Event()
        self._stop_thread = threading.Event()
        self._write_lock = threading.Lock()
        self._pings: dict = {}
        self._hello_conn = -1
        self.hello_interval_s = 0.25
        self._old_fits: dict = {}
        self._conn = 0
        self._start_lock = threading.Lock()
        self._start_sent = -1
        self._ping_token = 0
        self._epoch_pongs = 0
        self._thread = None
        self._hellos: deque = deque(maxlen=64)  # send times (monotonic s) of HELLOs on this connection
        self._answered = False  # the box answered on the current connection (HELLO reply or PONG)
        self._reopened = False  # the current connection is a reopen (not the one open() made)
        self._reopen_wait_s = 0.0  # wait before the next reopen: grows until the box answers again
        self._warned_wait_s = None  # back-off step of the last reconnect warning
        self._next_warning = 0.0
        self._suppressed = 0
        self._lost_lock = threading.Lock()

    # -- public -----------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port and check that a vfish trigger box answers ``HELLO``.

        Raises
        ------
        TriggerError
            One line: the port cannot be opened, or nothing answered in ``reply_timeout_s``.
        """
        self._connect_once(raise_errors=True)
        self._reopened = False
        self._reopen_wait_s = 0.0
        self._stop_thread.clear()
        self._thread = threading.Thread(target=self._run, name="trigger-box", daemon=True)
        self._thread.start()
        if not self._hello.wait(self.reply_timeout_s):
            self.close()
            raise TriggerError(f"trigger box {self.port}: no answer to HELLO within {self.reply_timeout_s:g} s "
                               "(wrong port or baud, or not a vfish trigger box?)")

    def start(self, rate_hz: float) -> None:
        """Set the pulse rate and start pulses; waits until the box confirms."""
        cmd = format_rate(rate_hz)
        self.rate_hz = float(rate_hz)
        self.pulses.period_us = 1e6 / self.rate_hz
        with self._start_lock:
            self._want_running = True
            self._started.clear()
            self._started_epoch = -1
            self._start_sent = -1
        if self._connected.is_set():
            self._send(cmd)
            self._maybe_start()
        wait = self.reply_timeout_s + self.sync_pings * self.ping_interval_s
        if not self._started.wait(wait):
            with self._start_lock:
                self._want_running = False  # nobody waits for it any more: the I/O thread must not start it
            why = self._start_failure()
            if self._connected.is_set():
                self._send("STOP")  # in case START got through and only its reply was lost
            raise TriggerError(f"trigger box {self.port}: START not confirmed within {wait:.3g} s ({why})")

    def _start_failure(self) -> str:
        """Why ``START`` was not confirmed, in a few words."""
        if not self._connected.is_set():
            return "the port is not connected"
        if self._epoch_pongs < self.sync_pings:
            return f"{self._epoch_pongs} of {self.sync_pings} clock round trips answered"
        return "START sent, no OK START"

    def stop(self, timeout_s: float | None = None) -> bool:
        """Stop pulses; waits up to ``timeout_s`` (default ``reply_timeout_s``) for the box to confirm.

        Returns True when the box confirmed (or the port is not connected: nothing to stop).
        """
        self._want_running = False
        self._stopped.clear()
        if not self._connected.is_set():
            return True
        self._send("STOP")
        return self._stopped.wait(self.reply_timeout_s if timeout_s is None else float(timeout_s))

    def close(self) -> None:
        """Stop pulses if running, end the I/O thread and close the port, in well under a second.

        Waits at most ``CLOSE_STOP_WAIT_S`` for ``OK STOP`` (a hung box is logged, not waited for), then
        ends the I/O thread (joined for at most ``2 * CLOSE_JOIN_S``) and closes the port.
        """
        if self._want_running and self._connected.is_set():
            wait = min(self.CLOSE_STOP_WAIT_S, self.reply_timeout_s)
            if not self.stop(timeout_s=wait):
                log.warning("trigger box %s: STOP not confirmed within %g s; closing the port anyway (the box may "
                            "still be pulsing)", self.port, wait)
        self._stop_thread.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(self.CLOSE_JOIN_S)
            if thread.is_alive():  # stuck in a read or write: closing the port ends it
                self._close_port()
                thread.join(self.CLOSE_JOIN_S)
        self._close_port()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def running(self) -> bool:
        """Pulses wanted and the current epoch started."""
        return self._want_running and self._started.is_set() and self._connected.is_set()

    def fit(self) -> FitResult:
        return self.clock.result

    def pulse_times(self, after_index: int = -1) -> list[tuple[int, int, bool, float]]:
        """Known pulses after ``after_index`` as ``(index, t_ns, reported, bound_ns)``, mapped with the current fit.

        Pulses of the current connection are mapped with the current fit; pulses of an earlier
        connection (whose box clock may have restarted) with the last fit of that connection.
        """
        out = []
        fit = self.clock.result
        for p in self.pulses.snapshot(after_index):
            f = fit if p.conn == self._conn else self._old_fits.get(p.conn)
            if f:
                out.append((p.index, f.to_ns(p.box_us), p.reported, f.bound_at(p.box_us)))
        return out

    def wait_for_pulse(self, t_ns: int, timeout_s: float) -> bool:
        """Wait until a pulse at or after host time ``t_ns`` is known, or the box is not running.

        Returns True when such a pulse is known.
        """
        deadline = time.monotonic() + timeout_s
        with self.pulses.cond:
            while True:
                last = self.pulses.pulses[-1] if self.pulses.pulses else None
                fit = self.clock.result
                if last is not None and last.conn == self._conn and fit and fit.to_ns(last.box_us) >= t_ns:
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or not self.running:
                    return False
                self.pulses.cond.wait(min(left, 0.05))

    def stats(self) -> dict:
        """Counts and the clock fit, for the node's stats."""
        return {
            "connected": self.connected,
            "epoch": self.pulses.epoch,
            "reconnects": self.reconnects,
            "reboots": self.reboots,
            "pulses_reported": self.pulses.reported,
            "missed_pulses": len(self.pulses.missed),
            "bad_intervals": len(self.pulses.bad_intervals),
            "box_lost_lines": self.box_lost_lines,
            "bad_lines": self.bad_lines,
            "clock": self.clock.result.as_dict(),
            "error": self.error,
        }

    # -- I/O thread --------------------------------------------------------------------------

    def _connect_once(self, raise_errors: bool) -> bool:
        try:
            self._serial = self.serial_factory(self.port, self.baud)
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass on posix) or OSError
            if raise_errors:
                raise TriggerError(f"trigger box {self.port}: cannot open ({_short(exc)})") from None
            return False
        self._new_clock()
        self._buffer = b""
        self._answered = False
        self._hellos.clear()
        self._connected.set()
        self._send_hello()
        self._send("STOP")
        if self.rate_hz > 0:
            self._send(format_rate(self.rate_hz))
        return True

    def _new_clock(self) -> None:
        """A new box clock (a new connection, or the box rebooted): keep the last fit for its pulses, start
        a new fit (with the last drift as its prior) and a new pulse epoch."""
        last = self.clock.result
        if last:
            self._old_fits[self._conn] = last
        self._conn += 1
        self.clock.reset(prior_slope=last.slope if last and last.n >= 20 else None)
        self.pulses.new_epoch()
        self._epoch_pongs = 0
        self._pings.clear()

    def _rebooted(self, why: str) -> None:
        """The box restarted under us (its clock and index began again): sync afresh and START again."""
        self.reboots += 1
        log.warning("trigger box %s: the box restarted (%s); syncing its clock again", self.port, why)
        with self._start_lock:
            self._started.clear()
            self._started_epoch = -1
            self._start_sent = -1
            self._new_clock()
            self._hello_conn = self._conn
            self._hellos.clear()
        with self.pulses.cond:
            self.pulses.cond.notify_all()

    def _close_port(self) -> None:
        self._connected.clear()
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except Exception as exc:  # closing a port that already went away: nothing left to do
                log.debug("trigger box %s: close: %s", self.port, _short(exc))

    def _run(self) -> None:
        next_ping = 0.0
        next_hello = time.monotonic() + self.hello_interval_s  # the connection has just sent one
        while not self._stop_thread.is_set():
            if not self._connected.is_set():
                if not self.reconnect:
                    return
                self._reconnect_loop()
                next_ping = 0.0
                next_hello = time.monotonic() + self.hello_interval_s
                continue
            now = time.monotonic()
            if self._hello_conn != self._conn:
                # a board that resets when the port opens (Arduino Uno) misses the first HELLO: ask again
                if now >= next_hello:
                    self._send_hello()
                    next_hello = now + self.hello_interval_s
            elif now >= next_ping:
                self._ping()
                next_ping = now + (self.ping_interval_s if self._epoch_pongs >= self.sync_pings else 0.005)
            try:
                s = self._serial
                data = s.read(max(1, s.in_waiting))
            except Exception as exc:  # the port went away (SerialException / OSError: EIO)
                self._lost(exc)
                continue
            t = time.monotonic_ns()
            if data:
                self._feed(data, t)

    def _lost(self, exc) -> None:
        if self._stop_thread.is_set():
            return
        with self._lost_lock:
            if not self._connected.is_set():
                return  # already handled (a read and a write can both fail on one loss)
            self._started.clear()
            self._close_port()
        if self._answered:
            log.warning("trigger box %s: port lost (%s); reconnecting", self.port, _short(exc))
        else:
            self._warn_failing(exc)
        with self.pulses.cond:
            self.pulses.cond.notify_all()

    def _warn_failing(self, exc) -> None:
        """A reopened port failed before the box answered: warn once per back-off step, then once a minute."""
        wait, now = self._reopen_wait_s, time.monotonic()
        if wait == self._warned_wait_s and now < self._next_warning:
            self._suppressed += 1
            log.debug("trigger box %s: port failed again (%s)", self.port, _short(exc))
            return
        more = f"; {self._suppressed} more failures since the last warning" if self._suppressed else ""
        log.warning("trigger box %s: port failed again before the box answered (%s); reopening in %.3g s%s",
                    self.port, _short(exc), wait, more)
        self._warned_wait_s, self._next_warning, self._suppressed = wait, now + self.REPEAT_WARNING_S, 0

    def _box_answered(self) -> None:
        """The box answered on the current connection: the back-off starts again from nothing."""
        if self._answered:
            return
        self._answered = True
        self._reopen_wait_s = 0.0
        self._warned_wait_s, self._suppressed = None, 0
        if self._reopened:
            self.reconnects += 1
            log.warning("trigger box %s: reconnected (epoch %d)", self.port, self.pulses.epoch)

    def _reconnect_loop(self) -> None:
        """Reopen the port, waiting the back-off first; it grows with every reopen until the box answers."""
        while not self._stop_thread.is_set():
            wait = self._reopen_wait_s
            if wait > 0 and self._stop_thread.wait(wait):
                return
            self._reopen_wait_s = min(max(2.0 * wait, self.backoff_s[0]), self.backoff_s[1])
            if self._connect_once(raise_errors=False):
                if self._stop_thread.is_set():  # close() ran meanwhile: it must not leave this port open
                    self._close_port()
                    return
                self._reopened = True
                log.debug("trigger box %s: port reopened (epoch %d); waiting for the box", self.port, self.pulses.epoch)
                return

    def _feed(self, data: bytes, t_ns: int) -> None:
        self._buffer += data
        *lines, self._buffer = self._buffer.split(b"\n")
        for raw in lines:
            line = raw.decode("ascii", "replace").strip()
            if not line:
                continue
            try:
                msg = parse_line(line)
            except ValueError as exc:
                self.bad_lines += 1
                log.warning("trigger box %s: %s", self.port, exc)
                continue
            self._dispatch(msg, t_ns)

    def _dispatch(self, msg: Message, t_ns: int) -> None:
        k, f = msg.kind, msg.fields
        if k == "P":
            if self._started.is_set():
                last = self.pulses.last()
                if last is not None and last.conn == self._conn and last.reported and (
                        int(f[1]) < last.box_us or self.pulses.base + int(f[0]) < last.index):
                    self._rebooted("its pulse index or clock went back")
                    return
                self.pulses.add(int(f[0]), int(f[1]), t_ns, self._conn)
        elif k == "PONG":
            sent = self._pings.pop(int(f[0]), None)
            if sent is not None:
                self._box_answered()
                self.clock.add(int(f[1]), sent, t_ns)
                self._epoch_pongs += 1
                self._maybe_start()
        elif k == "E":
            fit = self.clock.result
            box_us = int(f[2])
            self.edges.append(Edge(int(f[0]), int(f[1]), box_us, self.pulses.epoch, fit.to_ns(box_us) if fit else 0))
        elif k == "VFT":
            reply = self._hello_reply()
            if self._hello_conn == self._conn and not reply:
                self._rebooted("it said hello unasked")  # the firmware greets at boot, started or not
                return
            self._box_answered()
            self.version = " ".join(f)
            if f and f[0] != str(PROTOCOL_VERSION):
                self.error = f"protocol version {f[0]}, expected {PROTOCOL_VERSION}"
                log.error("trigger box %s: %s", self.port, self.error)
            self._hello_conn = self._conn
            self._hello.set()
        elif k == "OK" and f:
            if f[0] == "START":
                self._started_epoch = self.pulses.epoch
                self.epoch_starts.append(self.pulses.base)
                self._started.set()
                with self.pulses.cond:
                    self.pulses.cond.notify_all()
            elif f[0] == "STOP":
                self._stopped.set()
        elif k == "L":
            self.box_lost_lines += int(f[0])
        elif k == "ERR":
            self.error = " ".join(f)
            log.error("trigger box %s: %s", self.port, self.error)

    def _maybe_start(self) -> None:
        """Send START once per epoch, when pulses are wanted and the clock fit has its sync round trips.

        Every START begins a new pulse epoch (the box restarts its index at 0), so global indices continue.
        """
        with self._start_lock:
            if not (self._want_running and self._connected.is_set() and self._epoch_pongs >= self.sync_pings):
                return
            if self._start_sent == self._conn:
                return
            if self._started_epoch >= 0 or self.pulses.next_global > self.pulses.base:
                self.pulses.new_epoch()
            self._start_sent = self._conn
        self._send(format_rate(self.rate_hz))
        self._send("START")

    def _send_hello(self) -> None:
        self._hellos.append(time.monotonic())
        self._send("HELLO")

    def _hello_reply(self) -> bool:
        """Whether a greeting arriving now answers a ``HELLO`` sent on this connection (consumes that one).

        A ``HELLO`` counts for ``HELLO_REPLY_WINDOW_S``: one a booting board ignored is forgotten then.
        """
        now = time.monotonic()
        while self._hellos and now - self._hellos[0] > self.HELLO_REPLY_WINDOW_S:
            self._hellos.popleft()
        if self._hellos:
            self._hellos.popleft()
            return True
        return False

    def _ping(self) -> None:
        self._ping_token = (self._ping_token + 1) % 1_000_000
        if len(self._pings) > 64:  # unanswered pings (lost lines): forget the oldest
            self._pings.clear()
        self._pings[self._ping_token] = time.monotonic_ns()
        self._send(f"PING {self._ping_token}")

    def _send(self, line: str) -> None:
        with self._write_lock:
            s = self._serial
            if s is None:
                return
            try:
                s.write((line + "\n").encode("ascii"))
                return
            except Exception as exc:  # port gone while writing
                error = exc
        self._lost(error)

    _buffer = b""


def _short(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


# ----------------------------------------------------------------------------------------------
# pairing a frame through a box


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
