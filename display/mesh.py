"""The fish model: a 3-D mesh from a side-view and a top-view profile, fins as thin surfaces.

The rest pose lives in the *model frame*, in millimetres: ``x`` along the body axis from the snout
(0) to the tail tip (L, the caudal fin's trailing edge on the axis), ``y`` up (dorsal), ``z`` lateral,
with ``z = x × y`` (right-handed). The bones lie along ``+x`` at the joints of the ``[fish]`` chain.

Profiles are given in body lengths: at stations ``s`` from the snout to the caudal peduncle, the back's
height above the axis (``top``), the belly's depth below it (``bottom``) and the half-width (``width``),
either as lists in ``[display]`` or measured from two silhouette images. Cross-sections are
superellipses through those four extremes. Fins (caudal, dorsal, anal and two pectorals) are single
thin surfaces, lit from both sides.

Texture coordinates are a planar side projection: ``u = x / L`` (0 at the snout, 1 at the tail tip),
``v`` from the lowest to the highest point of the fish's side outline, fins included
(:meth:`FishShape.texture_box`). A texture is a side-view image of the fish cropped to that box, snout
at the left edge; the far side of the fish shows its mirror image, as a real fish does.

Over 400 lines because the shape, the body rings and the fins are one mesh builder: each step reads the
profiles and stations the previous one made.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

from rig import body
from rig.errors import VfishError

#: fin kinds in the vertex attribute ``fin``
BODY, MEDIAN_FIN, PECTORAL_FIN = 0.0, 1.0, 2.0


class ProfileError(VfishError):
    """A silhouette image cannot be read or holds no fish; the message names the file."""


def _sgnpow(v, p):
    return np.sign(v) * np.abs(v) ** p


# --------------------------------------------------------------------------------------------
# silhouettes


def _read_mask(path, mirror: bool = False) -> np.ndarray:
    """Fish pixels of a silhouette image: opaque pixels if it has transparency, else dark pixels."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise ProfileError(f"{p}: no such silhouette image file")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ProfileError(f"{p}: cannot read the silhouette image")
    if img.ndim == 3 and img.shape[2] == 4 and int(img[..., 3].min()) < 255:
        mask = img[..., 3] >= 128
    else:
        grey = img if img.ndim == 2 else cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
        if grey.dtype != np.uint8:
            grey = (grey.astype(float) / float(np.iinfo(grey.dtype).max) * 255).astype(np.uint8)
        mask = grey < 128
    if mirror:
        mask = mask[:, ::-1]
    cols = np.flatnonzero(mask.any(axis=0))
    if cols.size < 8:
        raise ProfileError(f"{p}: no fish in the silhouette (expected dark pixels on light, or opaque on transparent)")
    return mask[:, cols[0] : cols[-1] + 1]


def silhouette_extents(path, n: int = 24, mirror: bool = False):
    """Upper and lower outline of a silhouette, measured from the snout's row.

    Parameters
    ----------
    path : str or Path
        Image of the body without fins, snout at the left, in image coordinates (row 0 at the top).
    n : int
        Number of evenly spaced stations from the snout column to the last fish column.
    mirror : bool
        The snout is at the right instead: mirror the image first.

    Returns
    -------
    above, below : ndarray, shape (n,)
        Height of the upper outline above, and of the lower outline below, the snout's row, in units of
        the silhouette's length (its first to last fish column); 0 where a column is empty.
    """
    mask = _read_mask(path, mirror)
    h, w = mask.shape
    rows = np.arange(h, dtype=float)
    has = mask.any(axis=0)
    top = np.where(has, np.argmax(mask, axis=0), np.nan).astype(float)
    bottom = np.where(has, h - 1 - np.argmax(mask[::-1], axis=0), np.nan).astype(float)
    axis_row = float(np.mean(rows[mask[:, 0]])) if mask[:, 0].any() else 0.5 * (top[0] + bottom[0])
    length = max(w - 1, 1)
    x = np.linspace(0, w - 1, n)
    cols = np.arange(w)
    good = np.isfinite(top)
    above = np.clip((axis_row - np.interp(x, cols[good], top[good]) + 0.5) / length, 0.0, None)
    below = np.clip((np.interp(x, cols[good], bottom[good]) + 0.5 - axis_row) / length, 0.0, None)
    above[0] = below[0] = 0.0
    return above, below


# --------------------------------------------------------------------------------------------
# the shape


