"""The synthetic top-view camera: realistic grey frames of a swimming fish, with ground truth.

A backlit tank (a bright, unevenly lit background with walls, a little dirt and their reflections)
seen from above, a dark fish swimming in it (:mod:`sim.fish`, :mod:`sim.swim`), a drifting distractor,
slight blur and sensor noise. Frames are a pure function of (seed, time): random access in any order
(a live camera skips frames) gives the same pixels.

Speed (ARCHITECTURE.md budgets: <= 1 ms a frame at 1280x1024 on the 2-core dev machine). Per frame:

- one full-frame ``cv2.add`` of the cached, offset background and a noise slice: the noise is a bank
  of precomputed Gaussian noise, larger than the frame, from which each frame takes a window at an
  offset hashed from (seed, time);
- the fish (and distractor, and a wall reflection when near a wall) rasterised, blurred and
  composited only in their windows: ``frame -= background * density``, so the noise stays on the fish.

The image model, per pixel: ``grey = light * (1 - density) + noise``, light the background
(illumination gradient, walls, dirt), density the fish's absorption (0 clear, 1 black).

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel. Angles in
radians, ``atan2(dy, dx)`` in image coordinates. Times in seconds.

Over 400 lines because a frame is one cached pipeline (background, noise bank, the fish rendered in its
window, the scene's extras) whose steps share the camera's caches.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from rig.config import FRAME_SIZE_RANGE, FishConfig
from rig.poses import Pose
from sim import fish as fishmod
from sim import scene
from sim.config import SimConfig, fish_length_for
from sim.preference import swim_path
from sim.swim import SWIM_DT, DriftPath, SwimState, Tank, check_fits, make_wave, wave_travelling_index

#: extra rows and columns of the noise bank beyond the frame: 64 x 64 distinct windows
NOISE_BANK_PAD = 64
_MASK64 = (1 << 64) - 1


def _mix64(*values: int) -> int:
    """A 64-bit hash of integers (splitmix64 finaliser, chained): cheap, deterministic, well mixed."""
    h = 0x9E3779B97F4A7C15
    for v in values:
        h = (h ^ (int(v) & _MASK64)) & _MASK64
        h = ((h ^ (h >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
        h = ((h ^ (h >> 27)) * 0x94D049BB133111EB) & _MASK64
        h ^= h >> 31
    return h


def make_background(width: int, height: int, sim: SimConfig, tank: Tank, seed: int) -> np.ndarray:
    """The static backlit tank: light level per pixel, before the fish and noise.

    Illumination falling off toward the corners by ``sim.illumination_gradient`` (with a slight tilt),
    low-frequency blotches (+-1 %), a few dark specks of dirt, darker glass outside the tank's inner
    rectangle and a dark line along its walls.

    Returns
    -------
    ndarray, shape (height, width), uint8
    """
    rng = np.random.default_rng([int(seed), 0xB6])
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    nx = (xx - 0.5 * (width - 1)) / (0.5 * width)
    ny = (yy - 0.5 * (height - 1)) / (0.5 * height)
    g = float(sim.illumination_gradient)
    light = sim.background_level * (1.0 - g * 0.5 * (nx * nx + ny * ny)) * (1.0 - 0.25 * g * nx)
    coarse = rng.normal(size=(height // 48 + 3, width // 48 + 3)).astype(np.float32)
    light *= 1.0 + 0.01 * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    # darker glass beyond the walls, a wall line along them
    shade = np.ones((height, width), np.float32)
    ix0, iy0 = int(math.ceil(tank.x0)), int(math.ceil(tank.y0))
    ix1, iy1 = int(math.floor(tank.x1)), int(math.floor(tank.y1))
    outside = np.ones((height, width), bool)
    outside[iy0 : iy1 + 1, ix0 : ix1 + 1] = False
    shade[outside] = 0.86
    cv2.rectangle(shade, (ix0, iy0), (ix1, iy1), 0.68, 2, cv2.LINE_AA)
    # dirt: small soft specks
    dirt = np.zeros((height, width), np.float32)
    for _ in range(int(30 * width * height / (1280 * 1024)) + 2):
        c = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.circle(dirt, c, int(rng.integers(1, 3)), float(rng.uniform(0.08, 0.3)), -1, cv2.LINE_AA)
    dirt = cv2.GaussianBlur(dirt, (5, 5), 0.8)
    img = light * shade * (1.0 - dirt)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def make_noise_bank(width: int, height: int, sigma: float, seed: int):
    """Gaussian sensor noise, larger than the frame, stored offset to be unsigned.

    Returns
    -------
    bank : ndarray, shape (height + NOISE_BANK_PAD, width + NOISE_BANK_PAD), uint8
        ``round(sigma * z) + offset``, clipped to [0, 2 * offset].
    offset : int
        ``ceil(4 * sigma)`` (0 without noise), to subtract from the background once.
    """
    if sigma <= 0:
        return np.zeros((height + NOISE_BANK_PAD, width + NOISE_BANK_PAD), np.uint8), 0
    offset = min(int(math.ceil(4.0 * sigma)), 127)
    rng = np.random.default_rng([int(seed), 0x4015E])
    z = rng.standard_normal((height + NOISE_BANK_PAD, width + NOISE_BANK_PAD), dtype=np.float32)
    bank = np.clip(np.rint(z * sigma) + offset, 0, 2 * offset).astype(np.uint8)
    return bank, offset


def blur_kernel(blur_sigma: float):
    """The Gaussian (kernel size, sigma) of the optical blur, or (0, 0) for none.

    The pixel's own footprint (exact box coverage) comes on top, as in a real camera.
    """
    s = float(blur_sigma)
    if s < 0.05:
        return 0, 0.0
    return 2 * int(math.ceil(2.5 * s)) + 1, s


def check_settings(width, height, fps, seed, sim: SimConfig | None = None) -> None:
    """Raise ValueError, naming the value, where :class:`SimCamera` cannot film with these settings: a
    size, rate or seed out of range, or a fish too long for the tank. Renders nothing.

    Parameters
    ----------
    width, height : int
        Frame size (px).
    fps : float
        Frame rate (Hz).
    seed : int
    sim : SimConfig, optional
        Default ``SimConfig()``.
    """
    lo, hi = FRAME_SIZE_RANGE
    for name, value in (("width", width), ("height", height)):
        if int(value) != value or not lo <= int(value) <= hi:
            raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    sim = sim if sim is not None else SimConfig()
    check_fits(fish_length_for(int(width), int(height), sim), Tank.for_frame(int(width), int(height), sim.tank_margin))


class SimCamera:
    """A synthetic top-view camera filming one swimming fish, with its ground truth.

    Parameters
    ----------
    width, height : int
        Frame size (px).
    fps : float
        Frame rate (Hz); ``render(i)`` is the frame at t = i / fps.
    seed : int
        Random seed of the swim path, background, noise and distractor.
    fish : rig.config.FishConfig, optional
        The bone chain of the truth (default ``FishConfig()``: 8 equal bones).
    sim : SimConfig, optional
        Every difficulty knob (default ``SimConfig()``: realistic).

    Raises
    ------
    ValueError
        A size, rate or seed out of range, or a fish too long for the tank.
    """

    def __init__(self, width: int = 1280, height: int = 1024, fps: float = 200.0, seed: int = 1,
                 fish: FishConfig | None = None, sim: SimConfig | None = None):
        check_settings(width, height, fps, seed, sim)
        self.width, self.height, self.fps, self.seed = int(width), int(height), float(fps), int(seed)
        self.fish = fish if fish is not None else FishConfig()
        sim = sim if sim is not None else SimConfig()
        self.sim = sim = dataclasses.replace(sim, fish_length_px=fish_length_for(self.width, self.height, sim))
        self.tank = Tank.for_frame(self.width, self.height, sim.tank_margin)
        self.wave = make_wave(sim)
        self.model = fishmod.FishModel(sim, self.fish.fractions, self.wave)
        self.path = swim_path(sim, self.tank, self.seed)  # the seeded path, with a preference where [sim] has one
        self.background = make_background(self.width, self.height, sim, self.tank, self.seed)
        self._noise, self._noise_offset = make_noise_bank(self.width, self.height, sim.noise_sigma, self.seed)
        self._bg_offset = cv2.subtract(self.background, self._noise_offset) if self._noise_offset else self.background
        self._blur_k, self._blur_s = blur_kernel(sim.blur_sigma)
        self._pad = 3 + self._blur_k // 2
        self.distractor = None
        if sim.distractor and sim.distractor_contrast > 0:
            size = sim.distractor_size * sim.fish_length_px
            rng = np.random.default_rng([self.seed, 0xD15])
            self.distractor = dict(
                path=DriftPath(self.tank, radius=size, seed=self.seed),
                length=size,
                shape=fishmod.blob_shape(rng.uniform(-0.12, 0.12, 3)),
                density=int(round(min(1.0, sim.distractor_contrast * sim.fish_contrast) * 255)),
            )
        self._ti = None
        L = sim.fish_length_px
        self.flow = scene.Flow(self.width, self.height, sim.flow, sim.flow_speed * L, 0.6 * L, self.seed) if sim.flow > 0 else None
        self.splash = None
        if sim.splash_at_s >= 0:
            # beside the fish when it comes: 1.2 body lengths to its side, kept in the tank
            st = self.path.state_at(sim.splash_at_s)
            a = st.heading + math.pi / 2
            cx = min(max(st.x + 1.2 * L * math.cos(a), self.tank.x0 + 0.3 * L), self.tank.x1 - 0.3 * L)
            cy = min(max(st.y + 1.2 * L * math.sin(a), self.tank.y0 + 0.3 * L), self.tank.y1 - 0.3 * L)
            self.splash = scene.Splash(cx, cy, sim.splash_at_s, sim.splash_s, 0.6 * L, self.seed)
        self.overlay = scene.Overlay(self.width, self.height, self.fps) if sim.overlay else None
        # one frame, untimed: numba loads (or, the first time, compiles) the sim's kernels here, not
        # in the first frame of a live camera
        self.render_at(0.0)

    @property
    def shape(self) -> tuple:
        """(height, width) of the frames."""
        return (self.height, self.width)

    # ------------------------------------------------------------------ frames
    def render(self, index: int, out: np.ndarray | None = None) -> np.ndarray:
        """Frame ``index`` (t = index / fps).

        Parameters
        ----------
        index : int
            Frame index, >= 0.
        out : ndarray, shape (height, width), uint8, C-contiguous, optional
            Where to draw (avoids an allocation).

        Returns
        -------
        ndarray, shape (height, width), uint8
            Grey frame, image coordinates.
        """
        if int(index) != index or index < 0:
            raise ValueError(f"index must be a non-negative integer, got {index!r}")
        return self.render_at(int(index) / self.fps, out)

    def render_at(self, t_s: float, out: np.ndarray | None = None) -> np.ndarray:
        """The frame exposed at time ``t_s`` (s, from 0; any time, not only on the frame grid)."""
        t = self._check_t(t_s)
        return self.render_state(self.path.state_at(t), t, out)

    def render_state(self, state: SwimState, t_s: float, out: np.ndarray | None = None) -> np.ndarray:
        """Render the fish in a given swim state at time ``t_s`` (s) (the distractor and noise at ``t_s``).

        This is what :meth:`render_at` does with the seeded path's state; tests use it to move a fish
        by a known amount.
        """
        if out is None:
            out = np.empty((self.height, self.width), np.uint8)
        elif out.shape != (self.height, self.width) or out.dtype != np.uint8 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous uint8 array of shape {(self.height, self.width)}")
        if self._noise_offset:
            h = _mix64(self.seed, int(round(float(t_s) * 1e9)))
            dy, dx = h % NOISE_BANK_PAD, (h >> 20) % NOISE_BANK_PAD
            cv2.add(self._bg_offset, self._noise[dy : dy + self.height, dx : dx + self.width], dst=out)
        else:
            np.copyto(out, self.background)
        if self.flow is not None:
            self.flow.draw(out, t_s)
        if self.splash is not None:
            self.splash.draw(out, t_s)
        if self.distractor is not None:
            self._draw_distractor(out, t_s)
        midline = self.model.midline(state, t_s)
        shapes = self.model.shapes(midline, t_s)
        if self.sim.reflections and self.sim.reflection_strength > 0:
            self._draw_reflections(out, shapes)
        self._composite(out, shapes.layers, shapes.bbox)
        if self.sim.polarity == "bright":
            cv2.bitwise_not(out, dst=out)  # a bright fish on a dark tank: the backlit scene's negative
        if self.overlay is not None:
            self.overlay.draw(out, t_s)
        return out

    def _composite(self, out, layers, bbox, keep=None):
        """``out -= background * density`` in the window of ``bbox`` (keep: a function zeroing parts)."""
        roi = fishmod.roi_of(bbox, self._pad, self.width, self.height)
        if roi is None:
            return
        density = fishmod.rasterise(layers, roi)
        if self._blur_k:
            density = cv2.GaussianBlur(density, (self._blur_k, self._blur_k), self._blur_s)
        if keep is not None:
            keep(density, roi)
        self._darken(out, density, roi)

    def _darken(self, out, density, roi):
        """``out -= background * density / 255`` in a window (density uint8, already blurred)."""
        x0, y0, x1, y1 = roi
        dark = cv2.multiply(self.background[y0:y1, x0:x1], density, scale=1.0 / 255.0)
        window = out[y0:y1, x0:x1]
        cv2.subtract(window, dark, dst=window)

    def _draw_distractor(self, out, t_s):
        """The drifting blob: no truth depends on it, so OpenCV's quicker anti-aliased fill will do."""
        d = self.distractor
        cx, cy, angle = d["path"].at(t_s)
        poly = fishmod.place(d["shape"], cx, cy, d["length"], angle)
        roi = fishmod.roi_of((poly[:, 0].min(), poly[:, 1].min(), poly[:, 0].max(), poly[:, 1].max()),
                             self._pad, self.width, self.height)
        if roi is None:
            return
        x0, y0, x1, y1 = roi
        density = np.zeros((y1 - y0, x1 - x0), np.uint8)
        pts = np.rint((poly - (x0, y0)) * 256.0).astype(np.int32)
        cv2.fillPoly(density, [pts], d["density"], cv2.LINE_AA, 8)
        self._darken(out, density, roi)

    def _draw_reflections(self, out, shapes: fishmod.FishShapes):
        """Faint mirror images of the body and caudal fin in the walls, seen only beyond the walls."""
        t = self.tank
        xmin, ymin, xmax, ymax = shapes.bbox
        strength = self.sim.reflection_strength
        polys = [shapes.outline, shapes.caudal]
        value = int(round(strength * self.model.d_body))
        if value <= 0:
            return
        # a mirror image is visible where it falls between a wall and the frame's edge
        walls = []
        if 2 * t.x0 - xmin > -0.5:
            walls.append(("x", t.x0))
        if 2 * t.x1 - xmax < self.width - 0.5:
            walls.append(("x", t.x1))
        if 2 * t.y0 - ymin > -0.5:
            walls.append(("y", t.y0))
        if 2 * t.y1 - ymax < self.height - 0.5:
            walls.append(("y", t.y1))
        for axis, w in walls:
            col = 0 if axis == "x" else 1
            mirrored = []
            for p in polys:
                q = p.copy()
                q[:, col] = 2.0 * w - q[:, col]
                mirrored.append(q)
            allq = np.concatenate(mirrored)
            bbox = (allq[:, 0].min(), allq[:, 1].min(), allq[:, 0].max(), allq[:, 1].max())
            self._composite(out, [(mirrored, value)], bbox, keep=self._beyond_wall(axis, w))

    def _beyond_wall(self, axis, w):
        """A function that zeroes the part of a window's density inside the tank, across wall ``w``."""
        inner = 0.5 * ((self.tank.x0 + self.tank.x1) if axis == "x" else (self.tank.y0 + self.tank.y1))

        def keep(density, roi):
            x0, y0, x1, y1 = roi
            lo = x0 if axis == "x" else y0
            n = density.shape[1] if axis == "x" else density.shape[0]
            idx = np.arange(lo, lo + n)
            inside = idx > w if w < inner else idx < w
            if axis == "x":
                density[:, inside] = 0
            else:
                density[inside, :] = 0

        return keep

    # ------------------------------------------------------------------ truth
    def truth(self, index: int) -> Pose:
        """Ground-truth Pose of frame ``index`` (t = index / fps); see :meth:`truth_at`."""
        if int(index) != index or index < 0:
            raise ValueError(f"index must be a non-negative integer, got {index!r}")
        return self.truth_at(int(index) / self.fps)

    def truth_at(self, t_s: float) -> Pose:
        """Ground-truth Pose at time ``t_s`` (s): what :meth:`render_at` drew.

        Midline snout -> tail tip (21 points, image px), head, tail, heading (bone 0 + pi), bones
        (``fish.n_bones`` chord angles, rad, :func:`rig.body.bone_angles_from_midline`), length (px),
        area (body and fins at >= 50 % opacity, px^2), confidence 1.
        """
        t = self._check_t(t_s)
        return self.truth_state(self.path.state_at(t), t)

    def truth_state(self, state: SwimState, t_s: float) -> Pose:
        """Ground truth of the fish in a given swim state at ``t_s`` (s) (see :meth:`render_state`)."""
        midline = self.model.midline(state, t_s)
        return self.model.truth(midline, self.model.shapes(midline, t_s))

    def _check_t(self, t_s) -> float:
        try:
            t = float(t_s)
        except (TypeError, ValueError):
            raise ValueError(f"t_s must be a number, got {t_s!r}") from None
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"t_s must be finite and >= 0, got {t_s!r}")
        return t

    # ------------------------------------------------------------------ parameters
    @property
    def travelling_index(self) -> float:
        """Travelling index of the body wave, measured with :func:`rig.body.travelling_index`."""
        if self._ti is None:
            self._ti = wave_travelling_index(self.wave)
        return self._ti

    def sidecar(self) -> dict:
        """Every generator parameter, for the truth's JSON sidecar (JSON-ready values)."""
        from rig import version

        sim = self.sim
        wave = dataclasses.asdict(self.wave)
        wave["model"] = type(self.wave).__name__
        fr = [float(f) for f in self.fish.fractions]
        return {
            "source": "sim",
            "generator": "sim.camera.SimCamera",
            "version": version.describe(),
            "fps": self.fps,
            "width": self.width,
            "height": self.height,
            "frame_size": [self.width, self.height],
            "n_bones": self.fish.n_bones,
            "bone_fractions": fr,
            "bone_lengths_px": [f * sim.fish_length_px for f in fr],
            "fish_length_mm": self.fish.length_mm,
            "seed": self.seed,
            "noise_sigma": sim.noise_sigma,
            "fin_opacity": sim.fin_opacity,
            "caudal_opacity": sim.caudal_opacity,
            "wave": sim.wave,
            "freq_hz": sim.freq_hz,
            "amplitude": sim.amplitude,
            "wavelength": sim.wavelength,
            "travelling_r": sim.travelling_r,
            "travelling_index": self.travelling_index,
            "distractor": sim.distractor,
            "reflections": sim.reflections,
            "sim": dataclasses.asdict(sim),
            "wave_model": {k: (list(v) if isinstance(v, tuple) else v) for k, v in wave.items()},
            "tank_px": self.tank.as_list(),
            "pectoral_hz": fishmod.PECTORAL_HZ,
            "swim_dt_s": SWIM_DT,
            "noise_bank": {"pad": NOISE_BANK_PAD, "offset": self._noise_offset},
            "antialias": "exact pixel coverage (sim.raster), then Gaussian blur",
        }
