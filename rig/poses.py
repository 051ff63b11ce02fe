"""The Poses CSV: one row per frame, the output of ``vfish track`` and the truth of ``vfish synth``.

Columns (ARCHITECTURE.md): ``frame, t_s, found, confidence, head_x, head_y, tail_x, tail_y, heading_rad,
length_px, area_px, mid_x_00 .. mid_x_20, mid_y_00 .. mid_y_20, bone_rad_00 .. bone_rad_{N-1}``;
values empty where the fish was not found. Points are in image coordinates (pixels, x right, y down,
(0, 0) the centre of the top-left pixel); angles in radians.

A JSON sidecar (``poses.json`` beside ``poses.csv``) holds source, fps, frame size, N, bone lengths,
version and, for synthetic clips, every generator parameter.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.body import K_MIDLINE
from rig.errors import VfishError

SCALAR_COLUMNS = ["head_x", "head_y", "tail_x", "tail_y", "heading_rad", "length_px", "area_px"]


class PosesError(VfishError, ValueError):
    """A Poses CSV or its sidecar is malformed; the message names the file, line and column."""


def columns(n_bones: int, k: int = K_MIDLINE) -> list[str]:
    """The header row of a Poses CSV with N bones."""
    return (
        ["frame", "t_s", "found", "confidence"]
        + SCALAR_COLUMNS
        + [f"mid_x_{i:02d}" for i in range(k)]
        + [f"mid_y_{i:02d}" for i in range(k)]
        + [f"bone_rad_{i:02d}" for i in range(n_bones)]
    )


def sidecar_path(csv_path) -> Path:
    """``poses.json`` beside ``poses.csv`` (the CSV's name with a .json suffix)."""
    return Path(csv_path).with_suffix(".json")


@dataclass
class Pose:
    """One frame's pose. Geometric fields are None when ``found`` is False.

    Attributes
    ----------
    head, tail : ndarray (2,) or None
        Snout tip and tail tip (x, y), image pixels.
    heading : float or None
        Where the fish faces (rad).
    midline : ndarray (K, 2) or None
        Snout to tail tip, K = 21 points evenly spaced by arc length.
    bones : ndarray (N,) or None
        Bone angles (rad), head to tail.
    length, area : float or None
        Midline arc length (px) and blob area (px^2).
    """

    found: bool
    confidence: float = 0.0
    reason: str = ""
    head: np.ndarray | None = None
    tail: np.ndarray | None = None
    heading: float | None = None
    midline: np.ndarray | None = None
    bones: np.ndarray | None = None
    length: float | None = None
    area: float | None = None

    @classmethod
    def lost(cls, reason: str, confidence: float = 0.0) -> "Pose":
        return cls(found=False, confidence=confidence, reason=reason)

    def to_fields(self) -> dict:
        """The fields of a ``pose`` message (lists of floats; geometric fields null when not found)."""
        if not self.found:
            return {"found": False, "confidence": float(self.confidence), "reason": self.reason, "head": None, "tail": None,
                    "heading": None, "midline": None, "bones": None, "length": None, "area": None}
        return {
            "found": True,
            "confidence": float(self.confidence),
            "reason": self.reason,
            "head": [float(v) for v in self.head],
            "tail": [float(v) for v in self.tail],
            "heading": float(self.heading),
            "midline": np.asarray(self.midline, dtype=float).round(3).tolist(),
            "bones": [float(v) for v in self.bones],
            "length": float(self.length),
            "area": float(self.area),
        }

    @classmethod
    def from_fields(cls, h: dict) -> "Pose":
        """A Pose from the fields of a decoded ``pose`` message."""
        if not h.get("found"):
            return cls.lost(h.get("reason", ""), float(h.get("confidence", 0.0)))
        return cls(found=True, confidence=float(h["confidence"]), reason=h.get("reason", ""), head=np.asarray(h["head"], float),
                   tail=np.asarray(h["tail"], float), heading=float(h["heading"]), midline=np.asarray(h["midline"], float),
                   bones=np.asarray(h["bones"], float), length=float(h["length"]), area=float(h["area"]))


def _fmt(v) -> str:
    if v is None:
        return ""
    v = float(v)
    if not math.isfinite(v):
        return ""
    return f"{v:.4f}"


def pose_row(frame: int, t_s: float, pose: Pose, n_bones: int) -> list[str]:
    """One CSV row for a pose (strings, empty where not found)."""
    row = [str(int(frame)), f"{float(t_s):.6f}", "1" if pose.found else "0", f"{float(pose.confidence):.4f}"]
    if not pose.found:
        return row + [""] * (len(SCALAR_COLUMNS) + 2 * K_MIDLINE + n_bones)
    mid = np.asarray(pose.midline, dtype=float).reshape(K_MIDLINE, 2)
    bones = np.asarray(pose.bones, dtype=float).reshape(-1)
    if bones.size != n_bones:
        raise ValueError(f"pose has {bones.size} bones, the file has {n_bones}")
    scalars = [pose.head[0], pose.head[1], pose.tail[0], pose.tail[1], pose.heading, pose.length, pose.area]
    return row + [_fmt(v) for v in scalars] + [_fmt(v) for v in mid[:, 0]] + [_fmt(v) for v in mid[:, 1]] + [
        _fmt(v) for v in bones
    ]


class PosesWriter:
    """Write a Poses CSV row by row (flushed per row, so a killed process leaves whole rows).

    Use as a context manager; the sidecar is written on open and rewritten on close with ``frames``.
    """

    def __init__(self, path, n_bones: int, sidecar: dict | None = None, flush_every: int = 1):
        self.path = Path(path)
        self.n_bones = int(n_bones)
        self.sidecar = dict(sidecar or {})
        self.sidecar.setdefault("n_bones", self.n_bones)
        self.frames = 0
        self._flush_every = max(1, int(flush_every))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(columns(self.n_bones))
        self._file.flush()
        self._write_sidecar()

    def _write_sidecar(self):
        sidecar_path(self.path).write_text(json.dumps({**self.sidecar, "frames": self.frames}, indent=2) + "\n")

    def write(self, frame: int, t_s: float, pose: Pose):
        self._csv.writerow(pose_row(frame, t_s, pose, self.n_bones))
        self.frames += 1
        if self.frames % self._flush_every == 0:
            self._file.flush()

    def close(self):
        if not self._file.closed:
            self._file.close()
            self._write_sidecar()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class PoseTable:
    """A whole Poses CSV as arrays (NaN where not found).

    Attributes
    ----------
    frame : ndarray (F,) int
    t_s : ndarray (F,) float
    found : ndarray (F,) bool
    confidence : ndarray (F,)
    head, tail : ndarray (F, 2)
    heading, length, area : ndarray (F,)
    midline : ndarray (F, K, 2)
    bones : ndarray (F, N)
    sidecar : dict
    """

    frame: np.ndarray
    t_s: np.ndarray
    found: np.ndarray
    confidence: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    area: np.ndarray
    midline: np.ndarray
    bones: np.ndarray
    sidecar: dict

    @property
    def n_bones(self) -> int:
        return int(self.bones.shape[1])

    def __len__(self):
        return int(self.frame.size)

    def pose(self, i: int) -> Pose:
        if not self.found[i]:
            return Pose.lost("not found", float(self.confidence[i]))
        return Pose(
            found=True,
            confidence=float(self.confidence[i]),
            head=self.head[i].copy(),
            tail=self.tail[i].copy(),
            heading=float(self.heading[i]),
            midline=self.midline[i].copy(),
            bones=self.bones[i].copy(),
            length=float(self.length[i]),
            area=float(self.area[i]),
        )


def read_poses(path) -> PoseTable:
    """Read a Poses CSV (and its sidecar, when present).

    Raises
    ------
    PosesError
        Naming the file, the line and the column that is wrong.
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            text = f.read()
    except FileNotFoundError:
        raise PosesError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise PosesError(f"{path}: not a text CSV file") from None
    except OSError as exc:
        raise PosesError(f"{path}: cannot read ({exc.strerror})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise PosesError(f"{path}: empty file, expected a header row") from None
    except csv.Error as exc:
        raise PosesError(f"{path}: line 1: {exc}") from None
    bone_cols = [c for c in header if c.startswith("bone_rad_")]
    n_bones = len(bone_cols)
    expected = columns(n_bones)
    if header != expected:
        missing = [c for c in expected if c not in header]
        extra = [c for c in header if c not in expected]
        what = f"missing {missing[:3]}" if missing else f"unexpected {extra[:3]}" if extra else "columns out of order"
        raise PosesError(f"{path}: line 1: not a Poses CSV header ({what})")
    if n_bones < 1:
        raise PosesError(f"{path}: line 1: no bone_rad_ columns")
    rows = []
    try:
        for lineno, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(expected):
                raise PosesError(f"{path}: line {lineno}: expected {len(expected)} values, got {len(row)}")
            values = np.full(len(expected), np.nan)
            for j, cell in enumerate(row):
                if cell == "":
                    if j < 4:
                        raise PosesError(f"{path}: line {lineno}: column {expected[j]} is empty")
                    continue
                try:
                    values[j] = float(cell)
                except ValueError:
                    raise PosesError(f"{path}: line {lineno}: column {expected[j]}: not a number: {cell[:30]!r}") from None
            if values[2] not in (0.0, 1.0):
                raise PosesError(f"{path}: line {lineno}: column found: expected 0 or 1")
            if values[2] == 1.0 and np.isnan(values[4:]).any():
                col = expected[4 + int(np.argmax(np.isnan(values[4:])))]
                raise PosesError(f"{path}: line {lineno}: column {col} is empty in a found row")
            rows.append(values)
    except csv.Error as exc:
        raise PosesError(f"{path}: {exc}") from None
    arr = np.array(rows, dtype=float).reshape(-1, len(expected))
    if not np.all(np.isfinite(arr[:, 0])) or np.any(arr[:, 0] != np.round(arr[:, 0])):
        raise PosesError(f"{path}: column frame: expected whole numbers")
    sidecar = {}
    sp = sidecar_path(path)
    if sp.exists():
        try:
            sidecar = json.loads(sp.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PosesError(f"{sp}: not valid JSON ({exc})") from None
        if not isinstance(sidecar, dict):
            raise PosesError(f"{sp}: expected a JSON object")
    k = K_MIDLINE
    c0 = 4 + len(SCALAR_COLUMNS)
    return PoseTable(
        frame=arr[:, 0].astype(np.int64),
        t_s=arr[:, 1],
        found=arr[:, 2] == 1.0,
        confidence=arr[:, 3],
        head=arr[:, 4:6],
        tail=arr[:, 6:8],
        heading=arr[:, 8],
        length=arr[:, 9],
        area=arr[:, 10],
        midline=np.stack([arr[:, c0 : c0 + k], arr[:, c0 + k : c0 + 2 * k]], axis=-1),
        bones=arr[:, c0 + 2 * k :],
        sidecar=sidecar,
    )
