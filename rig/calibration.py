"""The rig's calibration: camera pixels to tank millimetres, and where each display stands.

One file, ``calibration.toml`` (``[rig] calibration`` names it), written by ``vfish calibrate`` and
copied into every session; the sim writes its own exact one (:func:`sim_calibration`). Its keys, and
nothing else, hold the rig's millimetres (ARCHITECTURE.md, Files):

- ``[camera] homography``: 3x3, row-major, undistorted image pixels -> tank mm; ``camera_matrix`` (3x3)
  and ``dist_coeffs`` (OpenCV's k1 k2 p1 p2 k3; zeros unless calibrated from several views of a board);
  ``reprojection_mm``: the calibration's RMS error on the tank floor (mm).
- ``[tank] width_mm, height_mm``: the tank floor, from its origin corner.
- ``[display.NAME] wall`` (``top``, ``bottom``, ``left`` or ``right`` in image terms), ``offset_mm``
  (along that wall, from the wall's end nearer the tank origin to the screen centre), ``width_mm``,
  ``height_mm`` (the visible picture).

Conventions: image pixels x right, y down, (0, 0) the centre of the top-left pixel. Tank mm keep the
image's axes and handedness (x right, y toward the image bottom), origin at a tank corner. A display's
glass runs along its wall; its +x is to the right as the live fish in the tank sees the screen, so for
the top wall the display's +x is tank +x, for the bottom wall tank -x, for the left wall tank -y and
for the right wall tank +y (:meth:`Calibration.glass`).

One module, a little over 400 lines: the file's keys, their checks and the maps through them are one
contract, which every node that works in millimetres reads.

A little over 400 lines: the file's format, its checks and the mappings it holds are one contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import VfishError
from rig.tomlfile import read_toml

WALLS = ("top", "bottom", "left", "right")
#: what to run when there is no calibration
HOW_TO = "run `vfish calibrate camera` and `vfish calibrate display NAME` first"


class CalibrationError(VfishError, ValueError):
    """A calibration file is missing or wrong; the message names the file, the key and what was expected."""


@dataclass(frozen=True)
class DisplayPlacement:
    """Where one monitor stands: the tank wall it faces and its visible picture (mm)."""

    wall: str
    offset_mm: float
    width_mm: float
    height_mm: float

    def __post_init__(self):
        if self.wall not in WALLS:
            raise ValueError(f"wall: expected one of {', '.join(WALLS)}, got {self.wall!r}")
        for key in ("width_mm", "height_mm"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{key}: expected a positive number of mm, got {v!r}")
        if not math.isfinite(self.offset_mm):
            raise ValueError(f"offset_mm: expected a number of mm, got {self.offset_mm!r}")


@dataclass(frozen=True)
class Calibration:
    """Camera pixels <-> tank mm, the tank's size and the displays' places (see the module docstring).

    Attributes
    ----------
    homography : ndarray (3, 3)
        Undistorted image px -> tank mm.
    camera_matrix : ndarray (3, 3)
    dist_coeffs : ndarray (5,)
    reprojection_mm : float
    tank_mm : tuple (width, height)
    displays : dict name -> DisplayPlacement
    """

    homography: np.ndarray
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    reprojection_mm: float
    tank_mm: tuple
    displays: dict = field(default_factory=dict)

    def __post_init__(self):
        h = np.asarray(self.homography, dtype=float)
        k = np.asarray(self.camera_matrix, dtype=float)
        d = np.asarray(self.dist_coeffs, dtype=float).ravel()
        if h.shape != (3, 3) or not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-300:
            raise ValueError("homography: expected 3 rows of 3 finite numbers, invertible")
        if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError("camera_matrix: expected 3 rows of 3 finite numbers with positive focal lengths")
        if d.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise ValueError(f"dist_coeffs: expected 4, 5, 8, 12 or 14 finite numbers, got {d.size}")
        if not (math.isfinite(self.reprojection_mm) and self.reprojection_mm >= 0):
            raise ValueError(f"reprojection_mm: expected a number >= 0, got {self.reprojection_mm!r}")
        w, hh = (float(v) for v in self.tank_mm)
        if not (w > 0 and hh > 0 and math.isfinite(w) and math.isfinite(hh)):
            raise ValueError(f"tank: expected positive width_mm and height_mm, got {w!r}, {hh!r}")
        object.__setattr__(self, "homography", h)
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d)
        object.__setattr__(self, "tank_mm", (w, hh))
        object.__setattr__(self, "displays", dict(self.displays))

    @property
    def distorted(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0))

    # -- camera <-> tank ---------------------------------------------------------------------
    def undistort_px(self, xy) -> np.ndarray:
        """Image px (..., 2) as filmed -> where they would be without lens distortion (..., 2)."""
        p = np.asarray(xy, dtype=float)
        if not self.distorted:
            return p.copy()
        import cv2

        flat = p.reshape(-1, 1, 2)
        out = cv2.undistortPoints(flat, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix)
        return out.reshape(p.shape)

    def distort_px(self, xy) -> np.ndarray:
        """Undistorted image px (..., 2) -> where the lens puts them (..., 2)."""
        p = np.asarray(xy, dtype=float)
        if not self.distorted:
            return p.copy()
        import cv2

        flat = p.reshape(-1, 2)
        norm = np.c_[flat, np.ones(len(flat))] @ np.linalg.inv(self.camera_matrix).T
        out, _ = cv2.projectPoints(norm.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs)
        return out.reshape(p.shape)

    def px_to_mm(self, xy) -> np.ndarray:
        """Image px (..., 2), as filmed -> tank mm (..., 2), through the lens distortion and the homography."""
        return _apply(self.homography, self.undistort_px(xy))

    def mm_to_px(self, xy_mm) -> np.ndarray:
        """Tank mm (..., 2) -> image px (..., 2), as filmed (with the lens distortion)."""
        return self.distort_px(_apply(np.linalg.inv(self.homography), np.asarray(xy_mm, dtype=float)))

    def mm_per_px_at(self, xy) -> float:
        """The scale (tank mm per image px, the mean of both axes) around an image point."""
        p = np.asarray(xy, dtype=float)
        q = self.px_to_mm(np.stack([p, p + (1.0, 0.0), p + (0.0, 1.0)]))
        return float(0.5 * (np.linalg.norm(q[1] - q[0]) + np.linalg.norm(q[2] - q[0])))

    # -- displays ----------------------------------------------------------------------------
    def display(self, name: str) -> DisplayPlacement:
        """The placement of display ``name``; a :class:`CalibrationError` naming the command when absent."""
        if name not in self.displays:
            raise CalibrationError(f"calibration: no [display.{name}] (known: {', '.join(self.displays) or 'none'}): "
                                   f"run `vfish calibrate display {name}`")
        return self.displays[name]

    def glass(self, name: str) -> tuple[np.ndarray, float]:
        """Display ``name``'s glass in the tank: the tank point (mm) in front of its screen centre and the
        tank direction (rad, atan2 in tank axes) of the display's +x. The tank lies on the side
        ``(-sin a, cos a)`` of the glass."""
        d = self.display(name)
        w, h = self.tank_mm
        return {
            "top": (np.array([d.offset_mm, 0.0]), 0.0),
            "bottom": (np.array([d.offset_mm, h]), math.pi),
            "left": (np.array([0.0, d.offset_mm]), -math.pi / 2),
            "right": (np.array([w, d.offset_mm]), math.pi / 2),
        }[d.wall]

    def with_display(self, name: str, placement: DisplayPlacement) -> "Calibration":
        return Calibration(self.homography, self.camera_matrix, self.dist_coeffs, self.reprojection_mm, self.tank_mm,
                           {**self.displays, name: placement})

    # -- file --------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The calibration as ``calibration.toml`` text (the keys of the module docstring)."""

        def num(v):
            return repr(float(v))

        def matrix(m):
            return "[\n" + "".join(f"    [{', '.join(num(v) for v in row)}],\n" for row in m) + "]"

        lines = ["# vfish calibration: camera pixels -> tank mm, and where each display stands", "",
                 "[camera]", f"homography = {matrix(self.homography)}", f"camera_matrix = {matrix(self.camera_matrix)}",
                 f"dist_coeffs = [{', '.join(num(v) for v in self.dist_coeffs)}]", f"reprojection_mm = {num(self.reprojection_mm)}",
                 "", "[tank]", f"width_mm = {num(self.tank_mm[0])}", f"height_mm = {num(self.tank_mm[1])}"]
        for name, d in self.displays.items():
            lines += ["", f"[display.{_toml_key(name)}]", f'wall = "{d.wall}"', f"offset_mm = {num(d.offset_mm)}",
                      f"width_mm = {num(d.width_mm)}", f"height_mm = {num(d.height_mm)}"]
        return "\n".join(lines) + "\n"


