"""The motion file: a learned swimming motion, shared by the animator (which writes and plays it) and
the display's offline renderer (which plays it).

A motion file is a small JSON object::

    {
      "version": 1,
      "units": {"length": "body_length", "frequency": "Hz", "time": "s"},
      "model": "standing" | "travelling",       # the generator baked into "table"
      "freq_hz": 3.0,                           # tail-beat frequency
      "table": {"phases": M, "lateral": [[21 floats] * M]},
      "parameters": {...},                      # both fitted models (polynomial coefficients, ...)
      "fit": {...},                             # fit quality (held-out R^2, travelling index, ...)
      "score": {...},                           # what the source fish's swimming measures (animator.score)
      "source": {...}                           # where it was learned from
    }

``table.lateral[m][i]`` is the lateral displacement (body lengths) of the body at arc-length position
``x_i = i / 20`` (snout 0 .. tail tip 1, 21 evenly spaced positions) at beat phase ``m / M`` (one tail
beat sampled at M phases). :class:`MotionFile` plays it with a periodic cubic spline in phase, so the
motion is continuous in x and t at any display rate. Lengths are in body lengths and frequencies in Hz,
never in frames.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from rig import body
from rig.errors import VfishError

VERSION = 1
UNITS = {"length": "body_length", "frequency": "Hz", "time": "s"}
MODELS = ("standing", "travelling")
#: body positions of the table columns: 21 evenly spaced arc-length fractions, snout 0 .. tail 1
X_BODY = np.linspace(0.0, 1.0, body.K_MIDLINE)


class MotionError(VfishError, ValueError):
    """A motion file is missing or malformed; the message names the file and the key."""


def _fail(path, key, what):
    raise MotionError(f"{path}: key {key!r}: {what}")


def validate_motion(d, path="<motion>") -> dict:
    """Check a motion dict; return it unchanged.

    Parameters
    ----------
    d : dict
        A motion-file object (see the module docstring).
    path : str
        Named in error messages.

    Raises
    ------
    MotionError
        One line naming ``path`` and the offending key.
    """
    if not isinstance(d, dict):
        raise MotionError(f"{path}: expected a JSON object, got {type(d).__name__}")
    for key in ("version", "units", "model", "freq_hz", "table"):
        if key not in d:
            _fail(path, key, "missing")
    if isinstance(d["version"], bool) or d["version"] != VERSION:
        _fail(path, "version", f"expected {VERSION}, got {d['version']!r}")
    units = d["units"]
    if not isinstance(units, dict):
        _fail(path, "units", f"expected an object like {UNITS}, got {units!r}")
    for k in ("length", "frequency"):
        if units.get(k) != UNITS[k]:
            _fail(path, f"units.{k}", f"expected {UNITS[k]!r}, got {units.get(k)!r}")
    if d["model"] not in MODELS:
        _fail(path, "model", f"expected one of {', '.join(MODELS)}, got {d['model']!r}")
    f = d["freq_hz"]
    if isinstance(f, bool) or not isinstance(f, (int, float)) or not math.isfinite(f) or f <= 0:
        _fail(path, "freq_hz", f"expected a positive number (Hz), got {f!r}")
    table = d["table"]
    if not isinstance(table, dict) or "lateral" not in table:
        _fail(path, "table", "expected an object with 'lateral' (M rows of 21 numbers)")
    lat = table["lateral"]
    if not isinstance(lat, list) or len(lat) < 4:
        _fail(path, "table.lateral", "expected a list of at least 4 rows")
    for m, row in enumerate(lat):
        if not isinstance(row, list) or len(row) != body.K_MIDLINE:
            _fail(path, f"table.lateral[{m}]", f"expected {body.K_MIDLINE} numbers")
        for v in row:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                _fail(path, f"table.lateral[{m}]", f"expected finite numbers, got {v!r}")
    if "phases" in table and table["phases"] != len(lat):
        _fail(path, "table.phases", f"expected {len(lat)} (the number of rows), got {table['phases']!r}")
    for key in ("parameters", "fit", "score", "source"):
        if key in d and not isinstance(d[key], dict):
            _fail(path, key, "expected an object")
    return d


class MotionFile:
    """A validated motion: one tail beat, played periodically.

    Parameters
    ----------
    raw : dict
        The motion-file object (validated here).
    path : str
        Where it came from (for messages).

    Attributes
    ----------
    raw : dict
        The whole motion-file object.
    freq_hz : float
        Tail-beat frequency (Hz).
    model : str
        ``'standing'`` or ``'travelling'``: which fitted model was baked into the table.
    """

    def __init__(self, raw: dict, path="<motion>"):
        from scipy.interpolate import CubicSpline

        self.raw = validate_motion(raw, path)
        self.path = str(path)
        self.freq_hz = float(raw["freq_hz"])
        self.model = str(raw["model"])
        table = np.asarray(raw["table"]["lateral"], dtype=float)
        self.phases = int(table.shape[0])
        closed = np.concatenate([table, table[:1]], axis=0)
        u = np.linspace(0.0, 1.0, self.phases + 1)
        self._spline = CubicSpline(u, closed, axis=0, bc_type="periodic")

    def lateral_at_phase(self, u):
        """Lateral displacement at beat phase ``u`` (cycles; any real, taken modulo 1).

        Returns
        -------
        ndarray, shape (21,) for scalar u, (len(u), 21) for an array
            Body lengths, at the 21 arc-length positions :data:`X_BODY`.
        """
        return self._spline(np.mod(u, 1.0))

    def lateral_at(self, t_s):
        """Lateral displacement (body lengths) at time ``t_s`` (s), shape (21,): snout 0 .. tail 1."""
        return self.lateral_at_phase(float(t_s) * self.freq_hz)

    def envelope(self, samples=256):
        """Amplitude envelope: max over one beat of |lateral| at each of the 21 positions (body lengths)."""
        return np.abs(self.lateral_at_phase(np.arange(samples) / samples)).max(axis=0)

    def bends_at(self, t_s, fractions):
        """Bends (rad) of the bone chain at time ``t_s`` (s).

        Parameters
        ----------
        t_s : float
            Time (s).
        fractions : array_like, shape (N,)
            Bone-length fractions.

        Returns
        -------
        ndarray, shape (N-1,)
            Wrapped differences of consecutive bone angles, in the body frame of the file (x from
            snout to tail, y lateral, the handedness of image coordinates).
        """
        return bends_from_lateral(self.lateral_at(t_s), fractions)

    def pose_at(self, t_s, fractions):
        """The body at time ``t_s`` (s) as it sits on its course, in the body frame of the file.

        Returns
        -------
        bends : ndarray (N-1,)
            As :meth:`bends_at`.
        yaw : float
            Bone 0's angle from the frame's x axis (rad): a fish whose course faces ``h`` has its
            heading at ``h + yaw``.
        recoil : float
            Lateral displacement of the middle of the body (body lengths, along the frame's y).
        """
        lateral = self.lateral_at(t_s)
        angles = chain_from_lateral(lateral, fractions)
        return body.bends_from_bones(angles), float(angles[0]), float(np.interp(0.5, X_BODY, lateral))

    def to_dict(self) -> dict:
        return self.raw


def chain_from_lateral(lateral, fractions, samples=101):
    """Bone angles (rad, in the motion's body frame: 0 along its x axis, snout to tail) of an
    inextensible unit body whose lateral displacement at the 21 positions :data:`X_BODY` is ``lateral``
    (body lengths), via :func:`rig.body.body_curve`. Bone 0's angle is the body's yaw in that frame.

    Returns
    -------
    ndarray, shape (N,)
    """
    lat = np.asarray(lateral, dtype=float)
    if lat.shape != X_BODY.shape:
        raise ValueError(f"lateral must have shape {X_BODY.shape}, got {lat.shape}")
    curve = body.body_curve(lambda s: np.interp(s, X_BODY, lat), samples=samples)
    return body.bone_angles_from_midline(curve, fractions)


def bends_from_lateral(lateral, fractions, samples=101):
    """Bends (rad) of an inextensible unit body whose lateral displacement at the 21 positions
    :data:`X_BODY` is ``lateral`` (body lengths), via :func:`rig.body.body_curve`.

    Returns
    -------
    ndarray, shape (N-1,)
    """
    return body.bends_from_bones(chain_from_lateral(lateral, fractions, samples))


def load_motion(path) -> MotionFile:
    """Read and validate a motion file.

    Raises
    ------
    MotionError
        Naming the file and the key that is wrong.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise MotionError(f"{p}: no such motion file") from None
    except UnicodeDecodeError:
        raise MotionError(f"{p}: not a text JSON file") from None
    except OSError as exc:
        raise MotionError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MotionError(f"{p}: not valid JSON ({exc})") from None
    return MotionFile(raw, str(p))


def save_motion(path, model_dict: dict) -> Path:
    """Validate ``model_dict`` and write it as JSON (creating the parent folder)."""
    p = Path(path)
    validate_motion(model_dict, str(p))
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(model_dict, indent=1) + "\n")
    return p


def motion_from_wave(wave, phases=64, source=None) -> MotionFile:
    """Bake a :class:`rig.body.StandingWave` or :class:`rig.body.TravellingWave` into a motion.

    Parameters
    ----------
    wave : StandingWave or TravellingWave
        Its ``lateral(x, t)`` (body lengths) and ``freq_hz``.
    phases : int
        Table rows M over one beat.
    """
    if int(phases) < 4:
        raise ValueError(f"phases must be >= 4, got {phases}")
    f = float(wave.freq_hz)
    rows = [wave.lateral(X_BODY, m / phases / f).tolist() for m in range(int(phases))]
    model = "standing" if isinstance(wave, body.StandingWave) else "travelling"
    raw = {
        "version": VERSION,
        "units": dict(UNITS),
        "model": model,
        "freq_hz": f,
        "table": {"phases": int(phases), "lateral": rows},
        "parameters": {"wave": type(wave).__name__, **{k: (list(v) if isinstance(v, tuple) else v) for k, v in wave.__dict__.items()}},
        "fit": {},
        "source": dict(source or {"kind": "builtin"}),
    }
    return MotionFile(raw, f"<{type(wave).__name__}>")
