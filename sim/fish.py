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

Over 400 lines because the midline and outlines a live camera draws every frame are compiled here, beside
the model whose arrays they read (the numba kernels at the end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rig import body
from rig.poses import Pose
from sim import raster
from sim.compiled import jit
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
        self._scales = np.array([sc_ for sc_, _ in _SHADE])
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
        # rows of each polygon in _shape_points' output: the rings, the caudal fin, the fins, the eyes
        sizes = [2 * self._nb - 1] * self._scales.size + [2 * self._nc] + [_CIRCLE12.shape[0]] * 2 + [_CIRCLE14.shape[0]] * 2
        ends = np.cumsum(sizes).tolist()
        self._parts = list(zip([0] + ends[:-1], ends))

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
        ``f(s) cos(wt) + g(s) sin(wt)``), compiled (:func:`_body_frame_midline`), as the live camera needs.

        Returns
        -------
        ndarray, shape (K_RENDER, 2)
            Evenly spaced by arc length, snout first.
        """
        wt = 2.0 * math.pi * self.wave.freq_hz * float(t_s)
        amp = float(state.activity)
        return _body_frame_midline(amp * math.cos(wt), amp * math.sin(wt), float(state.bend), self._mode_cos,
                                   self._mode_sin, self._bend_shape, self._ds, self._u_out)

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
        sweeps = [0.95 + PECTORAL_SWEEP * math.sin(2 * math.pi * PECTORAL_HZ * t_s + ph) for ph in (0.0, 0.6)]
        pts = _shape_points(mid, self._wi, self._ww, self._nb, self._nc, self._hb, self._hc, self._scales,
                            self._hw_fin_base, self._fin[0], self._fin[1], math.cos(sweeps[0]), math.sin(sweeps[0]),
                            math.cos(sweeps[1]), -math.sin(sweeps[1]), self._eye[0], self._eye[1], self._eye[2],
                            _CIRCLE12, _CIRCLE14)
        # the polygons are consecutive rows of pts: the shading's rings, the caudal fin, two pectoral
        # fins, two eyes (as _shape_points writes them)
        parts = [pts[a:b] for a, b in self._parts]
        rings, (caudal, fin0, fin1, eye0, eye1) = parts[: len(self._scales)], parts[len(self._scales):]
        fins, eyes = [fin0, fin1], [eye0, eye1]
        sim = self.sim
        db = self.d_body
        layers = [(fins, sim.fin_opacity * db), ([caudal], sim.caudal_opacity * db)]
        layers += [([rings[j]], self._shade_d[j]) for j in range(len(self._shade_d))]
        layers.append((eyes, 0.5 * db))
        layers = [(polys, float(v)) for polys, v in layers if v > 0.0]
        solid = [rings[0]] + ([caudal] if sim.caudal_opacity >= 0.5 else []) + (fins if sim.fin_opacity >= 0.5 else [])
        lo, hi = pts.min(axis=0), pts.max(axis=0)  # the inner rings lie within the outline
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


# ---------------------------------------------------------------------- compiled steps
# Each does its arithmetic in the order of the numpy code it replaced, so the frames stay the same to
# the bit (tests/sim/test_fish.py keeps that numpy code as the reference).


@jit
def _body_frame_midline(a_cos, a_sin, bend, mode_cos, mode_sin, bend_shape, ds, u_out):
    """:meth:`FishModel.body_frame_midline`'s curve: lateral y = a_cos f + a_sin g - bend (s - S_REF)^2 on
    the samples, x from the inextensible body (dx = sqrt(1 - y'^2)), resampled evenly by arc length."""
    n = mode_cos.size
    y = (a_cos * mode_cos + a_sin * mode_sin) - bend * bend_shape
    half = 0.5 / ds
    dx = np.empty(n)
    for k in range(n):
        if k == 0:
            d = (y[1] - y[0]) / ds
        elif k == n - 1:
            d = (y[n - 1] - y[n - 2]) / ds
        else:
            d = (y[k + 1] - y[k - 1]) * half
        dx[k] = math.sqrt(min(max(1.0 - d * d, 0.05), 1.0))
    x = np.empty(n)
    arc = np.empty(n)
    x[0] = 0.0
    arc[0] = 0.0
    step = 0.5 * ds
    for k in range(1, n):
        x[k] = x[k - 1] + (dx[k] + dx[k - 1]) * step
        arc[k] = arc[k - 1] + math.hypot(x[k] - x[k - 1], y[k] - y[k - 1])
    m = u_out.size
    out = np.empty((m, 2))
    total = arc[n - 1]
    j = 0
    for k in range(m):
        # np.interp: the node's value on a node, else slope * (t - arc[j]) + value[j]
        t = u_out[k] * total
        if t >= total:
            out[k, 0] = x[n - 1]
            out[k, 1] = y[n - 1]
            continue
        while arc[j + 1] <= t:
            j += 1
        if arc[j] == t:
            out[k, 0] = x[j]
            out[k, 1] = y[j]
        else:
            h = arc[j + 1] - arc[j]
            out[k, 0] = (x[j + 1] - x[j]) / h * (t - arc[j]) + x[j]
            out[k, 1] = (y[j + 1] - y[j]) / h * (t - arc[j]) + y[j]
    return out


@jit
def _shape_points(mid, wi, ww, nb, nc, hb, hc, scales, hw_fin, fa, fb, cos0, sin0, cos1, sin1, ea, eb, eo,
                  circle12, circle14):
    """Every polygon of :meth:`FishModel.shapes` as consecutive rows: a ring (outline at each shading
    scale: left side snout to peduncle, right side back, the snout tip once), the caudal fin (upper edge
    out, lower edge back), the pectoral fins (left, right: sweep cosine and side-signed sine) and the eyes.

    The outline and fin points sit at fractions of the midline (``wi``, ``ww``: body, caudal, then the fin
    base at s = 0.2 and the eyes at s = 0.075), offset along the interpolated unit normal."""
    k_mid = mid.shape[0]
    ns = wi.size
    p = np.empty((ns, 2))
    t = np.empty((ns, 2))
    nrm = np.empty((ns, 2))
    for u in range(ns):
        i = wi[u]
        w = ww[u, 0]
        w1 = 1.0 - w
        for c in range(2):
            p[u, c] = mid[i, c] * w1 + mid[i + 1, c] * w
            ta = mid[1, c] - mid[0, c] if i == 0 else mid[i + 1, c] - mid[i - 1, c]
            i1 = i + 1
            tb = mid[k_mid - 1, c] - mid[k_mid - 2, c] if i1 == k_mid - 1 else mid[i1 + 1, c] - mid[i1 - 1, c]
            t[u, c] = ta * w1 + tb * w
        norm = math.hypot(t[u, 0], t[u, 1])
        t[u, 0] /= norm
        t[u, 1] /= norm
        nrm[u, 0] = -t[u, 1]
        nrm[u, 1] = t[u, 0]
    nr = 2 * nb - 1
    n12, n14 = circle12.shape[0], circle14.shape[0]
    out = np.empty((scales.size * nr + 2 * nc + 2 * n12 + 2 * n14, 2))
    r = 0
    for sc in range(scales.size):
        for k in range(nb):
            for c in range(2):
                out[r + k, c] = p[k, c] + nrm[k, c] * (hb[k] * scales[sc])
        for k in range(1, nb):
            for c in range(2):
                out[r + nr - k, c] = p[k, c] - nrm[k, c] * (hb[k] * scales[sc])
        r += nr
    for k in range(nc):
        for c in range(2):
            off = nrm[nb + k, c] * hc[k]
            out[r + k, c] = p[nb + k, c] + off
            out[r + 2 * nc - 1 - k, c] = p[nb + k, c] - off
    r += 2 * nc
    f = nb + nc
    for side in range(2):
        sgn = 1.0 if side == 0 else -1.0
        cs = cos0 if side == 0 else cos1
        sn = sin0 if side == 0 else sin1
        d0 = cs * t[f, 0] + sn * nrm[f, 0]
        d1 = cs * t[f, 1] + sn * nrm[f, 1]
        q0, q1 = -d1, d0
        base = sgn * hw_fin
        c0 = (p[f, 0] + base * nrm[f, 0]) + fa * d0
        c1 = (p[f, 1] + base * nrm[f, 1]) + fa * d1
        for k in range(n12):
            a = circle12[k, 0] * fa
            b = circle12[k, 1] * fb
            out[r + k, 0] = (c0 + a * d0) + b * q0
            out[r + k, 1] = (c1 + a * d1) + b * q1
        r += n12
    e = ns - 1
    for side in range(2):
        for k in range(n14):
            a = circle14[k, 0] * ea
            b = circle14[k, 1] * eb
            for c in range(2):
                centre = p[e, c] + eo * nrm[e, c] if side == 0 else p[e, c] - eo * nrm[e, c]
                out[r + k, c] = centre + (a * t[e, c] + b * nrm[e, c])
        r += n14
    return out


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