def _toml_key(name: str) -> str:
    return name if name.replace("_", "").replace("-", "").isalnum() and name.isascii() else '"' + name + '"'


def _apply(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The projective map ``h`` on points (..., 2)."""
    flat = xy.reshape(-1, 2)
    q = np.c_[flat, np.ones(len(flat))] @ h.T
    return (q[:, :2] / q[:, 2:3]).reshape(xy.shape)


_SECTIONS = {"camera": ("homography", "camera_matrix", "dist_coeffs", "reprojection_mm"), "tank": ("width_mm", "height_mm")}
_DISPLAY_KEYS = ("wall", "offset_mm", "width_mm", "height_mm")


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CalibrationError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _matrix(value, where):
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) and len(r) == 3 for r in value)):
        raise CalibrationError(f"{where}: expected 3 rows of 3 numbers")
    return np.array([[_number(v, where) for v in row] for row in value])


def parse_calibration(tables: dict, source: str = "calibration.toml") -> Calibration:
    """Validate the tables of a ``calibration.toml`` (as :mod:`tomllib` reads them) and build the
    :class:`Calibration`; a :class:`CalibrationError` names the file, the key and what was expected."""
    for name, table in tables.items():
        if name not in (*_SECTIONS, "display"):
            raise CalibrationError(f"{source}: [{name}]: unknown section (known: camera, tank, display.NAME)")
        if not isinstance(table, dict):
            raise CalibrationError(f"{source}: {name}: expected a table")
    for name, keys in _SECTIONS.items():
        table = tables.get(name)
        if table is None:
            raise CalibrationError(f"{source}: no [{name}] section: {HOW_TO}")
        for key in table:
            if key not in keys:
                raise CalibrationError(f"{source}: [{name}] {key}: unknown key (known keys: {', '.join(keys)})")
        for key in keys:
            if key not in table:
                raise CalibrationError(f"{source}: [{name}] {key}: missing")
    cam, tank = tables["camera"], tables["tank"]
    dist = cam["dist_coeffs"]
    if not isinstance(dist, list):
        raise CalibrationError(f"{source}: [camera] dist_coeffs: expected a list of numbers")
    displays = {}
    for name, table in tables.get("display", {}).items():
        where = f"{source}: [display.{name}]"
        if not isinstance(table, dict):
            raise CalibrationError(f"{where}: expected a table")
        for key in table:
            if key not in _DISPLAY_KEYS:
                raise CalibrationError(f"{where} {key}: unknown key (known keys: {', '.join(_DISPLAY_KEYS)})")
        for key in _DISPLAY_KEYS:
            if key not in table:
                raise CalibrationError(f"{where} {key}: missing (`vfish calibrate display {name}` writes it)")
        if table["wall"] not in WALLS:
            raise CalibrationError(f"{where} wall: expected one of {', '.join(WALLS)}, got {table['wall']!r}")
        values = {k: _number(table[k], f"{where} {k}") for k in _DISPLAY_KEYS[1:]}
        try:
            displays[name] = DisplayPlacement(table["wall"], **values)
        except ValueError as exc:
            raise CalibrationError(f"{where} {exc}") from None
    try:
        return Calibration(
            _matrix(cam["homography"], f"{source}: [camera] homography"),
            _matrix(cam["camera_matrix"], f"{source}: [camera] camera_matrix"),
            np.array([_number(v, f"{source}: [camera] dist_coeffs") for v in dist]),
            _number(cam["reprojection_mm"], f"{source}: [camera] reprojection_mm"),
            (_number(tank["width_mm"], f"{source}: [tank] width_mm"), _number(tank["height_mm"], f"{source}: [tank] height_mm")),
            displays,
        )
    except ValueError as exc:
        if isinstance(exc, CalibrationError):
            raise
        raise CalibrationError(f"{source}: [{'tank' if str(exc).startswith('tank') else 'camera'}] {exc}") from None


def load_calibration(path) -> Calibration:
    """Read and validate ``calibration.toml``.

    Raises
    ------
    CalibrationError
        No such file (the message names ``vfish calibrate``), not TOML, or a key missing or wrong.
    """
    return parse_calibration(read_toml(path, CalibrationError, f"no calibration: {HOW_TO}"), str(path))


def save_calibration(cal: Calibration, path) -> None:
    """Write ``cal`` to ``path`` (atomically: a temporary file beside it, renamed)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(cal.to_toml(), encoding="utf-8")
    tmp.replace(path)


def from_homography(h, tank_mm, reprojection_mm: float, image_size, displays=None, camera_matrix=None, dist_coeffs=None) -> Calibration:
    """A calibration from a homography (image px -> tank mm); without a lens model the camera matrix is a
    nominal pinhole at the image centre (focal length the image width) and the distortion zero."""
    w, h_px = image_size
    k = camera_matrix if camera_matrix is not None else np.array([[w, 0.0, (w - 1) / 2], [0.0, w, (h_px - 1) / 2], [0.0, 0.0, 1.0]])
    d = dist_coeffs if dist_coeffs is not None else np.zeros(5)
    return Calibration(np.asarray(h, dtype=float), k, d, float(reprojection_mm), tuple(tank_mm), displays or {})


def homography_from_points(px, mm) -> tuple[np.ndarray, float]:
    """The homography image px -> tank mm from >= 4 matching points, and its RMS error on the tank (mm).

    Parameters
    ----------
    px : array (n, 2)
        Undistorted image points (x right, y down).
    mm : array (n, 2)
        The same points in tank mm.
    """
    import cv2

    px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
    mm = np.asarray(mm, dtype=np.float64).reshape(-1, 2)
    if len(px) < 4 or len(px) != len(mm):
        raise ValueError(f"expected at least 4 matching points, got {len(px)} image and {len(mm)} tank points")
    h, _ = cv2.findHomography(px, mm, 0)
    if h is None:
        raise ValueError("the points do not determine a homography (three or more on one line?)")
    err = _apply(h, px) - mm
    return h / h[2, 2], float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def from_corners(corners_px, tank_mm, image_size) -> Calibration:
    """A calibration from the tank's four inner corners in the image, in the order tank origin, +x
    corner, far corner, +y corner (top-left, top-right, bottom-right, bottom-left as filmed)."""
    w, h = (float(v) for v in tank_mm)
    hom, err = homography_from_points(corners_px, [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)])
    return from_homography(hom, (w, h), err, image_size)


