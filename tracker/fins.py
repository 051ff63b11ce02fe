"""Step 5 of the Virtual fish pipeline: fin filtering.

Of side A keep only the points that are the closest point of A to some point of B (minA), and of B
those closest to some point of A (minB) (the paper). A side fin or a reflection bulges out of one side:
no point of the other side has its bulge as nearest, so it drops out. The nearest pairs are computed
in :func:`tracker.geometry.nearest_pairs`.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
Both sides run from the first vertex to the second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker import geometry


@dataclass
class FinFilter:
    """Which side points survive fin filtering, and every point's nearest partner on the other side.

    Attributes
    ----------
    keep_a, keep_b : ndarray (int)
        Sorted indices into A (minA) and into B (minB).
    nearest_in_b : ndarray (Na,) int
        For every A point, the index of its closest B point.
    nearest_in_a : ndarray (Nb,) int
        For every B point, the index of its closest A point.
    """

    keep_a: np.ndarray
    keep_b: np.ndarray
    nearest_in_b: np.ndarray
    nearest_in_a: np.ndarray

    @property
    def kept_fraction_a(self) -> float:
        return self.keep_a.size / max(1, self.nearest_in_b.size)

    @property
    def kept_fraction_b(self) -> float:
        return self.keep_b.size / max(1, self.nearest_in_a.size)


def _side(x, name):
    x = np.ascontiguousarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 2:
        raise ValueError(f"{name} must have shape (N >= 2, 2), got {x.shape}")
    return x


def filter_fins(a, b):
    """Fin filtering: keep the points of each side that are the nearest of some point of the other.

    Parameters
    ----------
    a, b : ndarray (Na, 2), (Nb, 2)
        The two sides (x, y), each running from vertex to vertex.

    Returns
    -------
    FinFilter
    """
    a, b = _side(a, "a"), _side(b, "b")
    nearest_in_b, nearest_in_a = geometry.nearest_pairs(a, b)
    hit_a = np.zeros(a.shape[0], bool)
    hit_a[nearest_in_a] = True
    hit_b = np.zeros(b.shape[0], bool)
    hit_b[nearest_in_b] = True
    return FinFilter(hit_a.nonzero()[0], hit_b.nonzero()[0], nearest_in_b, nearest_in_a)
