"""Replaying a session's stimulus stream (the yoked control).

A session folder holds ``stimulus.csv`` with the header
``t_show_ns,frame,x_mm,y_mm,depth_mm,heading,behaviour,bend_00,...,bend_{N-2}``, one row per stimulus,
in display coordinates (ARCHITECTURE.md). :class:`StimulusTrack` plays it back relative to its first
row, interpolating linearly between rows (headings unwrapped first), optionally looping.
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.body import wrap_angle
from rig.errors import VfishError

log = logging.getLogger(__name__)

FIXED = ["t_show_ns", "frame", "x_mm", "y_mm", "depth_mm", "heading", "behaviour"]


class PlaybackError(VfishError, ValueError):
    """A session's stimulus.csv is missing or malformed; the message names the file and the line."""


def stimulus_path(session) -> Path:
    """``<session>/stimulus.csv``, or ``session`` itself when it names a CSV file."""
    p = Path(session)
    return p if p.suffix == ".csv" else p / "stimulus.csv"


@dataclass
class StimulusTrack:
    """A recorded stimulus stream.

    Attributes
    ----------
    t_s : ndarray (R,)
        Times relative to the first row (s), increasing.
    x_mm, y_mm, depth_mm : ndarray (R,)
    heading : ndarray (R,)
        Unwrapped (rad).
    bends : ndarray (R, N-1)
    behaviour : list of str
    """

    t_s: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    depth_mm: np.ndarray
    heading: np.ndarray
    bends: np.ndarray
    behaviour: list
    path: str = ""

    @property
    def duration_s(self):
        return float(self.t_s[-1])

    def at(self, t_s, loop=True) -> dict:
        """The stimulus at ``t_s`` seconds after the start of playback.

        Returns
        -------
        dict
            ``x_mm, y_mm, depth_mm, heading, bends (list), behaviour`` (the recorded behaviour).
        """
        t = float(t_s)
        if loop and self.duration_s > 0:
            t = math.fmod(t, self.duration_s)
            if t < 0:
                t += self.duration_s
        t = min(max(t, 0.0), self.duration_s)
        i = int(np.searchsorted(self.t_s, t, side="right")) - 1
        i = min(max(i, 0), self.t_s.size - 1)
        j = min(i + 1, self.t_s.size - 1)
        span = self.t_s[j] - self.t_s[i]
        w = 0.0 if span <= 0 else (t - self.t_s[i]) / span

        def lerp(a):
            return float(a[i] + w * (a[j] - a[i]))

        return {
            "x_mm": lerp(self.x_mm),
            "y_mm": lerp(self.y_mm),
            "depth_mm": max(0.0, lerp(self.depth_mm)),
            "heading": float(wrap_angle(lerp(self.heading))),
            "bends": (self.bends[i] + w * (self.bends[j] - self.bends[i])).tolist(),
            "behaviour": self.behaviour[i],
        }


def read_stimulus(session, n_bends=None) -> StimulusTrack:
    """Read ``<session>/stimulus.csv``.

    Parameters
    ----------
    session : str or Path
        The session folder (or the CSV itself).
    n_bends : int, optional
        Expected number of bend columns (N-1 of the ``[fish]`` chain).

    Raises
    ------
    PlaybackError
        Missing file, wrong header, a bad value (naming the line and column), fewer than 2 rows, or
        times that do not increase.
    """
    path = stimulus_path(session)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PlaybackError(f"{path}: no such file (playback needs a session folder with stimulus.csv)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlaybackError(f"{path}: cannot read ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise PlaybackError(f"{path}: empty file, expected a header row")
    header = rows[0]
    if header[: len(FIXED)] != FIXED:
        raise PlaybackError(f"{path}: line 1: expected columns {','.join(FIXED)},bend_00,... got {','.join(header[:7])}")
    bend_cols = header[len(FIXED) :]
    if bend_cols != [f"bend_{i:02d}" for i in range(len(bend_cols))]:
        raise PlaybackError(f"{path}: line 1: bend columns must be bend_00 .. bend_{len(bend_cols) - 1:02d}")
    if n_bends is not None and len(bend_cols) != int(n_bends):
        raise PlaybackError(f"{path}: line 1: {len(bend_cols)} bend columns, the [fish] chain has {int(n_bends)}")
    numeric = [c for c in header if c != "behaviour"]
    values, behaviours = [], []
    # a last line without its newline that does not parse is a row torn by a full disk or a kill
    torn = len(rows) if not text.endswith("\n") else None
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if lineno == torn and (len(row) != len(header) or not all(_is_number(v) for c, v in zip(header, row) if c != "behaviour")):
            log.warning("%s: line %d: dropped a torn last row (no newline, %d of %d values)", path, lineno, len(row), len(header))
            continue
        if len(row) != len(header):
            raise PlaybackError(f"{path}: line {lineno}: expected {len(header)} values, got {len(row)}")
        rec = dict(zip(header, row))
        try:
            vals = [float(rec[c]) for c in numeric]
        except ValueError:
            bad = next(c for c in numeric if not _is_number(rec[c]))
            raise PlaybackError(f"{path}: line {lineno}: column {bad}: not a number: {rec[bad][:30]!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise PlaybackError(f"{path}: line {lineno}: non-finite value")
        values.append(vals)
        behaviours.append(rec["behaviour"])
    if len(values) < 2:
        raise PlaybackError(f"{path}: needs at least 2 stimulus rows, got {len(values)}")
    arr = np.array(values)
    t_ns = arr[:, 0]
    if np.any(np.diff(t_ns) < 0):
        line = int(np.flatnonzero(np.diff(t_ns) < 0)[0]) + 3
        raise PlaybackError(f"{path}: line {line}: t_show_ns goes back in time")
    # several stimuli for one refresh (one per new pose): the display shows the newest, so keep the last
    keep = np.append(np.diff(t_ns) != 0, True)
    arr, behaviours = arr[keep], [b for b, k in zip(behaviours, keep) if k]
    if len(arr) < 2:
        raise PlaybackError(f"{path}: needs stimuli for at least 2 refreshes, got {len(arr)}")
    t_ns = arr[:, 0]
    return StimulusTrack(
        t_s=(t_ns - t_ns[0]) * 1e-9,
        x_mm=arr[:, 2],
        y_mm=arr[:, 3],
        depth_mm=arr[:, 4],
        heading=np.unwrap(arr[:, 5]),
        bends=arr[:, 6:],
        behaviour=behaviours,
        path=str(path),
    )


def _is_number(s):
    try:
        float(s)
        return True
    except ValueError:
        return False