@dataclass(frozen=True)
class FishShape:
    """The fish's outline in body lengths: body profile and fin outlines.

    Build it with :meth:`from_config`. All methods take body positions ``s`` (body lengths from the
    snout, array-like) and return body lengths; heights are measured up from the body axis.
    """

    stations: np.ndarray
    top: np.ndarray
    bottom: np.ndarray
    width: np.ndarray
    exponent: float = 2.4
    caudal_height: float = 0.15
    dorsal: tuple = (0.30, 0.64, 0.11)
    anal: tuple = (0.50, 0.64, 0.07)
    pectoral: tuple = (0.24, 0.12, 0.055)

    @classmethod
    def from_config(cls, config) -> "FishShape":
        """The shape of a :class:`display.config.DisplayConfig` (profile lists or silhouette images)."""
        stations = np.asarray(config.stations, dtype=float)
        top = np.asarray(config.profile_top, dtype=float)
        bottom = np.asarray(config.profile_bottom, dtype=float)
        width = np.asarray(config.profile_width, dtype=float)
        peduncle = float(stations[-1])
        if config.side_silhouette or config.top_silhouette:
            n = 24
            new_stations = np.linspace(0.0, peduncle, n)
            top = np.interp(new_stations, stations, top)
            bottom = np.interp(new_stations, stations, bottom)
            width = np.interp(new_stations, stations, width)
            stations = new_stations
            mirror = config.snout_side == "right"
            if config.side_silhouette:
                above, below = silhouette_extents(config.side_silhouette, n, mirror)
                top, bottom = above * peduncle, below * peduncle
            if config.top_silhouette:
                left, right = silhouette_extents(config.top_silhouette, n, mirror)
                width = 0.5 * (left + right) * peduncle
        return cls(
            stations=stations,
            top=top,
            bottom=bottom,
            width=width,
            exponent=float(config.section_exponent),
            caudal_height=float(config.caudal_height),
            dorsal=(float(config.dorsal_start), float(config.dorsal_end), float(config.dorsal_height)),
            anal=(float(config.anal_start), float(config.anal_end), float(config.anal_height)),
            pectoral=(float(config.pectoral_at), float(config.pectoral_length), float(config.pectoral_width)),
        )

    @property
    def peduncle(self) -> float:
        """Where the body ends and the caudal fin begins (body lengths)."""
        return float(self.stations[-1])

    def body(self, s):
        """Back height, belly depth and half-width of the body at ``s`` (0 outside the body)."""
        s = np.asarray(s, dtype=float)
        inside = (s >= 0) & (s <= self.peduncle)
        out = []
        for values in (self.top, self.bottom, self.width):
            f = PchipInterpolator(self.stations, values, extrapolate=False)
            out.append(np.where(inside, np.nan_to_num(f(np.clip(s, 0, self.peduncle))), 0.0))
        return tuple(out)

    def caudal_half(self, s):
        """Half-height of the caudal fin at ``s`` (a rounded fan from the peduncle to the tail tip at 1)."""
        s = np.asarray(s, dtype=float)
        s0 = self.peduncle - 0.02
        top, bottom, _ = self.body(np.array([self.peduncle]))
        base = 0.5 * float(top[0] + bottom[0])
        H = max(self.caudal_height, base)
        sm = 1.0 - min(0.45 * (1.0 - s0), 1.2 * H)
        t = np.clip((s - s0) / max(sm - s0, 1e-9), 0.0, 1.0)
        fan = base + (H - base) * np.sin(0.5 * np.pi * t) ** 1.4
        cap = H * np.sqrt(np.clip(1.0 - ((s - sm) / (1.0 - sm)) ** 2, 0.0, 1.0))
        half = np.where(s <= sm, fan, cap)
        return np.where((s >= s0) & (s <= 1.0), half, 0.0)

    def dorsal_fin(self, s):
        """(base, height) of the dorsal fin at ``s``: base on the back, height above it."""
        start, end, height = self.dorsal
        return self._median_fin(s, start, end, height, self.body(s)[0], rising=0.45)

    def anal_fin(self, s):
        """(base, depth) of the anal fin at ``s``: base on the belly, depth below it."""
        start, end, height = self.anal
        return self._median_fin(s, start, end, height, self.body(s)[1], rising=-0.3)

    @staticmethod
    def _median_fin(s, start, end, height, base, rising):
        s = np.asarray(s, dtype=float)
        t = np.clip((s - start) / (end - start), 0.0, 1.0)
        h = height * (1.0 - 0.5 * rising + rising * t) * np.sin(np.pi * t) ** 0.55
        inside = (s >= start) & (s <= end)
        return np.where(inside, base, 0.0), np.where(inside, h, 0.0)

    def texture_box(self):
        """(lowest, highest) point of the side outline, fins included, in body lengths from the axis."""
        s = np.linspace(0.0, 1.0, 2001)
        top, bottom, _ = self.body(s)
        db, dh = self.dorsal_fin(s)
        ab, ah = self.anal_fin(s)
        c = self.caudal_half(s)
        hi = max(float(np.max(top)), float(np.max(db + dh)), float(np.max(c)))
        lo = -max(float(np.max(bottom)), float(np.max(ab + ah)), float(np.max(c)))
        margin = 0.01
        return lo - margin, hi + margin


