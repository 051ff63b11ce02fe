"""The synthetic fish seen from above: a bending midline, a width profile, fins, eyes — and its truth.

The body is an inextensible midline (:func:`rig.body.body_curve`) whose lateral displacement is the
body-wave model scaled by the fish's activity plus the C-bend of a turn. Around it:

- the body outline, from a width profile: a rounded snout, the widest part across the head and eyes,
  tapering to the caudal peduncle; shaded darker toward the spine (nested outlines);
- a caudal fin fanning out from the peduncle; its straight trailing edge crosses the body axis at the
  midline's tail tip (ARCHITECTURE.md: the tail tip is the caudal fin's trailing edge on the axis);
- two semi-transparent pectoral fins that beat, and two dark eyes.

Everything is drawn as an absorption ("density") map, 0 = clear, 255 = black, which the camera turns
into grey levels (backlit: image = light x (1 - density)). Densities of overlapping parts add (a fin
over the body is darker), clipped at black. Polygons are rasterised with their exact pixel coverage
(:func:`sim.raster.coverage`), so the rendering is sub-pixel accurate: the truth lines up with the
pixels, and a fish moved by a fraction of a pixel moves its pixels' centroid by that fraction.

Coordinates: image pixels, x to the right, y down, (0, 0) the centre of the top-left pixel. Angles in
radians, ``atan2(dy, dx)`` in image coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rig import body
from rig.poses import Pose
from sim import raster
from sim.config import SimConfig
from sim.swim import S_AHEAD, SwimState

#: points of the rendering midline (the truth's 21 are resampled from it)
K_RENDER = 61
#: integration samples of the body curve (rig.body.body_curve's ``samples``)
BODY_SAMPLES = 121
#: reference point of the body on its axis (body lengths from the snout), where SwimState.x, y is
S_REF = S_AHEAD
#: half-width of the caudal peduncle (s = 0.8) relative to the widest body half-width
PEDUNCLE = 0.28
#: pectoral-fin beat (Hz) and half-angle of its sweep (rad)
PECTORAL_HZ = 2.5
PECTORAL_SWEEP = 0.25



def body_half_width(s, width: float):
    """Half-width of the body (body lengths) at arc-length positions ``s`` (body lengths from the snout).

    An elliptical snout up to the widest point at s = 0.2, then a cosine taper to the caudal peduncle
    at s = 0.8 (28 % of the widest), where the caudal fin takes over.

    Parameters
    ----------
    s : ndarray
        Positions in [0, 0.8].
    width : float
        Widest body width as a fraction of body length.
    """
    s = np.asarray(s, dtype=float)
    h = 0.5 * width
    head = h * np.sqrt(np.clip(1.0 - (1.0 - s / 0.2) ** 2, 0.0, 1.0))
    taper = h * (PEDUNCLE + (1.0 - PEDUNCLE) * 0.5 * (1.0 + np.cos(np.pi * np.clip((s - 0.2) / 0.6, 0.0, 1.0))))
    return np.where(s <= 0.2, head, taper)


def caudal_half_width(s, width: float, spread: float = 0.9):
    """Half-width of the caudal fin (body lengths) at ``s`` in [0.8, 1]: from the peduncle to a wide edge.

    At s = 0.8 it is the body's width there, so body and fin abut without a seam or an overlap; the
    trailing edge is ``spread`` times the widest body width.
    """
    s = np.asarray(s, dtype=float)
    h = 0.5 * width
    u = np.clip((s - 0.8) / 0.2, 0.0, 1.0)
    return h * (PEDUNCLE + (float(spread) - PEDUNCLE) * u**1.5)


# outline samples along the body: dense near the round snout and the rounded end
_S_BODY = np.concatenate([0.2 * (1.0 - np.cos(np.linspace(0.0, 0.5 * np.pi, 14))), np.linspace(0.2, 0.8, 16)[1:]])
_S_CAUDAL = np.linspace(0.8, 1.0, 9)
#: body shading: nested outlines (width scale, density added, relative to the body's core density)
_SHADE = ((1.0, 0.8), (0.55, 0.2))


def _unit_circle(n):
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


_CIRCLE12 = _unit_circle(12)
_CIRCLE14 = _unit_circle(14)


@dataclass
class FishShapes:
    """One instant of the fish as polygons (image px) and its ground-truth midline.

    Attributes
    ----------
    midline : ndarray, shape (K_RENDER, 2)
        Snout to tail tip, image px.
    layers : list of (list of ndarray (M, 2), float)
        Polygons and the density (0-255) each adds where it covers (densities add).
    solid : list of ndarray (M, 2)
        The polygons drawn at >= 50 % opacity (body and such fins), for the truth area.
    bbox : tuple of float
        (xmin, ymin, xmax, ymax) of every polygon, image px.
    outline, caudal : ndarray (M, 2)
        The body's outer outline and the caudal fin (for the wall reflections).
    """

    midline: np.ndarray
    layers: list
    solid: list
    bbox: tuple
    outline: np.ndarray
    caudal: np.ndarray


def _interp_weights(s, k):
    """Index and weight to interpolate a k-point uniform-arc-length polyline at fractions s."""
    u = np.clip(np.asarray(s, float), 0.0, 1.0) * (k - 1)
    i = np.minimum(u.astype(int), k - 2)
    return i, (u - i)[:, None]


class FishModel:
    """The synthetic fish's shape and motion (from ``[sim]``) and the bone chain (from ``[fish]``).

    Parameters
    ----------
    sim : SimConfig
    fractions : ndarray, shape (N,)
        Bone-length fractions (``FishConfig.fractions``).
    wave : rig.body.StandingWave or rig.body.TravellingWave
        The body-wave model (``sim.swim.make_wave``).
    """

    def __init__(self, sim: SimConfig, fractions, wave):
        self.sim = sim
        self.fractions = body.bone_fractions(len(fractions), fractions)
        self.wave = wave
        self.length = L = float(sim.fish_length_px)
        if not L > 0:
            raise ValueError("fish_length_px is 0 (auto): resolve it for the frame with sim.config.fish_length_for first")
        self.d_body = float(sim.fish_contrast) * 255.0
        sb, hb = _S_BODY, body_half_width(_S_BODY, sim.body_width)
        sc, hc = _S_CAUDAL, caudal_half_width(_S_CAUDAL, sim.body_width, sim.caudal_spread)
        self._nb, self._nc = sb.size, sc.size
        s_all = np.concatenate([sb, sc, [0.2, 0.075]])
        self._wi, self._ww = _interp_weights(s_all, K_RENDER)
        self._hb = hb * L
        self._hc = hc * L
        self._scales = np.array([sc_ for sc_, _ in _SHADE])[:, None, None]
        self._shade_d = [rel * self.d_body for _, rel in _SHADE]
        self._hw_fin_base = 0.7 * float(body_half_width(0.2, sim.body_width)) * L
        self._fin = (0.05 * L, 0.0175 * L)
        # the body curve's samples and the wave's two spatial modes: lateral = f cos(wt) + g sin(wt)
        self._s = np.linspace(0.0, 1.0, BODY_SAMPLES)
        self._ds = 1.0 / (BODY_SAMPLES - 1)
        self._mode_cos = np.asarray(wave.lateral(self._s, 0.0), dtype=float)
        self._mode_sin = np.asarray(wave.lateral(self._s, 0.25 / wave.freq_hz), dtype=float)
        self._bend_shape = (self._s - S_REF) ** 2
        self._u_out = np.linspace(0.0, 1.0, K_RENDER)
        self._eye = (0.03 * L, 0.022 * L, 0.3 * sim.body_width * L)

    # ------------------------------------------------------------------ midline
    def lateral(self, state: SwimState, t_s: float):
        """The body's lateral displacement as a function of s (body lengths): wave x activity + C-bend."""
        amp, bend, wave = float(state.activity), float(state.bend), self.wave

        def lateral(s):
            y = -bend * (s - S_REF) ** 2
            if amp != 0.0:
                y = y + amp * wave.lateral(s, t_s)
            return y

        return lateral

    def body_frame_midline(self, state: SwimState, t_s: float) -> np.ndarray:
        """Midline in the fish's own frame (body lengths): x from the snout toward the tail, y lateral.

        Equal (to rounding) to ``rig.body.body_curve(self.lateral(state, t_s), K_RENDER, BODY_SAMPLES)``
        — the same steps with the wave's two spatial modes precomputed (both models are
        ``f(s) cos(wt) + g(s) sin(wt)``), about five times faster, as the live camera needs.

        Returns
        -------
        ndarray, shape (K_RENDER, 2)
            Evenly spaced by arc length, snout first.
        """
        wt = 2.0 * math.pi * self.wave.freq_hz * float(t_s)
        amp = float(state.activity)
        y = (amp * math.cos(wt)) * self._mode_cos + (amp * math.sin(wt)) * self._mode_sin - float(state.bend) * self._bend_shape
        h = self._ds
        dy = np.empty_like(y)
        dy[1:-1] = (y[2:] - y[:-2]) * (0.5 / h)
        dy[0] = (y[1] - y[0]) / h
        dy[-1] = (y[-1] - y[-2]) / h
        dx = np.sqrt(np.clip(1.0 - dy * dy, 0.05, 1.0))
        x = np.empty_like(y)
        x[0] = 0.0
        np.cumsum((dx[1:] + dx[:-1]) * (0.5 * h), out=x[1:])
        arc = np.empty_like(y)
        arc[0] = 0.0
        np.cumsum(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1]), out=arc[1:])
        target = self._u_out * arc[-1]
        out = np.empty((K_RENDER, 2))
        out[:, 0] = np.interp(target, arc, x)
        out[:, 1] = np.interp(target, arc, y)
        return out

    def midline(self, state: SwimState, t_s: float) -> np.ndarray:
        """Midline in image px, snout first, shape (K_RENDER, 2), evenly spaced by arc length.

        The body frame's x axis points along ``state.heading + pi`` (the fish faces ``heading``), and
        the body point (S_REF, 0) sits at (state.x, state.y).
        """
        m = self.body_frame_midline(state, t_s)
        a = state.heading + math.pi
        ca, sa = math.cos(a), math.sin(a)
        bx = (m[:, 0] - S_REF) * self.length
        by = m[:, 1] * self.length
        return np.stack([state.x + ca * bx - sa * by, state.y + sa * bx + ca * by], axis=-1)

    # ------------------------------------------------------------------ shapes
    def shapes(self, midline: np.ndarray, t_s: float) -> FishShapes:
        """Polygons of body, fins and eyes around a midline at time ``t_s`` (s).

        Parameters
        ----------
        midline : ndarray, shape (K_RENDER, 2)
            Snout to tail tip, evenly spaced by arc length (as :meth:`midline` returns), image px.
        t_s : float
            Time (s), for the pectoral-fin beat.
        """
        mid = np.asarray(midline, dtype=float)
        if mid.shape != (K_RENDER, 2):
            raise ValueError(f"midline must have shape ({K_RENDER}, 2), got {mid.shape}")
        tang = np.empty_like(mid)
        tang[1:-1] = mid[2:] - mid[:-2]
        tang[0] = mid[1] - mid[0]
        tang[-1] = mid[-1] - mid[-2]
        i, w = self._wi, self._ww
        p = mid[i] * (1.0 - w) + mid[i + 1] * w
        t = tang[i] * (1.0 - w) + tang[i + 1] * w
        t /= np.hypot(t[:, 0], t[:, 1])[:, None]
        n = t[:, ::-1] * (-1.0, 1.0)
        nb, nc = self._nb, self._nc
        pb, ntb = p[:nb], n[:nb]
        pc, ntc = p[nb : nb + nc], n[nb : nb + nc]
        # body outline and its shading: nested outlines, darker toward the spine
        off = ntb[None] * (self._hb[None, :, None] * self._scales)
        left, right = pb[None] + off, pb[None] - off
        rings = np.concatenate([left, right[:, ::-1][:, :-1]], axis=1)  # snout tip once, straight end
        caudal = np.concatenate([pc + ntc * self._hc[:, None], (pc - ntc * self._hc[:, None])[::-1]])
        # pectoral fins: paddles from the body's sides at s = 0.2, sweeping back and forth
        pf, nf, tf = p[nb + nc], n[nb + nc], t[nb + nc]
        fa, fb = self._fin
        fins = []
        for side, ph in ((1.0, 0.0), (-1.0, 0.6)):
            sweep = 0.95 + PECTORAL_SWEEP * math.sin(2 * math.pi * PECTORAL_HZ * t_s + ph)
            d = math.cos(sweep) * tf + (math.sin(sweep) * side) * nf
            q = np.array([-d[1], d[0]])
            c = pf + side * self._hw_fin_base * nf + fa * d
            fins.append(c + np.outer(_CIRCLE12[:, 0] * fa, d) + np.outer(_CIRCLE12[:, 1] * fb, q))
        # eyes: dark ovals either side of the head
        pe, ne, te = p[-1], n[-1], t[-1]
        ea, eb, eo = self._eye
        ell = np.outer(_CIRCLE14[:, 0] * ea, te) + np.outer(_CIRCLE14[:, 1] * eb, ne)
        eyes = [pe + eo * ne + ell, pe - eo * ne + ell]
        sim = self.sim
        db = self.d_body
        layers = [(fins, sim.fin_opacity * db), ([caudal], sim.caudal_opacity * db)]
        layers += [([rings[j]], self._shade_d[j]) for j in range(len(self._shade_d))]
        layers.append((eyes, 0.5 * db))
        layers = [(polys, float(v)) for polys, v in layers if v > 0.0]
        solid = [rings[0]] + ([caudal] if sim.caudal_opacity >= 0.5 else []) + (fins if sim.fin_opacity >= 0.5 else [])
        allp = np.concatenate([rings[0], caudal, fins[0], fins[1], eyes[0], eyes[1]])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        bbox = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        return FishShapes(midline=mid, layers=layers, solid=solid, bbox=bbox, outline=rings[0], caudal=caudal)

    # ------------------------------------------------------------------ truth
    def truth(self, midline: np.ndarray, shapes: FishShapes | None = None) -> Pose:
        """The ground-truth Pose of a rendered midline (image px).

        Midline resampled to 21 points snout -> tail tip, head and tail its ends, bones the chord
        angles at the bone fractions (:func:`rig.body.bone_angles_from_midline`), heading bone 0 + pi,
        length its arc length, area the body and fins at >= 50 % opacity (px^2), confidence 1.
        """
        mid21 = body.resample_by_arc_length(midline, body.K_MIDLINE)
        bones = body.bone_angles_from_midline(mid21, self.fractions)
        area = solid_area(shapes.solid) if shapes is not None else float("nan")
        return Pose(
            found=True,
            confidence=1.0,
            head=mid21[0].copy(),
            tail=mid21[-1].copy(),
            heading=body.heading_from_bones(bones),
            midline=mid21,
            bones=bones,
            length=float(body.cumulative_arc_length(mid21)[-1]),
            area=area,
        )


