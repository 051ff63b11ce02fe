"""Prediction: where the live fish will be when the picture reaches the screen.

A pose describes the fish at its camera exposure; the stimulus computed from it reaches the screen a
latency later (tracking, animation, the wait for the display's refresh). At 5 body lengths a second
and 15 ms, a 40 mm fish has moved 3 mm. :class:`Predictor` keeps the recent poses and predicts the
fish's head, heading and speed at a later instant (the display's ``t_next``), so the behaviours respond
to where the fish is, not to where it was.

Method: a least-squares polynomial in time (degree ``degree``, at most one less than the number of poses)
through the head positions of the poses in the last ``window_s`` (45 ms) before the newest one, evaluated at
the wanted instant; the heading, unwrapped, is fitted by a straight line (a constant turn rate). The
horizon is capped at ``max_horizon_s``: past it the fit is held, not extrapolated further.

The acceleration of a fit over ``window_s`` says how the fish moved within those 45 ms, not much
further: a burst's acceleration lasts tens of milliseconds and a head swinging with the tail beats turns
back within half a beat. So the terms past the velocity are followed only ``accel_horizon_s`` (half the
window) past the newest pose; beyond, the velocity reached there is continued in a straight line. Poses
below ``min_confidence`` (``[animator] min_confidence``, the level the behaviours ignore) are not fitted.

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel; heading in
radians, ``atan2(dy, dx)`` in image coordinates; times in integer nanoseconds of CLOCK_MONOTONIC (the
poses' exposure stamps).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from rig.body import wrap_angle


@dataclass(frozen=True)
class Prediction:
    """The live fish predicted to ``t_ns``; falsy, with ``reason``, when there is nothing to predict from.

    Attributes
    ----------
    head : ndarray (2,) or None
        Predicted snout tip (x, y), image pixels.
    heading : float or None
        Predicted heading (rad, image coordinates).
    speed_px_s : float
        Speed of the head at ``t_ns`` (px/s); 0 from a single pose.
    velocity_px_s : ndarray (2,) or None
        Velocity of the head at ``t_ns`` (px/s, image axes).
    t_ns : int
        The instant predicted to.
    horizon_s : float
        How far past the newest pose's exposure (s), before the cap.
    reason : str
        Why there is no prediction ("" when there is one).
    """

    head: np.ndarray | None = None
    heading: float | None = None
    speed_px_s: float = 0.0
    velocity_px_s: np.ndarray | None = None
    t_ns: int = 0
    horizon_s: float = 0.0
    reason: str = ""

    def __bool__(self) -> bool:
        return self.head is not None


class Predictor:
    """Recent poses of the live fish and their extrapolation to a later instant.

    Parameters
    ----------
    window_s : float
        Poses up to this long before the newest one take part in the fit (s, > 0).
    degree : int
        Degree of the polynomial in time of the head position (0: hold, 1: constant velocity, 2: constant
        acceleration).
    max_horizon_s : float
        The farthest past the newest pose the fit is extrapolated (s, >= 0).
    max_gap_s : float
        A pose this long after the previous one starts the history again (the fish was lost).
    min_confidence : float
        Poses below this confidence are not fitted (counted in :attr:`gated`).
    accel_horizon_s : float or None
        How far past the newest pose the terms past the velocity are followed (s; default None: half of
        ``window_s``); beyond, the velocity there goes on.
    """

    def __init__(self, window_s: float = 0.045, degree: int = 2, max_horizon_s: float = 0.1, max_gap_s: float = 0.25,
                 min_confidence: float = 0.0, accel_horizon_s: float | None = None):
        if not window_s > 0:
            raise ValueError(f"window_s must be positive, got {window_s}")
        if int(degree) != degree or not 0 <= degree <= 3:
            raise ValueError(f"degree must be 0, 1, 2 or 3, got {degree}")
        if not max_horizon_s >= 0:
            raise ValueError(f"max_horizon_s must be >= 0, got {max_horizon_s}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive, got {max_gap_s}")
        self.window_ns = int(round(window_s * 1e9))
        self.degree = int(degree)
        self.max_horizon_ns = int(round(max_horizon_s * 1e9))
        self.max_gap_ns = int(round(max_gap_s * 1e9))
        self.min_confidence = float(min_confidence)
        accel_horizon_s = window_s / 2 if accel_horizon_s is None else accel_horizon_s
        if not accel_horizon_s >= 0:
            raise ValueError(f"accel_horizon_s must be >= 0, got {accel_horizon_s}")
        self.accel_horizon_ns = int(round(accel_horizon_s * 1e9))
        self.gated = 0
        self._poses = collections.deque()
        self._fit = None

    def reset(self) -> None:
        """Forget every pose."""
        self._poses.clear()
        self._fit = None

    def __len__(self) -> int:
        return len(self._poses)

    @property
    def newest_ns(self) -> int | None:
        """Exposure time of the newest pose, or None."""
        return self._poses[-1][0] if self._poses else None

    def add(self, t_ns: int, head, heading: float, confidence: float = 1.0) -> bool:
        """Take a found pose: exposure ``t_ns`` (ns), ``head`` (x, y) px, ``heading`` (rad), its ``confidence``.

        Returns False (and keeps nothing) for a pose not newer than the newest one, not finite, or below
        ``min_confidence`` (counted in :attr:`gated`).
        """
        t = int(t_ns)
        x, y = (float(v) for v in head)
        h = float(heading)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h)):
            return False
        if float(confidence) < self.min_confidence:
            self.gated += 1
            return False
        if self._poses:
            last_t = self._poses[-1][0]
            if t <= last_t:
                return False
            if t - last_t > self.max_gap_ns:
                self._poses.clear()
            else:  # unwrap the heading against the previous pose's
                h = self._poses[-1][3] + wrap_angle(h - self._poses[-1][3])
        self._poses.append((t, x, y, h))
        while self._poses[0][0] < t - self.window_ns:
            self._poses.popleft()
        self._fit = None
        return True

    def _coefficients(self):
        """Polynomial coefficients of x(τ), y(τ) and of the heading, τ in s from the newest pose."""
        if self._fit is None:
            a = np.asarray(self._poses, dtype=float)
            tau = (a[:, 0] - a[-1, 0]) * 1e-9
            n = len(a)
            deg = min(self.degree, n - 1)
            if deg == 0:
                cx, cy = a[-1:, 1], a[-1:, 2]
            else:
                coef = np.linalg.lstsq(np.vander(tau, deg + 1), a[:, 1:3], rcond=None)[0]  # highest power first
                cx, cy = coef[:, 0], coef[:, 1]
            dh = min(1, n - 1)
            ch = a[-1:, 3] if dh == 0 else np.polyfit(tau, a[:, 3], 1)
            self._fit = (np.asarray(cx), np.asarray(cy), np.asarray(ch))
        return self._fit

    def predict(self, t_ns: int) -> Prediction:
        """The fish at ``t_ns``: head, heading, speed and velocity from the fit (see the module docstring).

        An instant before the newest pose is answered from the fit too (interpolation).
        """
        t = int(t_ns)
        if not self._poses:
            return Prediction(t_ns=t, reason="no pose yet")
        newest = self._poses[-1][0]
        horizon = t - newest
        tau = min(horizon, self.max_horizon_ns) * 1e-9
        cx, cy, ch = self._coefficients()
        bend = min(tau, self.accel_horizon_ns * 1e-9) if cx.size > 2 else tau  # where the line takes over
        head = np.array([np.polyval(cx, bend), np.polyval(cy, bend)])
        if cx.size > 1:
            vel = np.array([np.polyval(np.polyder(cx), bend), np.polyval(np.polyder(cy), bend)])
        else:
            vel = np.zeros(2)
        head = head + vel * (tau - bend)
        heading = float(wrap_angle(np.polyval(ch, tau)))
        return Prediction(head=head, heading=heading, speed_px_s=float(np.hypot(*vel)), velocity_px_s=vel, t_ns=t,
                          horizon_s=horizon * 1e-9)
