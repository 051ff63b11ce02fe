"""What else the sim camera films besides the fish: moving water, a splash, burned-in overlays.

Each is drawn into a frame in place and is a pure function of (seed, time), like the rest of the frame;
none of them changes the ground truth.

- :class:`Flow`: caustic ripples of moving water, a periodic texture drifting across the frame (a
  window of a precomputed bank per frame: two saturated adds, no per-frame synthesis).
- :class:`Splash`: a ball dropped into the water beside the fish: bright and dark blobs that spread,
  drift outward and fade.
- :class:`Overlay`: a frame counter and a clock (top left) that change every frame, and a logo (bottom
  right) that never does, as cameras and capture programs burn them in.

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel. Times in seconds.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: period (px) of the flow texture in both directions
FLOW_PERIOD = 256


class Flow:
    """Drifting caustic ripples: ``frame += amplitude * r(x - v t, y)``, r a smooth periodic pattern in [-1, 1].

    Parameters
    ----------
    width, height : int
    amplitude : float
        Peak brightness change (grey levels).
    speed_px_s : float
        Drift speed (px/s), along a direction drawn from the seed.
    scale_px : float
        Typical size of a ripple (px).
    seed : int
    """

    def __init__(self, width, height, amplitude, speed_px_s, scale_px, seed):
        rng = np.random.default_rng([int(seed), 0xF10])
        p = FLOW_PERIOD
        yy, xx = np.mgrid[0:p, 0:p].astype(np.float32) * (2.0 * np.pi / p)
        n = max(1, int(round(p / max(scale_px, 8.0))))
        r = np.zeros((p, p), np.float32)
        for _ in range(6):  # integer wave numbers near n, so the pattern is periodic in p
            kx, ky = (int(v) for v in rng.integers(-n - 1, n + 2, 2))
            r += np.cos(kx * xx + ky * yy + float(rng.uniform(0, 2 * np.pi)))
        r = np.abs(r) / max(float(np.abs(r).max()), 1e-6)  # bright crests where waves meet, like caustics
        r = 2.0 * r - float(r.mean()) * 2.0
        r = np.clip(r / max(float(np.abs(r).max()), 1e-6), -1.0, 1.0) * float(amplitude)
        tiled = np.tile(r, (int(math.ceil(height / p)) + 1, int(math.ceil(width / p)) + 1))
        self.pos = np.clip(np.rint(tiled), 0, 255).astype(np.uint8)
        self.neg = np.clip(np.rint(-tiled), 0, 255).astype(np.uint8)
        a = float(rng.uniform(0, 2 * np.pi))
        self.velocity = (speed_px_s * math.cos(a), speed_px_s * math.sin(a))
        self.width, self.height = int(width), int(height)

    def draw(self, out, t_s):
        """Add the ripples at time ``t_s`` to ``out`` (uint8, in place)."""
        p = FLOW_PERIOD
        ox = int(math.floor(self.velocity[0] * t_s)) % p
        oy = int(math.floor(self.velocity[1] * t_s)) % p
        h, w = self.height, self.width
        cv2.add(out, self.pos[oy : oy + h, ox : ox + w], dst=out)
        cv2.subtract(out, self.neg[oy : oy + h, ox : ox + w], dst=out)


class Splash:
    """A splash at ``(cx, cy)`` from ``t0`` for ``duration`` s: blobs that spread, drift outward and fade.

    Parameters
    ----------
    cx, cy : float
        Where the ball went in (px).
    t0, duration : float
        Start and length (s).
    size_px : float
        Radius the splash reaches (px).
    seed : int
    """

    def __init__(self, cx, cy, t0, duration, size_px, seed):
        rng = np.random.default_rng([int(seed), 0x5A1])
        n = 14
        self.centre = (float(cx), float(cy))
        self.t0, self.duration, self.size = float(t0), float(duration), float(size_px)
        self.angle = rng.uniform(0, 2 * np.pi, n)
        self.reach = rng.uniform(0.2, 1.0, n)
        self.radius = rng.uniform(0.06, 0.2, n)
        self.level = rng.uniform(40, 110, n) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)  # bright and dark

    def draw(self, out, t_s):
        """Draw the splash at time ``t_s`` into ``out`` (uint8, in place); nothing outside its time."""
        tau = (float(t_s) - self.t0) / self.duration
        if not 0.0 <= tau < 1.0:
            return
        fade = math.exp(-3.0 * tau)
        spread = 0.3 + 0.7 * math.sqrt(tau)
        h, w = out.shape
        cx, cy = self.centre
        r_max = self.size * (1.0 + 0.2)
        x0, y0 = max(0, int(cx - r_max)), max(0, int(cy - r_max))
        x1, y1 = min(w, int(cx + r_max) + 1), min(h, int(cy + r_max) + 1)
        if x1 <= x0 or y1 <= y0:
            return
        bright = np.zeros((y1 - y0, x1 - x0), np.uint8)
        dark = np.zeros_like(bright)
        for a, reach, rad, level in zip(self.angle, self.reach, self.radius, self.level):
            px = cx + math.cos(a) * reach * spread * self.size - x0
            py = cy + math.sin(a) * reach * spread * self.size - y0
            r = rad * self.size * (0.5 + tau)
            v = int(round(abs(level) * fade))
            if v <= 0 or r < 0.5:
                continue
            cv2.circle(bright if level > 0 else dark, (int(round(px * 16)), int(round(py * 16))), int(round(r * 16)), v, -1, cv2.LINE_AA, 4)
        window = out[y0:y1, x0:x1]
        cv2.add(window, bright, dst=window)
        cv2.subtract(window, dark, dst=window)


class Overlay:
    """Burned-in text: a frame counter and a clock that change every frame (top left), a logo (bottom right).

    Parameters
    ----------
    width, height : int
    fps : float
        For the frame counter (frame = round(t * fps)).
    level : int
        Grey level of the text (dark, as the fish).
    """

    def __init__(self, width, height, fps, level=25):
        self.scale = max(0.4, 1.1 * min(width / 1280.0, height / 1024.0))
        self.thick = max(1, int(round(2.5 * self.scale)))
        self.fps, self.level = float(fps), int(level)
        self.width, self.height = int(width), int(height)
        (tw, th), base = cv2.getTextSize("LAB", cv2.FONT_HERSHEY_SIMPLEX, 1.3 * self.scale, self.thick)
        self.logo_at = (self.width - tw - int(20 * self.scale), self.height - base - int(14 * self.scale))
        self.logo_size = (tw, th)

    def draw(self, out, t_s):
        """Draw the overlays at time ``t_s`` into ``out`` (uint8, in place)."""
        frame = int(round(float(t_s) * self.fps))
        ms = int(round(float(t_s) * 1000.0))
        clock = f"{ms // 3600000:02d}:{ms // 60000 % 60:02d}:{ms // 1000 % 60:02d}.{ms % 1000:03d}"
        font, s, th = cv2.FONT_HERSHEY_SIMPLEX, self.scale, self.thick
        line = int(34 * s)
        cv2.putText(out, f"frame {frame:06d}", (int(12 * s), line), font, s, self.level, th, cv2.LINE_AA)
        cv2.putText(out, clock, (int(12 * s), 2 * line), font, s, self.level, th, cv2.LINE_AA)
        x, y = self.logo_at
        tw, tht = self.logo_size
        cv2.circle(out, (x - int(0.8 * tht), y - tht // 2), int(0.6 * tht), self.level, -1, cv2.LINE_AA)
        cv2.putText(out, "LAB", (x, y), font, 1.3 * s, self.level, th, cv2.LINE_AA)
