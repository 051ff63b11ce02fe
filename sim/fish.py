"""The synthetic fish seen from above: a bending midline, a width profile, fins, eyes — and its truth.

The body is an inextensible midline (:func:`rig.body.body_curve`) whose lateral displacement is the
body-wave model scaled by the fish's activity plus the C-bend of a turn. Around it:

- the body outline, from a width profile: a rounded snout, the widest part across the head and eyes,
  tapering to the caudal peduncle; shaded darker toward the spine (nested outlines);
- a caudal fin fanning out from the peduncle; its straight trailing edge crosses the body axis at the
  midline's tail tip (ARCHITECTURE.md: the tail tip is the caudal fin's trailing edge on the axis);
- two semi-transparent pectoral fins that beat, and two dark eyes.

Everything is drawn as an absorption ("density") map, 0 = clear, 255 = black, which the camera turns
into grey levels (backlit: image = light x (1 - density)). Polygons are filled anti-aliased at twice
the resolution and reduced with ``cv2.pyrDown`` (a 5-tap Gaussian), which makes the edges sub-pixel
accurate; the dilation of OpenCV's anti-aliased fill is compensated by insetting the outlines.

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
from sim.config import SimConfig
from sim.swim import SwimState

#: points of the rendering midline (the truth's 21 are resampled from it)
K_RENDER = 61
#: reference point of the body on its axis (body lengths from the snout), where SwimState.x, y is
S_REF = 0.35
#: dilation of OpenCV's anti-aliased polygon fill after the 2x -> 1x reduction (px), measured
AA_DILATION = 0.32
#: pectoral-fin beat (Hz) and half-angle of its sweep (rad)
PECTORAL_HZ = 2.5
PECTORAL_SWEEP = 0.25

_FIX = 8  # fixed-point bits of polygon vertices for cv2.fillPoly
_SCALE = 2  # supersampling factor before pyrDown


def body_half_width(s, width: float):
    """Half-width of the body (body lengths) at arc-length positions ``s`` (body lengths from the snout).

    An elliptical snout up to the widest point at s = 0.2, a cosine taper to the caudal peduncle at
    s = 0.8 (28 % of the widest), closing in a short rounded end at s = 0.86, under the caudal fin.

    Parameters
    ----------
    s : ndarray
        Positions in [0, 0.86].
    width : float
        Widest body width as a fraction of body length.
    """
    s = np.asarray(s, dtype=float)
    h = 0.5 * width
    pk = 0.28
    head = h * np.sqrt(np.clip(1.0 - (1.0 - s / 0.2) ** 2, 0.0, 1.0))
    taper = h * (pk + (1.0 - pk) * 0.5 * (1.0 + np.cos(np.pi * np.clip((s - 0.2) / 0.6, 0.0, 1.0))))
    tail = h * pk * np.sqrt(np.clip(1.0 - ((s - 0.8) / 0.06) ** 2, 0.0, 1.0))
    return np.where(s <= 0.2, head, np.where(s <= 0.8, taper, tail))


def caudal_half_width(s, width: float):
    """Half-width of the caudal fin (body lengths) at ``s`` in [0.76, 1]: from the peduncle to a wide edge."""
    s = np.asarray(s, dtype=float)
    h = 0.5 * width
    u = np.clip((s - 0.76) / 0.24, 0.0, 1.0)
    return h * (0.24 + (0.9 - 0.24) * u**1.4)


# outline samples along the body: dense near the round snout and the rounded end
_S_BODY = np.concatenate(
    [0.2 * (1.0 - np.cos(np.linspace(0.0, 0.5 * np.pi, 14))), np.linspace(0.2, 0.8, 14)[1:],
     0.8 + 0.06 * np.sin(np.linspace(0.0, 0.5 * np.pi, 8))[1:]]
)
_S_CAUDAL = np.linspace(0.76, 1.0, 10)
_SHADE = ((1.0, 0.72), (0.75, 0.86), (0.5, 0.95), (0.25, 1.0))  # (width scale, density relative to the body)


def _unit_circle(n):
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


_CIRCLE12 = _unit_circle(12)
_CIRCLE16 = _unit_circle(16)


def inset_polygon(poly, d: float):
    """Move every vertex of a closed polygon inward by ``d`` (px), along the mitred vertex normal.

    Parameters
    ----------
    poly : ndarray, shape (M, 2)
        Closed polygon (x, y), either orientation, image coordinates.
    d : float
        Inset distance (px); negative grows the polygon.

    Returns
    -------
    ndarray, shape (M, 2)
    """
    p = np.asarray(poly, dtype=float)
    e = np.roll(p, -1, axis=0) - p
    n = np.stack([e[:, 1], -e[:, 0]], axis=-1)
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)[:, None]
    area2 = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if area2 < 0:  # make n point inward
        n = -n
    vn = n + np.roll(n, 1, axis=0)
    vlen = np.maximum(np.hypot(vn[:, 0], vn[:, 1]), 1e-12)
    vn /= vlen[:, None]
    cos_half = np.clip(np.sum(vn * n, axis=1), 0.5, 1.0)
    return p + (d / cos_half)[:, None] * vn


@dataclass
class FishShapes:
    """One instant of the fish as polygons (image px) and its ground-truth midline.

    Attributes
    ----------
    midline : ndarray, shape (K_RENDER, 2)
        Snout to tail tip, image px.
    layers : list of (list of ndarray (M, 2), int)
        Polygons and their density (0-255), in drawing order (increasing density).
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


