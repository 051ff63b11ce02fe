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