def sim_calibration(width: int, height: int, tank_px, mm_per_px: float, display_names=("main",), display_px=(960, 540)) -> Calibration:
    """The sim camera's exact calibration: a pure scale from the tank's top-left corner.

    Parameters
    ----------
    width, height : int
        The sim frame (px).
    tank_px : (x0, y0, x1, y1)
        The sim tank's inner rectangle in image px.
    mm_per_px : float
        The sim's scale: ``[fish] length_mm`` over the sim fish's length in px.
    display_names : sequence of str
        One display: on the top wall; two: the left and right walls (a binary choice, the names in that
        order); more: top, bottom, left, right in turn. Each fills its wall, with the picture's aspect
        ratio of ``display_px``.
    """
    x0, y0, x1, y1 = (float(v) for v in tank_px)
    s = float(mm_per_px)
    hom = np.array([[s, 0.0, -x0 * s], [0.0, s, -y0 * s], [0.0, 0.0, 1.0]])
    tw, th = (x1 - x0) * s, (y1 - y0) * s
    walls = ["top"] if len(display_names) == 1 else ["left", "right"] if len(display_names) == 2 else ["top", "bottom", "left", "right"]
    displays = {}
    for i, name in enumerate(display_names):
        wall = walls[i % len(walls)]
        length = tw if wall in ("top", "bottom") else th
        displays[name] = DisplayPlacement(wall, length / 2, length, length * display_px[1] / display_px[0])
    return from_homography(hom, (tw, th), 0.0, (width, height), displays)