def inset_profile(s, hw, d: float, length: float):
    """Inset the outline of a straight body, given as a half-width profile, by ``d`` px.

    The upper outline (s * length, hw * length) moves by ``d`` along its inward normal: the sides come
    in by ``d`` and the ends (where hw is 0) move inward along the axis. Used once per model to
    pre-compensate the dilation of the anti-aliased fill (:data:`AA_DILATION`).

    Parameters
    ----------
    s, hw : ndarray, shape (M,)
        Positions along the body and half-widths there (body lengths), s increasing.
    d : float
        Inset (px).
    length : float
        Body length (px).

    Returns
    -------
    s_in, hw_in : ndarray, shape (M,)
        The inset profile (body lengths); hw_in >= 0.
    """
    x, y = np.asarray(s, float) * length, np.asarray(hw, float) * length
    tx, ty = np.gradient(x), np.gradient(y)
    norm = np.maximum(np.hypot(tx, ty), 1e-12)
    nx, ny = ty / norm, -tx / norm
    return (x + d * nx) / length, np.maximum(y + d * ny, 0.0) / length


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
        self.d_body = float(sim.fish_contrast) * 255.0
        d = AA_DILATION
        # outlines inset once, in the body's own frame, so that the dilated fill lands on the profile
        sb, hb = inset_profile(_S_BODY, body_half_width(_S_BODY, sim.body_width), d, L)
        sc = _S_CAUDAL.copy()
        sc, hc = inset_profile(sc, caudal_half_width(sc, sim.body_width), d, L)
        sc[-1], hc[-1] = 1.0 - d / L, max(float(caudal_half_width(1.0, sim.body_width)) - d / L, 0.0)
        self._nb, self._nc = sb.size, sc.size
        s_all = np.concatenate([sb, sc, [0.2, 0.075]])
        self._wi, self._ww = _interp_weights(s_all, K_RENDER)
        self._hb = hb * L
        self._hc = hc * L
        self._scales = np.array([sc_ for sc_, _ in _SHADE])[:, None, None]
        self._shade_d = [rel * self.d_body for _, rel in _SHADE]
        self._hw_fin_base = 0.7 * float(body_half_width(0.2, sim.body_width)) * L
        self._fin = (max(0.05 * L - d, 0.1), max(0.0175 * L - d, 0.1))
        self._eye = (max(0.03 * L - d, 0.1), max(0.022 * L - d, 0.1), 0.3 * sim.body_width * L)

    # ------------------------------------------------------------------ midline
    def body_frame_midline(self, state: SwimState, t_s: float) -> np.ndarray:
        """Midline in the fish's own frame (body lengths): x from the snout toward the tail, y lateral.

        Returns
        -------
        ndarray, shape (K_RENDER, 2)
            Evenly spaced by arc length, snout first.
        """
        amp = float(state.activity)
        bend = float(state.bend)
        wave = self.wave

        def lateral(s):
            y = -bend * (s - S_REF) ** 2
            if amp != 0.0:
                y = y + amp * wave.lateral(s, t_s)
            return y

        return body.body_curve(lateral, k=K_RENDER, samples=121)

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
        tang = np.gradient(mid, axis=0)
        i, w = self._wi, self._ww
        p = mid[i] * (1.0 - w) + mid[i + 1] * w
        t = tang[i] * (1.0 - w) + tang[i + 1] * w
        t /= np.hypot(t[:, 0], t[:, 1])[:, None]
        n = np.stack([-t[:, 1], t[:, 0]], axis=-1)
        nb, nc = self._nb, self._nc
        pb, ntb = p[:nb], n[:nb]
        pc, ntc = p[nb : nb + nc], n[nb : nb + nc]
        # body outline and its shading: nested outlines, darker toward the spine
        off = ntb[None] * (self._hb[None, :, None] * self._scales)
        left, right = pb[None] + off, pb[None] - off
        rings = np.concatenate([left, right[:, ::-1][:, 1:-1]], axis=1)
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
        ell = np.outer(_CIRCLE16[:, 0] * ea, te) + np.outer(_CIRCLE16[:, 1] * eb, ne)
        eyes = [pe + eo * ne + ell, pe - eo * ne + ell]
        sim = self.sim
        db = self.d_body
        items = [(fins, sim.fin_opacity * db), ([caudal], sim.caudal_opacity * db)]
        items += [([rings[j]], self._shade_d[j]) for j in range(len(self._shade_d))]
        items.append((eyes, min(255.0, 1.35 * db)))
        items.sort(key=lambda it: it[1])
        layers = [(polys, int(round(min(v, 255.0)))) for polys, v in items if v > 0.5]
        solid = [rings[0]] + ([caudal] if sim.caudal_opacity >= 0.5 else []) + (fins if sim.fin_opacity >= 0.5 else [])
        lo = np.minimum(np.minimum(rings[0].min(axis=0), caudal.min(axis=0)), np.minimum(fins[0].min(axis=0), fins[1].min(axis=0)))
        hi = np.maximum(np.maximum(rings[0].max(axis=0), caudal.max(axis=0)), np.maximum(fins[0].max(axis=0), fins[1].max(axis=0)))
        lo = np.minimum(lo, np.minimum(eyes[0].min(axis=0), eyes[1].min(axis=0)))
        hi = np.maximum(hi, np.maximum(eyes[0].max(axis=0), eyes[1].max(axis=0)))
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


