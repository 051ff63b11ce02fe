"""The fish's look: the shipped molly-like texture, made procedurally, and loading other fish images.

A texture is a side view of the fish cropped to its outline's box (:meth:`display.mesh.FishShape.texture_box`),
snout at the left edge, tail tip at the right, in image coordinates (row 0 at the top). Alpha, where
the image has it, marks the fish (fins are cut where it is below 0.5).

A look (:func:`check_look`, :func:`look_image`) is a named variant of what a display draws, given by a
trial's protocol: another texture, a tint of the colours, another body length.

``python -m display.texture`` rewrites the shipped ``display/assets/molly.png`` from the default profile.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path

import numpy as np

from display.mesh import FishShape
from rig.errors import VfishError

DEFAULT_TEXTURE = "molly.png"
DEFAULT_WIDTH = 1024


class TextureError(VfishError):
    """A texture or background image cannot be read; the message names the file."""


def asset_path(name: str) -> Path:
    """Path of a file shipped in ``display/assets`` (package-relative)."""
    return Path(str(resources.files("display") / "assets" / name))


def _smoothstep(a, b, x):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a, b, t):
    return a + (b - a) * t[..., None]


def make_molly_texture(shape: FishShape, width: int = DEFAULT_WIDTH, seed: int = 7) -> np.ndarray:
    """Paint a molly-like side view for a fish shape.

    Olive-grey back, silvery belly, rows of dark spots along the scale rows, a faint scale lattice,
    a bronze head with the gill cover's edge, a gold-ringed eye, spotted dorsal fin with an orange
    margin, rayed yellowish caudal fin, pale anal fin.

    Parameters
    ----------
    shape : display.mesh.FishShape
        The outline the texture must fit (the mesh's).
    width : int
        Image width in pixels (>= 64); the height follows from the outline's box.
    seed : int
        Seed of the small colour noise (``numpy.random.default_rng``), so the result is reproducible.

    Returns
    -------
    ndarray, shape (h, width, 4), uint8
        RGBA, row 0 at the top, alpha 255 on the fish and 0 around it.
    """
    if int(width) < 64:
        raise ValueError(f"width must be >= 64, got {width}")
    w = int(width)
    lo, hi = shape.texture_box()
    h = int(round(w * (hi - lo)))
    s = (np.arange(w) + 0.5) / w
    y = hi - (np.arange(h) + 0.5) / h * (hi - lo)
    S, Y = np.meshgrid(s, y)
    top, bottom, _ = (np.broadcast_to(v, S.shape) for v in shape.body(np.minimum(s, shape.peduncle)))
    end_body = shape.peduncle + 0.025
    in_body = (S <= shape.peduncle) & (Y <= np.maximum(top, 1e-9)) & (Y >= -np.maximum(bottom, 1e-9))
    # the wedge behind the peduncle keeps the peduncle's height
    ped_top, ped_bottom, _ = (float(v[0]) for v in shape.body(np.array([shape.peduncle])))
    wedge = (S > shape.peduncle) & (S <= end_body) & (Y <= 0.8 * ped_top) & (Y >= -0.8 * ped_bottom)
    in_body |= wedge
    caudal = np.broadcast_to(shape.caudal_half(s), S.shape)
    in_caudal = (np.abs(Y) <= caudal) & ~in_body
    db, dh = (np.broadcast_to(v, S.shape) for v in shape.dorsal_fin(s))
    in_dorsal = (dh > 0) & (Y >= db - 0.012) & (Y <= db + dh) & ~in_body
    ab, ah = (np.broadcast_to(v, S.shape) for v in shape.anal_fin(s))
    in_anal = (ah > 0) & (Y <= -(ab - 0.012)) & (Y >= -(ab + ah)) & ~in_body

    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, (h // 4 + 2, w // 4 + 2))
    import cv2

    noise = cv2.resize(cv2.GaussianBlur(noise, (0, 0), 1.2), (w, h), interpolation=cv2.INTER_CUBIC)

    img = np.zeros((h, w, 3))
    # --- body: back to belly
    back = np.array([0.40, 0.43, 0.36])
    belly = np.array([0.88, 0.87, 0.80])
    t = (Y + bottom) / np.maximum(top + bottom, 1e-9)
    body_col = _mix(belly, back, _smoothstep(0.25, 0.85, t))
    head = _smoothstep(0.20, 0.10, S)
    body_col = _mix(body_col, body_col * np.array([1.18, 1.05, 0.80]), 0.6 * head)
    # spots along the scale rows
    pitch = 0.021
    row = np.round(Y / pitch)
    offset = 0.5 * (row % 2)
    ds = (S / pitch - offset) - np.round(S / pitch - offset)
    dy = Y / pitch - row
    spot = np.exp(-(ds**2 + dy**2) / (2 * 0.16**2))
    spot *= _smoothstep(0.15, 0.24, S) * _smoothstep(end_body, shape.peduncle - 0.05, S)
    spot *= 0.55 + 0.45 * _smoothstep(0.15, 0.65, t)
    body_col = body_col * (1.0 - 0.55 * spot[..., None])
    # scale lattice
    lattice = np.abs(np.sin(np.pi * (S + 1.4 * Y) / 0.016)) * np.abs(np.sin(np.pi * (S - 1.4 * Y) / 0.016))
    body_col = body_col * (1.0 - 0.08 * (1.0 - lattice)[..., None] * _smoothstep(0.14, 0.2, S)[..., None])
    # gill cover edge
    gill_s = 0.165 + 0.03 * (Y / np.maximum(top + bottom, 1e-9)) ** 2 * 4
    gill = np.exp(-((S - gill_s) / 0.004) ** 2) * (np.abs(Y) < 0.7 * np.maximum(top, bottom))
    body_col = body_col * (1.0 - 0.45 * gill[..., None])
    # mouth
    mouth = np.exp(-((Y + 0.004) / 0.0025) ** 2) * _smoothstep(0.03, 0.0, S)
    body_col = body_col * (1.0 - 0.6 * mouth[..., None])
    # eye
    er = np.hypot(S - 0.062, Y - 0.022)
    iris = er < 0.022
    body_col[iris] = np.array([0.78, 0.62, 0.26])
    body_col[er < 0.0135] = np.array([0.04, 0.04, 0.05])
    body_col[np.hypot(S - 0.058, Y - 0.027) < 0.004] = np.array([0.95, 0.95, 0.92])
    body_col[(er >= 0.022) & (er < 0.0245)] *= 0.55
    img[in_body] = body_col[in_body]

    # --- dorsal fin: spotted, orange margin, rays
    fin_t = np.clip((Y - db) / np.maximum(dh, 1e-9), 0.0, 1.0)
    dorsal = np.broadcast_to(np.array([0.50, 0.50, 0.42]), (h, w, 3)).copy()
    rays = 0.5 + 0.5 * np.cos(2 * np.pi * (S - 0.35 * (Y - db)) / 0.014)
    dorsal *= 1.0 - 0.18 * rays[..., None]
    dspot = np.exp(-(((S / 0.024) % 1 - 0.5) ** 2 + (((Y - db) / 0.024) % 1 - 0.5) ** 2) / (2 * 0.13**2))
    dorsal *= 1.0 - 0.6 * dspot[..., None]
    dorsal = _mix(dorsal, np.array([0.88, 0.52, 0.16]), _smoothstep(0.72, 0.92, fin_t))
    img[in_dorsal] = dorsal[in_dorsal]

    # --- anal fin: pale, rays
    anal = np.broadcast_to(np.array([0.74, 0.71, 0.60]), (h, w, 3)).copy()
    arays = 0.5 + 0.5 * np.cos(2 * np.pi * (S + 0.3 * (Y + ab)) / 0.012)
    anal *= 1.0 - 0.15 * arays[..., None]
    img[in_anal] = anal[in_anal]

    # --- caudal fin: yellowish, rays fanning from the peduncle, spots, darker margin
    ang = np.arctan2(Y, S - (shape.peduncle - 0.06))
    caudal_col = np.broadcast_to(np.array([0.70, 0.65, 0.42]), (h, w, 3)).copy()
    crays = 0.5 + 0.5 * np.cos(ang * 46.0)
    caudal_col *= 1.0 - 0.2 * crays[..., None]
    cspot = np.exp(-(((S / 0.026) % 1 - 0.5) ** 2 + ((Y / 0.026) % 1 - 0.5) ** 2) / (2 * 0.12**2))
    caudal_col *= 1.0 - 0.45 * cspot[..., None] * _smoothstep(shape.peduncle, shape.peduncle + 0.06, S)[..., None]
    edge = _smoothstep(0.8, 1.0, np.abs(Y) / np.maximum(caudal, 1e-9)) + _smoothstep(0.975, 1.0, S)
    caudal_col *= 1.0 - 0.3 * np.clip(edge, 0, 1)[..., None]
    # the body's colours run into the fin's over the peduncle
    tail = (in_body | in_caudal) & (S > shape.peduncle - 0.05)
    k = _smoothstep(shape.peduncle - 0.05, shape.peduncle + 0.02, S)
    img[tail] = _mix(body_col, caudal_col, k)[tail]

    fish = in_body | in_caudal | in_dorsal | in_anal
    img *= 1.0 + 0.05 * noise[..., None]
    img[~fish] = np.array([0.60, 0.58, 0.48])  # fin-like colour around, so filtering leaves no dark fringe
    rgba = np.zeros((h, w, 4), dtype=np.uint8)
    rgba[..., :3] = np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
    rgba[..., 3] = np.where(fish, 255, 0).astype(np.uint8)
    return rgba


def read_image(path, what: str = "texture") -> np.ndarray:
    """Read an image file as RGBA.

    Parameters
    ----------
    path : str or Path
    what : str
        What the image is for, for the error message.

    Returns
    -------
    ndarray, shape (h, w, 4), uint8
        RGBA, row 0 at the top; alpha 255 where the file has none.

    Raises
    ------
    TextureError
        When the file cannot be read as an image.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise TextureError(f"{p}: no such {what} image file")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise TextureError(f"{p}: cannot read the {what} image")
    if img.dtype != np.uint8:
        img = (img.astype(float) / float(np.iinfo(img.dtype).max) * 255.0 + 0.5).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGBA)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGBA)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    else:
        raise TextureError(f"{p}: expected a grey, RGB or RGBA {what} image, got {img.shape[2]} channels")
    return np.ascontiguousarray(img)