# ---------------------------------------------------------------------- rasterising


def roi_of(bbox, pad: int, width: int, height: int):
    """Integer pixel window (x0, y0, x1, y1), end-exclusive, around a bbox with ``pad`` px, clipped.

    Returns None when the window misses the frame.
    """
    x0 = max(int(math.floor(bbox[0])) - pad, 0)
    y0 = max(int(math.floor(bbox[1])) - pad, 0)
    x1 = min(int(math.ceil(bbox[2])) + pad + 1, width)
    y1 = min(int(math.ceil(bbox[3])) + pad + 1, height)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def rasterise(layers, roi) -> np.ndarray:
    """Density of layered polygons in a window, from their exact pixel coverage.

    Parameters
    ----------
    layers : list of (list of ndarray (M, 2), float)
        Polygons in image px and the density (0-255) each adds where it covers a pixel.
    roi : tuple of int
        (x0, y0, x1, y1) window in image px, end-exclusive; the polygons must lie inside it.

    Returns
    -------
    ndarray, shape (y1 - y0, x1 - x0), uint8
        Density, clipped to 255; pixel (i, j) of the window is image pixel (y0 + i, x0 + j).
    """
    polys = [p for ps, _ in layers for p in ps]
    weights = [v for ps, v in layers for _ in ps]
    return cv2.convertScaleAbs(raster.coverage(polys, weights, roi))  # rounds and saturates to 0-255


