"""A life-size test pattern for ``vfish calibrate display NAME``: hold a ruler to the screen.

The picture covers the whole visible screen, ``size_mm`` (width, height) on ``size_px`` pixels: a white
frame along the screen's edges, a ruler along the middle of each axis with a tick every 10 mm (long
every 50 mm, labelled in cm), and a 50 mm square at the centre. When ``size_mm`` is right, the square
measures 50 mm each way and the frame touches every edge of the visible picture.

Pixel positions are image coordinates: x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

#: the colours of the pattern (RGB)
BACKGROUND = (20, 20, 20)
INK = (255, 255, 255)
SQUARE = (255, 200, 0)


def pattern_image(size_px, size_mm) -> np.ndarray:
    """The test pattern as an RGB image, shape (h, w, 3), uint8.

    Parameters
    ----------
    size_px : (int, int)
        The screen's (width, height) in pixels.
    size_mm : (float, float)
        The visible picture's (width, height) in mm.
    """
    w, h = (int(v) for v in size_px)
    wmm, hmm = (float(v) for v in size_mm)
    if w < 16 or h < 16 or not (wmm > 0 and hmm > 0):
        raise ValueError(f"expected a screen of at least 16x16 px and a positive size in mm, got {size_px}, {size_mm}")
    sx, sy = w / wmm, h / hmm  # px per mm
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BACKGROUND
    cx, cy = (w - 1) / 2, (h - 1) / 2
    line = max(1, int(round(min(sx, sy) * 0.5)))
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), INK, line)
    half_x, half_y = 25.0 * sx, 25.0 * sy
    cv2.rectangle(img, (int(round(cx - half_x)), int(round(cy - half_y))), (int(round(cx + half_x)), int(round(cy + half_y))), SQUARE, line)
    cv2.line(img, (0, int(round(cy))), (w - 1, int(round(cy))), INK, 1)
    cv2.line(img, (int(round(cx)), 0), (int(round(cx)), h - 1), INK, 1)
    for axis, (scale, n_mm, centre) in enumerate(((sx, wmm, cx), (sy, hmm, cy))):
        for k in range(-int(n_mm // 20), int(n_mm // 20) + 1):
            mm = 10.0 * k
            pos = int(round(centre + mm * scale))
            long = k % 5 == 0
            tick = (6.0 if long else 3.0) * min(sx, sy)
            if axis == 0:
                cv2.line(img, (pos, int(round(cy - tick))), (pos, int(round(cy + tick))), INK, 1)
                if long and k:
                    cv2.putText(img, f"{mm / 10:g}", (pos + 2, int(round(cy - tick))), cv2.FONT_HERSHEY_SIMPLEX, 0.4, INK, 1)
            else:
                cv2.line(img, (int(round(cx - tick)), pos), (int(round(cx + tick)), pos), INK, 1)
                if long and k:
                    cv2.putText(img, f"{-mm / 10:g}", (int(round(cx + tick)) + 2, pos - 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, INK, 1)
    cv2.putText(img, f"{wmm:.1f} x {hmm:.1f} mm: the square is 50 mm", (int(round(cx - half_x)), int(round(cy + half_y)) + 16),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, INK, 1)
    return img


def show_pattern(surface, size_mm) -> np.ndarray:
    """Draw the pattern for ``size_mm`` onto ``surface`` (a :class:`display.context.Surface`) and show it;
    returns the image drawn."""
    image = pattern_image(surface.size, size_mm)
    ctx = surface.ctx
    texture = ctx.texture(surface.size, 3, np.ascontiguousarray(image[::-1]).tobytes(), alignment=1)
    source = ctx.framebuffer(color_attachments=[texture])
    try:
        ctx.copy_framebuffer(surface.fbo, source)
        surface.swap()
    finally:
        source.release()
        texture.release()
    return image


def monitor_size_mm(surface, monitor: int = 0):
    """The monitor's physical size (width, height) in mm as its EDID gives it through glfw, or None
    (headless, or a monitor that reports none)."""
    glfw = getattr(surface, "_glfw", None)
    if glfw is None:
        return None
    monitors = glfw.get_monitors() or []
    if not 0 <= monitor < len(monitors):
        return None
    w, h = glfw.get_monitor_physical_size(monitors[monitor])
    return (float(w), float(h)) if w and h else None
