"""The view into the virtual tank: the live fish's eye in front of the glass, life-size at the glass.

World frame as in :mod:`display.skinning`: mm, ``X`` right along the glass, ``Y`` up, ``Z`` toward the
viewer, origin at the centre of the visible screen, the glass at ``Z = 0``. The camera sits at
``(0, 0, D)`` (``D`` the viewing distance) and looks along ``-Z``; its frustum passes exactly through
the edges of the visible screen at ``Z = 0``, so a length on the glass plane is that length on the
monitor (life-size), and a fish ``d`` mm behind the glass looks ``D / (D + d)`` times as large.

The render surface always covers the whole visible screen; its pixels are ``width_mm / width_px`` by
``height_mm / height_px`` mm. Pixel positions are image coordinates: x right, y down, (0, 0) the
centre of the top-left pixel.
"""

from __future__ import annotations

import numpy as np

#: the near plane's distance from the camera, as a fraction of the viewing distance
NEAR_FRACTION = 0.05


def projection_matrix(screen_mm, distance_mm: float, far_mm: float) -> np.ndarray:
    """OpenGL perspective projection whose frustum meets the screen's edges at the glass.

    Parameters
    ----------
    screen_mm : (float, float)
        Visible screen (width, height) in mm.
    distance_mm : float
        Camera distance in front of the glass (mm, > 0).
    far_mm : float
        How far behind the glass the far plane lies (mm, > 0).

    Returns
    -------
    ndarray, shape (4, 4), float64
        Acting on column vectors of eye coordinates.
    """
    w, h = (float(v) for v in screen_mm)
    d = float(distance_mm)
    if not (w > 0 and h > 0):
        raise ValueError(f"screen_mm must be positive, got {screen_mm!r}")
    if not d > 0:
        raise ValueError(f"distance_mm must be positive, got {distance_mm}")
    if not far_mm > 0:
        raise ValueError(f"far_mm must be positive, got {far_mm}")
    near = NEAR_FRACTION * d
    far = d + float(far_mm)
    right, top = 0.5 * w * near / d, 0.5 * h * near / d
    m = np.zeros((4, 4))
    m[0, 0] = near / right
    m[1, 1] = near / top
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2.0 * far * near / (far - near)
    m[3, 2] = -1.0
    return m


def view_matrix(distance_mm: float) -> np.ndarray:
    """Eye-from-world: the camera at ``(0, 0, distance_mm)`` looking along ``-Z``, shape (4, 4)."""
    m = np.eye(4)
    m[2, 3] = -float(distance_mm)
    return m


def view_projection(config) -> np.ndarray:
    """Clip-from-world matrix of a :class:`display.config.DisplayConfig`, shape (4, 4), float64."""
    return projection_matrix(config.screen_mm, config.viewing_distance_mm, config.tank_depth_mm) @ view_matrix(
        config.viewing_distance_mm
    )


def eye_position(config) -> np.ndarray:
    """The camera (the live fish's eye) in world mm, shape (3,)."""
    return np.array([0.0, 0.0, float(config.viewing_distance_mm)])


def project(points, config, size) -> np.ndarray:
    """Pixel positions of world points on a render surface.

    Parameters
    ----------
    points : ndarray, shape (M, 3)
        World positions (mm).
    config : display.config.DisplayConfig
    size : (int, int)
        Surface (width, height) in pixels.

    Returns
    -------
    ndarray, shape (M, 2)
        (x, y) image coordinates: x right, y down, (0, 0) the centre of the top-left pixel.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (M, 3), got {p.shape}")
    w, h = size
    clip = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ view_projection(config).T
    ndc = clip[:, :2] / clip[:, 3:4]
    x = (ndc[:, 0] + 1.0) * 0.5 * w - 0.5
    y = (1.0 - ndc[:, 1]) * 0.5 * h - 0.5
    return np.stack([x, y], axis=-1)


def pixels_per_mm(config, size) -> tuple[float, float]:
    """Pixels per mm on the glass (x, y) for a surface of ``size`` covering the visible screen."""
    return size[0] / float(config.width_mm), size[1] / float(config.height_mm)