def solid_area(polys) -> float:
    """Area (px^2) of the union of polygons (image px), from their exact coverage (overlaps once)."""
    if not polys:
        return 0.0
    allp = np.concatenate(polys)
    roi = roi_of((allp[:, 0].min(), allp[:, 1].min(), allp[:, 0].max(), allp[:, 1].max()), 2, 1 << 30, 1 << 30)
    return float(np.clip(raster.coverage(polys, [1.0] * len(polys), roi), 0.0, 1.0).sum())


def blob_shape(lumps, n: int = 24) -> np.ndarray:
    """An irregular elongated blob (the distractor) of unit length, centred on (0, 0), long axis x.

    Parameters
    ----------
    lumps : ndarray, shape (3,)
        Amplitudes of radial lumps (fractions of the radius).
    n : int
        Vertices.

    Returns
    -------
    ndarray, shape (n, 2)
        Short axis 0.6 of the long one.
    """
    a = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
    r = 1.0 + lumps[0] * np.sin(2 * a + 0.7) + lumps[1] * np.sin(3 * a + 1.9) + lumps[2] * np.sin(5 * a)
    return np.stack([0.5 * r * np.cos(a), 0.3 * r * np.sin(a)], axis=-1)


def place(shape, cx: float, cy: float, scale: float, angle: float) -> np.ndarray:
    """A shape (M, 2) scaled, rotated by ``angle`` (rad) and moved to (cx, cy), image px."""
    ca, sa = math.cos(angle) * scale, math.sin(angle) * scale
    return shape @ np.array([[ca, sa], [-sa, ca]]) + (cx, cy)
