"""Hand-built fish shapes for the tracker tests (dark shapes on a bright tank, image coordinates)."""

from __future__ import annotations

import cv2
import numpy as np

BG = 200
FISH = 60
_SHIFT = 4  # fixed-point bits for sub-pixel drawing


def blank(h=240, w=320, level=BG):
    return np.full((h, w), level, np.uint8)


def _pt(p):
    return (int(round(p[0] * (1 << _SHIFT))), int(round(p[1] * (1 << _SHIFT))))


def tapered_fish(img, head, angle, length, head_radius, tail_radius=2.0, bend=0.0, value=FISH, n=160):
    """Draw a fish as a union of discs along a (bent) axis; returns the axis (n, 2), centre of the head disc first.

    The axis starts at the centre of the head disc, at ``head``, and runs ``length`` px along ``angle``
    (rad, image coordinates); ``bend`` curves it sideways by bend * length * s^2. Radii fall linearly
    from ``head_radius`` to ``tail_radius``. The snout tip is ``head_radius`` in front of ``head``.
    """
    s = np.linspace(0.0, 1.0, n)
    c, si = np.cos(angle), np.sin(angle)
    along = s * length
    side = bend * length * s**2
    x = head[0] + c * along - si * side
    y = head[1] + si * along + c * side
    r = head_radius + (tail_radius - head_radius) * s
    for xi, yi, ri in zip(x, y, r):
        cv2.circle(img, _pt((xi, yi)), int(round(ri * (1 << _SHIFT))), int(value), -1, cv2.LINE_AA, _SHIFT)
    return np.stack([x, y], axis=-1)


def ellipse(img, centre, axes, angle_deg, value=FISH):
    cv2.ellipse(img, _pt(centre), (int(axes[0] * (1 << _SHIFT)), int(axes[1] * (1 << _SHIFT))), angle_deg, 0, 360,
                int(value), -1, cv2.LINE_AA, _SHIFT)


def capsule_arc(img, centre, radius, a0, a1, thickness, value=FISH, n=200):
    """A bent capsule: a thick arc of a circle (round caps); returns its axis (n, 2) from a0 to a1 (rad)."""
    a = np.linspace(a0, a1, n)
    axis = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=-1)
    pts = np.round(axis * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [pts], False, int(value), int(thickness), cv2.LINE_AA, _SHIFT)
    return axis


def add_noise(img, sigma, seed=0):
    rng = np.random.default_rng(seed)
    return np.clip(img.astype(np.float64) + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8)


def distance_to_polyline(points, polyline):
    """Distance of each point (M, 2) to a dense polyline (n, 2) (nearest vertex; fine for dense polylines)."""
    p = np.asarray(points, dtype=float)
    q = np.asarray(polyline, dtype=float)
    d = np.hypot(p[:, None, 0] - q[None, :, 0], p[:, None, 1] - q[None, :, 1])
    return d.min(axis=1)
