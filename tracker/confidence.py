"""Step 9 of the Virtual fish pipeline: a 0-1 confidence per frame and the reason when it is low.

Each check that can go wrong gives a factor in [0, 1] with a reason; the confidence is their product and
the reason is the weakest factor's (given only when the confidence is below a threshold).
"""

from __future__ import annotations

import bisect
import math
from collections import deque


def ratio_factor(value, reference, tolerance=0.35):
    """exp(-(|log(value / reference)| / tolerance)^2): 1 at the reference, ~0.37 at a factor e^tolerance.

    Parameters
    ----------
    value, reference : float
        Positive quantities (an area, a length); a non-positive reference gives 1 (nothing to compare).
    tolerance : float
        Log-ratio scale (> 0).

    Returns
    -------
    float in [0, 1]
    """
    if tolerance <= 0:
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    if reference is None or reference <= 0 or not math.isfinite(reference):
        return 1.0
    if value is None or value <= 0:
        return 0.0
    return float(math.exp(-((abs(math.log(value / reference)) / tolerance) ** 2)))


def combine(factors, low=0.5):
    """Product of confidence factors and the reason of the weakest one when the product is below ``low``.

    Parameters
    ----------
    factors : list of (float, str or callable)
        (factor in [0, 1], reason); a reason may be a function of no arguments returning the text, called
        only when its factor is the one reported (a reason with numbers in it costs its formatting only
        on the frames that need it).
    low : float
        Below this confidence a reason is returned.

    Returns
    -------
    (float, str)
    """
    score = 1.0
    worst, why = 1.0, ""
    for value, reason in factors:
        v = min(1.0, max(0.0, float(value)))
        score *= v
        if v < worst:
            worst, why = v, reason
    if score >= low:
        return score, ""
    return score, (why() if callable(why) else why)


def jump_factor(distance, length):
    """exp(-(d / (0.25 L))^2) for the distance d (px) between the head and its predicted place: a head that
    lands on debris touching the fish jumps by tens of pixels. 1 without a length."""
    if length is None or length <= 0:
        return 1.0
    return math.exp(-((float(distance) / (0.25 * float(length))) ** 2))


def pose_confidence(area, area_median, length, length_median, length_tolerance, sides_matched, vertices_refined,
                    touches_edge, overturned, head_jump, low=0.5):
    """The tracker's confidence in one pose and, when it is below ``low``, the reason (:func:`combine`).

    Parameters
    ----------
    area, length : float
        The blob's area (px^2) and the midline's length (px).
    area_median, length_median : float or None
        Their running medians (None: nothing to compare yet).
    length_tolerance : float
        Log-ratio scale of the length check.
    sides_matched : float
        The smaller share of either side's points kept by fin filtering (0-1).
    vertices_refined : tuple of 2 bool
        Whether each vertex refined.
    touches_edge : bool
        The blob reaches the frame edge.
    overturned : bool
        The head/tail decision overturned the orientation continuity carried.
    head_jump : float
        :func:`jump_factor` of the head against its predicted place.
    low : float

    Returns
    -------
    (float, str)
    """
    factors = [
        (ratio_factor(area, area_median, 0.35), lambda: f"area {area:.0f} px^2 far from its running median"),
        (ratio_factor(length, length_median, length_tolerance), lambda: f"length {length:.0f} px far from its running median"),
        (min(1.0, sides_matched / 0.2), "sides barely match"),
        (1.0 if vertices_refined[0] else 0.6, "a vertex did not refine"),
        (1.0 if vertices_refined[1] else 0.6, "a vertex did not refine"),
        (0.4 if touches_edge else 1.0, "blob touches the frame edge"),
        (0.7 if overturned else 1.0, "head/tail overturned by the evidence"),
        (head_jump, "the head jumped away from its predicted place"),
    ]
    return combine(factors, low)


class RunningMedian:
    """Median of the last ``size`` accepted values (area, length) for the confidence checks.

    Kept as a sorted list beside the arrival order, so adding and reading cost microseconds.
    """

    def __init__(self, size=101):
        if int(size) < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self.size = int(size)
        self._values = deque()
        self._sorted = []

    def reset(self):
        self._values.clear()
        self._sorted.clear()

    def add(self, value):
        v = float(value)
        self._values.append(v)
        bisect.insort(self._sorted, v)
        if len(self._values) > self.size:
            old = self._values.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]

    def __len__(self):
        return len(self._values)

    def relative_spread(self):
        """Robust relative scatter of the values: 1.4826 MAD / median (None with fewer than 5 values)."""
        n = len(self._sorted)
        med = self.value
        if n < 5 or not med:
            return None
        # the n // 2 + 1 smallest deviations from the median belong to n // 2 + 1 consecutive sorted
        # values, so the (n // 2)-th smallest deviation is the least, over such runs, of the larger
        # deviation at their two ends (the same value as sorting all deviations)
        # med - s[i] falls and s[i + k] - med rises with i, so the least of their maximum lies where the
        # second overtakes the first: found by bisection, then the two runs around it compared
        s = self._sorted
        k = n // 2
        i = bisect.bisect_left(range(n - k), True, key=lambda j: s[j + k] - med >= med - s[j])
        mad = min(max(med - s[j], s[j + k] - med) for j in (i - 1, i) if 0 <= j < n - k)
        return 1.4826 * mad / abs(med)

    @property
    def value(self):
        """The median, or None when empty."""
        n = len(self._sorted)
        if n == 0:
            return None
        if n % 2:
            return self._sorted[n // 2]
        return 0.5 * (self._sorted[n // 2 - 1] + self._sorted[n // 2])
