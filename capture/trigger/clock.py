"""Box microseconds to CLOCK_MONOTONIC nanoseconds: a running linear fit of PING/PONG round trips
(offset, drift, residual and an error bound)."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np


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