def default_shape_equal(config) -> bool:
    """True when the config's outline is the one the shipped texture was painted for."""
    from display.config import DisplayConfig

    a, b = FishShape.from_config(config), FishShape.from_config(DisplayConfig())
    arrays = ("stations", "top", "bottom", "width")
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in arrays) and all(
        getattr(a, k) == getattr(b, k) for k in ("exponent", "caudal_height", "dorsal", "anal", "pectoral")
    )


def texture_for(config) -> np.ndarray:
    """The fish's texture for a display config, RGBA uint8, row 0 at the top.

    ``texture`` set: that image (mirrored when ``snout_side`` is ``right``). Empty: the shipped molly when the outline is the default one, else a
    molly painted for the configured outline, so the fins' colours stay on the fins.
    """
    if config.texture:
        img = read_image(config.texture, "texture")
        return np.ascontiguousarray(img[:, ::-1]) if config.snout_side == "right" else img
    if default_shape_equal(config):
        return read_image(asset_path(DEFAULT_TEXTURE), "shipped texture")
    return make_molly_texture(FishShape.from_config(config))


#: a look's keys and their defaults (trials.protocol.Look.spec writes them)
LOOK_DEFAULTS = {"texture": "", "snout_side": "left", "tint": [1.0, 1.0, 1.0], "length_mm": 0.0}


