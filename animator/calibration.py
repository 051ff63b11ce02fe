"""Camera pixels -> tank millimetres -> display coordinates.

- Camera: image pixels, x right, y down, (0, 0) the centre of the top-left pixel.
- Tank: millimetres with the image's axes and handedness (x right, y toward the image bottom), so
  ``tank = (px - origin_px) * mm_per_px`` (no sign flips).
- The display glass is a straight line in the tank: it passes through the tank point ``glass`` in front
  of the screen centre, the display's +x runs along the tank direction ``u = (cos a, sin a)``
  (``a = glass_angle_rad``) and the tank, where the live fish swims, lies on the side
  ``n = (-u_y, u_x)`` (for a = 0: the glass at the top of the image, the fish below it, looking up).
- Display (ARCHITECTURE.md): ``x_mm`` along the glass to the right as the live fish sees it, ``depth_mm``
  behind the glass, heading 0 toward +x and +pi/2 away from the viewer. A tank point p in front of
  the glass is at ``x = (p - glass) . u`` and ``distance = (p - glass) . n``; a point behind the glass
  at display (x, depth) would be at ``glass + x u - depth n``.

The tank -> display map of the horizontal plane is a reflection (image angles are clockwise seen from
above, display angles counter-clockwise), so headings and bends change sign when carried over: a fish
bending to its own left, as seen from above, has a negative bend in image axes and a positive one on the
display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.body import wrap_angle


@dataclass(frozen=True)
class Calibration:
    """The calibration of the ``[animator]`` config (see the module docstring).

    Attributes
    ----------
    mm_per_px : float
    origin_px : tuple (x, y)
        Camera pixel of the tank origin.
    glass_mm : tuple (x, y)
        Tank point of the glass in front of the screen centre.
    glass_angle : float
        Tank direction (rad) of the display's +x.
    """

    mm_per_px: float = 0.1
    origin_px: tuple = (0.0, 0.0)
    glass_mm: tuple = (0.0, 0.0)
    glass_angle: float = 0.0
    #: the rig's camera calibration (rig.calibration.Calibration): where given, it maps pixels to the
    #: tank (homography and lens) instead of ``mm_per_px`` and ``origin_px``
    camera: object = None

    def __post_init__(self):
        if not (self.mm_per_px > 0 and math.isfinite(self.mm_per_px)):
            raise ValueError(f"mm_per_px must be positive, got {self.mm_per_px}")

    @classmethod
    def from_config(cls, cfg, camera=None) -> "Calibration":
        return cls(cfg.mm_per_px, (cfg.origin_x_px, cfg.origin_y_px), (cfg.glass_x_mm, cfg.glass_y_mm), cfg.glass_angle_rad, camera)

    @classmethod
    def for_display(cls, camera, display: str) -> "Calibration":
        """Display ``display``'s glass and the camera of the rig's calibration (``rig.calibration``)."""
        glass, angle = camera.glass(display)
        return cls(glass_mm=(float(glass[0]), float(glass[1])), glass_angle=float(angle), camera=camera)

    @property
    def u(self):
        return np.array([math.cos(self.glass_angle), math.sin(self.glass_angle)])

    @property
    def n(self):
        u = self.u
        return np.array([-u[1], u[0]])

    def px_to_tank(self, xy):
        """Image pixels (x right, y down) -> tank mm, same axes. Shape (..., 2) -> (..., 2)."""
        if self.camera is not None:
            return self.camera.px_to_mm(xy)
        return (np.asarray(xy, dtype=float) - np.asarray(self.origin_px, dtype=float)) * self.mm_per_px

    def tank_to_glass(self, p_mm):
        """Tank mm (..., 2) -> (along-glass x_mm, distance in front of the glass mm), each (...)."""
        d = np.asarray(p_mm, dtype=float) - np.asarray(self.glass_mm, dtype=float)
        return d @ self.u, d @ self.n

    def px_to_glass(self, xy):
        """Image pixels -> (along-glass x_mm, distance in front of the glass mm)."""
        return self.tank_to_glass(self.px_to_tank(xy))

    def tank_heading_to_display(self, heading):
        """A tank heading (rad, image axes) -> the display heading (rad) of the same direction: its
        component along the glass (u) and its component away from the viewer (-n, toward +depth)."""
        d = np.array([math.cos(heading), math.sin(heading)])
        return float(math.atan2(-(d @ self.n), d @ self.u))

    def display_to_tank(self, x_mm, depth_mm):
        """Display (x_mm, depth_mm) -> the tank point (mm) it would be at behind the glass, shape (2,)."""
        return np.asarray(self.glass_mm, dtype=float) + float(x_mm) * self.u - float(depth_mm) * self.n


def tank_bends_to_display(bends):
    """Bends (rad) measured in tank/image axes -> display bends that curve the body the same way as
    seen from above (the map is a reflection, so the sign flips). Shape preserved."""
    return -np.asarray(bends, dtype=float)


def tank_heading_to_display(cal: Calibration, heading):
    """Convenience: :meth:`Calibration.tank_heading_to_display`, wrapped to (-pi, pi]."""
    return wrap_angle(cal.tank_heading_to_display(heading))
