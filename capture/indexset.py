"""A set of integer indices kept as merged ranges: frame and pulse indices counted over hours.

Used for what is counted exactly and reported as index ranges (dropped frames, camera gaps, unpaired
frames): memory grows with the number of gaps, not their length.
"""

from __future__ import annotations

import bisect


class IndexSet:
    """A set of integer indices kept as sorted, merged inclusive ranges.

    Memory grows with the number of separate ranges, not with the number of indices: a gap of a million
    pulses is one range.
    """

    def __init__(self):
        self._ranges: list[list[int]] = []
        self._count = 0

    def add(self, first: int, last: int | None = None) -> int:
        """Add the indices ``first`` to ``last`` inclusive (just ``first`` when ``last`` is None); nothing when
        ``last < first``. Returns how many of them were not in the set yet."""
        first = int(first)
        last = first if last is None else int(last)
        if last < first:
            return 0
        r = self._ranges
        before = self._count
        if not r or first > r[-1][1] + 1:  # the usual case: after everything so far
            r.append([first, last])
            self._count += last - first + 1
            return self._count - before
        lo = bisect.bisect_left(r, first - 1, key=lambda x: x[1])  # first range that ends at or after first - 1
        hi = bisect.bisect_right(r, last + 1, key=lambda x: x[0])  # ranges from lo to hi - 1 touch the new one
        merged = [min(first, r[lo][0]) if lo < hi else first, max(last, r[hi - 1][1]) if lo < hi else last]
        self._count -= sum(b - a + 1 for a, b in r[lo:hi])
        r[lo:hi] = [merged]
        self._count += merged[1] - merged[0] + 1
        return self._count - before

    def clear(self) -> None:
        self._ranges.clear()
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def __bool__(self) -> bool:
        return self._count > 0

    def ranges(self) -> list[list[int]]:
        """The indices as sorted inclusive ``[first, last]`` ranges (a copy)."""
        return [list(x) for x in self._ranges]