def check_look(spec) -> dict:
    """A look as ``control.look`` carries it, checked: ``texture`` (image path; empty: the display's
    own), ``snout_side`` (left or right), ``tint`` ([r, g, b], 0-4, times the texture's colours),
    ``length_mm`` (body length drawn; 0: ``[fish] length_mm``). Missing keys take their defaults.

    Raises
    ------
    ValueError
        Naming the key that is wrong.
    """
    if not isinstance(spec, dict):
        raise ValueError(f"expected a table of {', '.join(LOOK_DEFAULTS)}, got {spec!r}")
    extra = sorted(set(spec) - set(LOOK_DEFAULTS))
    if extra:
        raise ValueError(f"{extra[0]}: unknown key (known: {', '.join(LOOK_DEFAULTS)})")
    out = {**LOOK_DEFAULTS, **spec}
    if not isinstance(out["texture"], str):
        raise ValueError(f"texture: expected an image path, got {out['texture']!r}")
    if out["snout_side"] not in ("left", "right"):
        raise ValueError(f"snout_side: expected left or right, got {out['snout_side']!r}")
    tint = out["tint"]
    if not (isinstance(tint, (list, tuple)) and len(tint) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 4 for v in tint)):
        raise ValueError(f"tint: expected [r, g, b], each 0 to 4, got {tint!r}")
    length = out["length_mm"]
    if not (isinstance(length, (int, float)) and not isinstance(length, bool) and (length == 0 or 1 <= length <= 1000)):
        raise ValueError(f"length_mm: expected 1 to 1000 (mm), or 0 for [fish] length_mm, got {length!r}")
    return {"texture": out["texture"], "snout_side": out["snout_side"], "tint": [float(v) for v in tint], "length_mm": float(length)}


def look_image(config, spec) -> np.ndarray:
    """The texture of a look (:func:`check_look`) on a display with ``config``: the look's image
    (mirrored for ``snout_side = "right"``) or the display's own (:func:`texture_for`), its colours
    times ``tint``; RGBA uint8, row 0 at the top, alpha as it was.

    Raises
    ------
    TextureError
        When the look's image cannot be read (naming the file).
    """
    look = check_look(spec)
    if look["texture"]:
        img = read_image(look["texture"], "look's texture")
        img = np.ascontiguousarray(img[:, ::-1]) if look["snout_side"] == "right" else img
    else:
        img = texture_for(config)
    tint = np.asarray(look["tint"], dtype=float)
    if np.all(tint == 1.0):
        return img
    out = img.copy()
    out[..., :3] = np.clip(np.round(img[..., :3] * tint), 0, 255).astype(np.uint8)
    return out


def main(argv=None) -> int:
    """Rewrite the shipped texture (``python -m display.texture [OUT.png]``)."""
    import cv2

    from display.config import DisplayConfig

    argv = list(sys.argv[1:] if argv is None else argv)
    out = Path(argv[0]) if argv else asset_path(DEFAULT_TEXTURE)
    rgba = make_molly_texture(FishShape.from_config(DisplayConfig()))
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    print(f"wrote {out} ({rgba.shape[1]}x{rgba.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