def _fixed(poly, x0, y0):
    return np.rint((poly - (x0, y0)) * (_SCALE << _FIX)).astype(np.int32)


def rasterise(layers, roi) -> np.ndarray:
    """Draw density layers into a window, anti-aliased at 2x and reduced with ``cv2.pyrDown``.

    Parameters
    ----------
    layers : list of (list of ndarray (M, 2), int)
        Polygons in image px and their density 0-255, drawn in order (each over the previous).
    roi : tuple of int
        (x0, y0, x1, y1) window in image px, end-exclusive.

    Returns
    -------
    ndarray, shape (y1 - y0, x1 - x0), uint8
        Density; pixel (i, j) of the window is image pixel (y0 + i, x0 + j).
    """
    x0, y0, x1, y1 = roi
    buf = np.zeros(((y1 - y0) * _SCALE, (x1 - x0) * _SCALE), np.uint8)
    for polys, value in layers:
        cv2.fillPoly(buf, [_fixed(p, x0, y0) for p in polys], int(value), cv2.LINE_AA, _FIX)
    return cv2.pyrDown(buf)


def solid_area(polys) -> float:
    """Area (px^2) of the union of polygons (image px), from their anti-aliased coverage.

    The polygons are expected inset by :data:`AA_DILATION` (as :meth:`FishModel.shapes` makes them),
    so the coverage is the area of the outlines before the inset.
    """
    if not polys:
        return 0.0
    allp = np.concatenate(polys)
    roi = roi_of((allp[:, 0].min(), allp[:, 1].min(), allp[:, 0].max(), allp[:, 1].max()), 3, 1 << 30, 1 << 30)
    x0, y0, x1, y1 = roi
    buf = np.zeros(((y1 - y0) * _SCALE, (x1 - x0) * _SCALE), np.uint8)
    cv2.fillPoly(buf, [_fixed(p, x0, y0) for p in polys], 255, cv2.LINE_AA, _FIX)
    return float(buf.sum(dtype=np.int64)) / 255.0 / (_SCALE * _SCALE)


def blob_polygon(cx: float, cy: float, length: float, angle: float, lumps: np.ndarray) -> np.ndarray:
    """An irregular elongated blob (the distractor), image px.

    Parameters
    ----------
    cx, cy : float
        Centre (px).
    length : float
        Long axis (px); the short axis is 0.6 of it.
    angle : float
        Orientation of the long axis (rad).
    lumps : ndarray, shape (3,)
        Amplitudes of radial lumps (fractions of the radius).
    """
    a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    r = 1.0 + lumps[0] * np.sin(2 * a + 0.7) + lumps[1] * np.sin(3 * a + 1.9) + lumps[2] * np.sin(5 * a)
    ex, ey = 0.5 * length * r * np.cos(a), 0.3 * length * r * np.sin(a)
    ca, sa = math.cos(angle), math.sin(angle)
    return np.stack([cx + ca * ex - sa * ey, cy + sa * ex + ca * ey], axis=-1)