def sim_calibration_for(config) -> Calibration:
    """The sim camera's exact calibration for a rig config: its frame, tank and fish from ``[capture]``,
    ``[sim]`` and ``[fish]``, its displays from ``[rig] displays`` (the sim is reached by dotted name)."""
    import importlib

    sim_config = importlib.import_module("sim.config")
    tank_cls = importlib.import_module("sim.swim").Tank
    cap = config.capture
    length_px = sim_config.fish_length_for(cap.width, cap.height, config.sim)
    tank = tank_cls.for_frame(cap.width, cap.height, config.sim.tank_margin)
    names = list(getattr(config.rig, "displays", ["main"]))
    named = getattr(config, "named", None)
    size = (named("display", names[0]) if callable(named) else config.display).size
    return sim_calibration(cap.width, cap.height, tank.as_list(), config.fish.length_mm / length_px, names, size)


def for_config(config) -> Calibration:
    """The calibration a run of ``config`` uses: the sim's own for ``[capture] source = "sim"``, else
    ``[rig] calibration`` (a :class:`CalibrationError` naming `vfish calibrate` when it is missing)."""
    if config.capture.source == "sim":
        return sim_calibration_for(config)
    return load_calibration(config.rig.calibration)


#: the nodes that work in millimetres: a run with any of them needs a calibration
MM_NODES = ("animator", "display", "trials")


def for_run(config, nodes) -> Calibration | None:
    """The calibration a run of ``nodes`` copies into its session: :func:`for_config`, or None where the
    file is missing and no node of the run works in millimetres (a capture and tracker run)."""
    if config.capture.source != "sim" and not Path(config.rig.calibration).exists():
        if not any(n.partition(".")[0] in MM_NODES for n in nodes):
            return None
    return for_config(config)
