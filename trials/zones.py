"""Zones of the tank floor (tank mm) and which zone a head point is in.

Tank mm: the calibration's (x right, y toward the image bottom, origin at a tank corner). A zone is a
polygon; a ``rest`` zone (the default neutral zone) is the tank outside every other zone. A point on a
zone's edge counts as inside. Zones may overlap (each is counted on its own); the default ones do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath


@dataclass(frozen=True)
class Zone:
    """A named zone: polygon ``points`` (n, 2) in tank mm; ``display``: whose choice zone it is ('' for
    neutral); ``rest``: the tank outside the other zones (``points`` is then the tank)."""

    name: str
    points: tuple
    display: str = ""
    rest: bool = False


def choice_zone(glass_mm, angle: float, width_mm: float, depth_mm: float, tank_mm) -> tuple:
    """The rectangle in front of a display's glass: ``width_mm`` along it (centred on the screen, clipped
    to the tank), ``depth_mm`` into the tank; four (x, y) tank-mm corners."""
    p = np.asarray(glass_mm, float)
    u = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-u[1], u[0]])
    corners = np.array([p - 0.5 * width_mm * u, p + 0.5 * width_mm * u, p + 0.5 * width_mm * u + depth_mm * n,
                        p - 0.5 * width_mm * u + depth_mm * n])
    w, h = tank_mm
    corners = np.clip(corners, [0.0, 0.0], [w, h])
    return tuple(map(tuple, np.round(corners, 6)))


def default_zones(calibration, displays, body_length_mm: float) -> list[Zone]:
    """A choice zone one body length deep in front of each display (as wide as its visible picture,
    within the tank), and a neutral zone for the rest of the tank."""
    zones = []
    for name in displays:
        glass, angle = calibration.glass(name)
        zones.append(Zone(f"{name}_choice", choice_zone(glass, angle, calibration.display(name).width_mm, body_length_mm,
                                                        calibration.tank_mm), name))
    w, h = calibration.tank_mm
    zones.append(Zone("neutral", ((0.0, 0.0), (w, 0.0), (w, h), (0.0, h)), "", rest=True))
    return zones


def membership(zones: list[Zone], points_mm) -> np.ndarray:
    """Which zones each point is in: bool (n, len(zones)); NaN points are in none."""
    p = np.asarray(points_mm, float).reshape(-1, 2)
    ok = np.all(np.isfinite(p), axis=1)
    out = np.zeros((len(p), len(zones)), bool)
    for j, z in enumerate(zones):
        if z.rest:
            continue
        out[ok, j] = _inside(z.points, p[ok])
    for j, z in enumerate(zones):
        if z.rest:
            others = np.delete(out, [k for k, zz in enumerate(zones) if zz.rest], axis=1)
            out[ok, j] = _inside(z.points, p[ok]) & ~others[ok].any(axis=1)
    return out


def _inside(points, p) -> np.ndarray:
    if len(p) == 0:
        return np.zeros(0, bool)
    # a small outward radius so that points on the edge count as inside, whatever the winding
    path = MplPath(np.asarray(points, float), closed=False)
    r = 1e-9
    return path.contains_points(p, radius=r) | path.contains_points(p, radius=-r)