# --------------------------------------------------------------------------------------------
# the mesh


@dataclass(frozen=True)
class FishMesh:
    """A skinned fish mesh in the model frame (mm; see the module docstring).

    Attributes
    ----------
    positions : ndarray, shape (V, 3), float32
        Rest positions (mm), x from the snout (0) to the tail tip (L).
    normals : ndarray, shape (V, 3), float32
        Unit normals (outward on the body; either side on fins).
    uvs : ndarray, shape (V, 2), float32
        Texture coordinates (planar side projection).
    bone_ids : ndarray, shape (V, 4), int32
        The four bones that move each vertex.
    weights : ndarray, shape (V, 4), float32
        Their weights, summing to 1, at least two non-zero.
    fin : ndarray, shape (V,), float32
        :data:`BODY`, :data:`MEDIAN_FIN` or :data:`PECTORAL_FIN`.
    axial : ndarray, shape (V,), float64
        The body position (body lengths) whose bones move the vertex.
    indices : ndarray, shape (T, 3), uint32
        Triangles.
    length_mm : float
    """

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    bone_ids: np.ndarray
    weights: np.ndarray
    fin: np.ndarray
    axial: np.ndarray
    indices: np.ndarray
    length_mm: float

    @property
    def n_vertices(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.indices.shape[0])


def _grid_indices(rows: int, cols: int, offset: int, wrap: bool = False) -> np.ndarray:
    """Two triangles per cell of a rows x cols vertex grid (row-major), optionally wrapping columns."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols if wrap else cols - 1), indexing="ij")
    c1 = (c + 1) % cols
    a = r * cols + c
    b = r * cols + c1
    d = (r + 1) * cols + c
    e = (r + 1) * cols + c1
    tris = np.concatenate([np.stack([a, d, b], -1), np.stack([b, d, e], -1)], axis=0).reshape(-1, 3)
    return tris + offset


def vertex_normals(positions, indices) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh, shape (V, 3), unit length (z where undefined)."""
    p = np.asarray(positions, dtype=float)
    tri = np.asarray(indices)
    face = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, tri[:, k], face)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(norm > 1e-12, n / np.maximum(norm, 1e-300), np.array([0.0, 0.0, 1.0]))
    return out


def _body_rings(shape: FishShape, rings: int, around: int):
    t = np.linspace(0.0, 1.0, rings)
    s = shape.peduncle * (0.45 * t + 0.55 * (1.0 - np.cos(0.5 * np.pi * t)))
    top, bottom, width = shape.body(s)
    # a wedge behind the peduncle closes the tube where the caudal fin begins
    s = np.append(s, shape.peduncle + 0.025)
    top = np.append(top, 0.8 * top[-1])
    bottom = np.append(bottom, 0.8 * bottom[-1])
    width = np.append(width, 0.0)
    phi = 2.0 * np.pi * np.arange(around) / around
    p = 2.0 / shape.exponent
    lat = _sgnpow(np.cos(phi), p)
    up = _sgnpow(np.sin(phi), p)
    y = np.where(up[None, :] >= 0, top[:, None], bottom[:, None]) * up[None, :]
    z = width[:, None] * lat[None, :]
    x = np.broadcast_to(s[:, None], y.shape)
    pts = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    # ring 0 is the snout tip: collapse it to one point so the fan is closed
    pts[:around] = [0.0, 0.0, 0.0]
    tris = _grid_indices(len(s), around, 0, wrap=True)
    # winding: normals outward
    return pts, tris, np.full(len(pts), BODY), pts[:, 0].copy()


def _median_fin_grid(s_values, lower, upper, rows):
    r = np.linspace(0.0, 1.0, rows)
    y = lower[None, :] + (upper - lower)[None, :] * r[:, None]
    x = np.broadcast_to(s_values[None, :], y.shape)
    pts = np.stack([x, y, np.zeros_like(y)], axis=-1).reshape(-1, 3)
    tris = _grid_indices(rows, len(s_values), 0)
    return pts, tris


def _fins(shape: FishShape, segments: int):
    parts = []
    inset = 0.012
    # caudal: from inside the peduncle to the tail tip, centred on the axis
    s0 = shape.peduncle - 0.02
    s = s0 + (1.0 - s0) * np.linspace(0.0, 1.0, segments + 1)
    half = shape.caudal_half(s)
    half[-1] = 0.0
    pts, tris = _median_fin_grid(s, -half, half, 9)
    parts.append((pts, tris, MEDIAN_FIN, pts[:, 0].copy()))
    # dorsal and anal
    for fin, sign in ((shape.dorsal_fin, 1.0), (shape.anal_fin, -1.0)):
        start, end = (shape.dorsal if sign > 0 else shape.anal)[:2]
        s = np.linspace(start, end, segments + 1)
        base, h = fin(s)
        base = np.maximum(base - inset, 0.0)
        lo, hi = sign * base, sign * (base + h)
        if sign < 0:
            lo, hi = hi, lo
        pts, tris = _median_fin_grid(s, lo, hi, 5)
        parts.append((pts, tris, MEDIAN_FIN, pts[:, 0].copy()))
    # pectorals: paddles from the flank, swept back, out and down
    at, length, width = shape.pectoral
    if length > 0 and width > 0:
        top, bottom, half_w = (float(v[0]) for v in shape.body(np.array([at])))
        n_len = max(segments // 3, 3)
        t = np.linspace(0.0, 1.0, n_len + 1)
        r = np.linspace(-1.0, 1.0, 5)
        for side in (1.0, -1.0):
            root = np.array([at, -0.25 * bottom, side * 0.8 * half_w])
            d = np.array([1.0, -0.35, side * 0.55])
            d /= np.linalg.norm(d)
            e = np.array([0.25, 1.0, 0.0])
            e -= d * (e @ d)
            e /= np.linalg.norm(e)
            half_width = 0.5 * width * (1.0 + 0.5 * t) * np.sqrt(np.clip(1.0 - t**3, 0.0, 1.0))
            half_width[-1] = 0.0
            pts = root + (length * t)[None, :, None] * d + (r[:, None] * half_width[None, :])[..., None] * e
            pts = pts.reshape(-1, 3)
            tris = _grid_indices(len(r), len(t), 0)
            parts.append((pts, tris, PECTORAL_FIN, np.full(len(pts), at)))
    return parts


def build_mesh(config, fish) -> FishMesh:
    """Build the skinned fish mesh of a display config for the ``[fish]`` bone chain.

    Parameters
    ----------
    config : display.config.DisplayConfig
        Profiles, fins, mesh resolution (``rings``, ``around``, ``fin_segments``), ``skin_sigma``.
    fish : rig.config.FishConfig
        Body length (mm) and the N bone fractions.

    Returns
    -------
    FishMesh
    """
    from display.skinning import skin_weights

    shape = FishShape.from_config(config)
    length = float(fish.length_mm)
    if not length > 0:
        raise ValueError(f"fish.length_mm must be positive, got {fish.length_mm}")
    parts = [_body_rings(shape, int(config.rings), int(config.around))]
    parts += _fins(shape, int(config.fin_segments))
    positions, indices, kinds, axial, normals = [], [], [], [], []
    offset = 0
    for pts, tris, kind, ax in parts:
        positions.append(pts)
        indices.append(tris + offset)
        kinds.append(np.full(len(pts), kind))
        axial.append(ax)
        normals.append(vertex_normals(pts, tris))
        offset += len(pts)
    pos = np.concatenate(positions)
    tri = np.concatenate(indices)
    kind = np.concatenate(kinds)
    ax = np.clip(np.concatenate(axial), 0.0, 1.0)
    nrm = np.concatenate(normals)
    lo, hi = shape.texture_box()
    uv = np.stack([pos[:, 0], (pos[:, 1] - lo) / (hi - lo)], axis=-1)
    bone_ids, weights = skin_weights(ax, fish.fractions, sigma=float(config.skin_sigma))
    return FishMesh(
        positions=(pos * length).astype(np.float32),
        normals=nrm.astype(np.float32),
        uvs=uv.astype(np.float32),
        bone_ids=bone_ids,
        weights=weights,
        fin=kind.astype(np.float32),
        axial=ax,
        indices=tri.astype(np.uint32),
        length_mm=length,
    )


def joint_positions_rest(fish) -> np.ndarray:
    """Rest positions of the N+1 joints in the model frame (mm), shape (N+1, 3), along +x."""
    jf = body.joint_fractions(fish.fractions)
    return np.stack([jf * float(fish.length_mm), np.zeros_like(jf), np.zeros_like(jf)], axis=-1)
