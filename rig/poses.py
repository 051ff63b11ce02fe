"""The Poses CSV: one row per frame, the output of ``vfish track`` and the truth of ``vfish synth``.

Its one reader and writer, with what survives a failure and a live session's rows (:class:`LiveRows`),
which is why the module is longer than most.

Columns (ARCHITECTURE.md): ``frame, t_s, found, confidence, head_x, head_y, tail_x, tail_y, heading_rad,
length_px, area_px, mid_x_00 .. mid_x_20, mid_y_00 .. mid_y_20, bone_rad_00 .. bone_rad_{N-1}``;
values empty where the fish was not found. Points are in image coordinates (pixels, x right, y down,
(0, 0) the centre of the top-left pixel); angles in radians.

Two optional columns: ``epoch`` after ``frame`` (the capture start a frame of a live session or a
recording came from; a restarted camera counts its frames from 0 again, so (epoch, frame) names a
frame), and ``reason`` after ``found`` (why a row has no pose: ``lost``, tracked with no fish found;
``skipped``, the live loop took a newer frame; ``dropped``, the frame's ring slot was rewritten before
it was read; ``missed``, the session did not receive the frame's message nor a pose for it).
:func:`read_poses` reads files with and without them.

A JSON sidecar (``poses.json`` beside ``poses.csv``) holds source, fps, frame size, N, bone lengths,
version and, for synthetic clips, every generator parameter.

What survives a failure:

- A found row always has finite geometry. :class:`PosesWriter` writes a found pose with a NaN or an
  infinite geometric value (head, tail, heading, length, area, midline, bones) as *not found*, keeping its
  frame, time and confidence, logs a warning, and counts it in the sidecar's ``not_finite``
  (``{"count": n, "first": [[frame, reason], ...]}``, the first 20); a ``reason`` column says ``lost``. Rejecting
  the pose instead would stop a whole ``vfish track`` run or a live recording at the first bad pose.
  ``confidence`` and ``t_s`` are written as they are (``nan``/``inf`` read back the same).
- A torn last row (the disk filled, or the writer was killed mid-row) is a final line without its
  newline that does not parse: :func:`read_poses` drops it with a warning naming the file (a row cut
  inside its last number still parses, and is read with that number shortened). A malformed row
  anywhere else is a :class:`PosesError` naming the file, line and column.
- The sidecar is replaced atomically (written beside it, then ``os.replace``), on open, every
  ``sidecar_s`` seconds at a flush (so its ``frames`` stays near what is on disk after a kill) and on
  close; its ``frames`` counts the rows flushed to the file. A failed rewrite keeps the previous sidecar.
- The CSV is self-sufficient (N from its header, times in ``t_s``), so :func:`read_poses` reads it
  without a sidecar, and with a sidecar that is not a JSON object (damaged from outside): it warns,
  naming the sidecar, and returns an empty ``sidecar``, as when there is none.
- A write that fails (ENOSPC, EDQUOT, EIO) raises :class:`PosesWriteError`, one line naming the file;
  it is also an ``OSError`` with the original ``errno``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.body import K_MIDLINE
from rig.errors import VfishError

log = logging.getLogger(__name__)

SCALAR_COLUMNS = ["head_x", "head_y", "tail_x", "tail_y", "heading_rad", "length_px", "area_px"]
NOT_FINITE_KEPT = 20  # frames listed in the sidecar's "not_finite"; the rest are counted


class PosesError(VfishError, ValueError):
    """A Poses CSV or its sidecar is malformed; the message names the file, line and column."""


class PosesWriteError(PosesError, OSError):
    """Writing a Poses CSV or its sidecar failed (disk full, quota, I/O error); one line naming the file.

    Also an ``OSError``, with the failed call's ``errno``, so callers that catch ``OSError`` still do.
    """


def _write_error(path, exc: OSError, doing: str = "cannot write") -> PosesWriteError:
    err = PosesWriteError(f"{path}: {doing} ({exc.strerror or exc})")
    err.errno = exc.errno
    return err


def replace_text(path, text: str) -> None:
    """Replace the file ``path`` with ``text`` atomically: a temp file beside it, then ``os.replace``.

    Raises
    ------
    OSError
        As the write or the rename raised it; the temp file is removed and ``path`` keeps what it had.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:  # it may not have been created; the error that matters is re-raised
            pass
        raise


#: what a ``reason`` cell may say (empty in a found row); ``missed``: a live session did not receive the
#: frame's message (a ``seq`` gap, :class:`LiveRows`) nor a pose for it
REASONS = ("lost", "skipped", "dropped", "missed")


def columns(n_bones: int, k: int = K_MIDLINE, epoch: bool = False, reason: bool = False) -> list[str]:
    """The header row of a Poses CSV with N bones (with the optional ``epoch`` and ``reason`` columns)."""
    return (
        ["frame"] + (["epoch"] if epoch else []) + ["t_s", "found"] + (["reason"] if reason else []) + ["confidence"]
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


def not_finite(pose: Pose, n_bones: int) -> str:
    """What is not finite in a found pose's geometry, as ``column=value`` (the first 3); "" when all is.

    Parameters
    ----------
    pose : Pose
        A found pose (a lost one has no geometry: "").
    n_bones : int
        N of the file; the bones must have N values and the midline K = 21 points (ValueError otherwise).
    """
    return _row(0, 0.0, pose, n_bones)[1]


def row_reason(pose: Pose) -> str:
    """The ``reason`` cell of a pose's row: "" when found, ``skipped``, ``dropped`` or ``missed`` where the
    pose says so, else ``lost``."""
    if pose.found:
        return ""
    return pose.reason if pose.reason in ("skipped", "dropped", "missed") else "lost"


def pose_row(frame: int, t_s: float, pose: Pose, n_bones: int, epoch: int | None = None, reason: bool = False) -> list[str]:
    """One CSV row for a pose (strings, empty where not found), with an ``epoch`` cell when one is given
    and a ``reason`` cell (:func:`row_reason`) with ``reason``.

    A found pose whose geometry is not all finite is written as not found (see :func:`not_finite`), so
    every row this writes, :func:`read_poses` reads.
    """
    return _row(frame, t_s, pose, n_bones, epoch, reason)[0]


def _row(frame, t_s, pose: Pose, n_bones: int, epoch=None, reason: bool = False) -> tuple[list[str], str]:
    """The row of :func:`pose_row` and the reason a found pose was written as not found ("" if it was not)."""
    if isinstance(frame, float) and not frame.is_integer():
        raise ValueError(f"frame: expected a whole number, got {frame!r}")
    row = [str(int(frame))] + ([] if epoch is None else [str(int(epoch))])
    row += [f"{float(t_s):.6f}", "1" if pose.found else "0"]
    at_reason = len(row)
    if reason:
        row.append(row_reason(pose))
    row.append(f"{float(pose.confidence):.4f}")
    lost = [""] * (len(SCALAR_COLUMNS) + 2 * K_MIDLINE + n_bones)
    if not pose.found:
        return row + lost, ""
    mid = np.asarray(pose.midline, dtype=float).reshape(K_MIDLINE, 2)
    bones = np.asarray(pose.bones, dtype=float).reshape(-1)
    if bones.size != n_bones:
        raise ValueError(f"pose has {bones.size} bones, the file has {n_bones}")
    scalars = [pose.head[0], pose.head[1], pose.tail[0], pose.tail[1], pose.heading, pose.length, pose.area]
    values = np.concatenate([np.asarray(scalars, dtype=float), mid[:, 0], mid[:, 1], bones])
    finite = np.isfinite(values)
    if finite.all():
        return row + [f"{v:.4f}" for v in values.tolist()], ""
    bad = np.flatnonzero(~finite)
    cols = columns(n_bones)[4:]
    what = ", ".join(f"{cols[j]}={values[j]}" for j in bad[:3]) + (f" and {bad.size - 3} more" if bad.size > 3 else "")
    row[at_reason - 1] = "0"
    if reason:
        row[at_reason] = "lost"
    return row + lost, f"not finite: {what}"


class PosesWriter:
    """Write a Poses CSV row by row, and its sidecar.

    Use as a context manager. The file is flushed every ``flush_every`` rows (default every row, so a
    killed process leaves whole rows and at most one torn one), and by :meth:`flush`. The sidecar is
    replaced atomically on open, at a flush once ``sidecar_s`` seconds have passed since it was last
    written, and on close; its ``frames`` is the number of rows flushed to the file.

    Parameters
    ----------
    path : str or Path
        The CSV (its folder is created).
    n_bones : int
        N, the number of ``bone_rad_`` columns.
    sidecar : dict, optional
        The sidecar's content (``n_bones`` and ``frames`` are added).
    flush_every : int or None
        Flush every this many rows; None: only by :meth:`flush` and :meth:`close`.
    sidecar_s : float or None
        Least seconds between two sidecar rewrites at a flush; None: only on open and close.
    epoch : bool
        Write the ``epoch`` column (live sessions and recordings); :meth:`write` then needs ``epoch``.
    reason : bool
        Write the ``reason`` column (:func:`row_reason`).

    Raises
    ------
    PosesWriteError
        From any method, when the CSV or the sidecar cannot be written; it names the file.
    """

    def __init__(self, path, n_bones: int, sidecar: dict | None = None, flush_every: int | None = 1,
                 sidecar_s: float | None = 5.0, epoch: bool = False, reason: bool = False):
        self.path = Path(path)
        self.n_bones = int(n_bones)
        self.with_epoch = bool(epoch)
        self.with_reason = bool(reason)
        self.sidecar = dict(sidecar or {})
        self.sidecar.setdefault("n_bones", self.n_bones)
        self.frames = 0
        self.frames_flushed = 0
        self.not_finite = {"count": 0, "first": []}
        self._flush_every = None if flush_every is None else max(1, int(flush_every))
        self._sidecar_s = None if sidecar_s is None else float(sidecar_s)
        self._file = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", newline="")
            self._csv = csv.writer(self._file)
            self._csv.writerow(columns(self.n_bones, epoch=self.with_epoch, reason=self.with_reason))
            self._file.flush()
        except OSError as exc:
            if self._file is not None:
                _close_quietly(self._file)
            raise _write_error(self.path, exc) from None
        try:
            self._write_sidecar()
        except PosesWriteError:
            _close_quietly(self._file)
            raise

    def _write_sidecar(self):
        """Replace the sidecar atomically: a temp file beside it, then ``os.replace``."""
        content = {**self.sidecar, "frames": self.frames_flushed}
        if self.not_finite["count"]:
            content["not_finite"] = {"count": self.not_finite["count"], "first": list(self.not_finite["first"])}
        target = sidecar_path(self.path)
        try:
            replace_text(target, json.dumps(content, indent=2) + "\n")
        except OSError as exc:
            raise _write_error(target, exc, "cannot write the sidecar; the previous one is kept") from None
        self._sidecar_t = time.monotonic()

    def write(self, frame: int, t_s: float, pose: Pose, epoch: int | None = None):
        """Append one row (a found pose with non-finite geometry is written as not found, see the module);
        ``epoch`` is needed exactly when the file has the column."""
        if (epoch is not None) != self.with_epoch:
            raise ValueError(f"{self.path}: epoch: {'expected one' if self.with_epoch else 'this file has no epoch column'}")
        row, reason = _row(frame, t_s, pose, self.n_bones, epoch, self.with_reason)
        if reason:
            self._count_not_finite(int(frame), reason)
        try:
            self._csv.writerow(row)
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        self.frames += 1
        if self._flush_every is not None and self.frames % self._flush_every == 0:
            self.flush()

    def _count_not_finite(self, frame: int, reason: str):
        nf = self.not_finite
        if nf["count"] == 0:
            log.warning("%s: frame %d: a found pose written as not found (%s); any later ones are counted in "
                        "the sidecar's not_finite", self.path, frame, reason)
        nf["count"] += 1
        if len(nf["first"]) < NOT_FINITE_KEPT:
            nf["first"].append([frame, reason])

    def flush(self):
        """Flush the rows to the file, and rewrite the sidecar if ``sidecar_s`` has passed since the last."""
        if self._file.closed:
            return
        try:
            self._file.flush()
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        self.frames_flushed = self.frames
        if self._sidecar_s is not None and time.monotonic() - self._sidecar_t >= self._sidecar_s:
            self._write_sidecar()

    def close(self):
        """Flush and close the CSV, then rewrite the sidecar; both are tried, and their failures reported together."""
        if self._file.closed:
            return
        failures = []
        try:
            self._file.flush()
            self.frames_flushed = self.frames
        except OSError as exc:
            failures.append(_write_error(self.path, exc))
        _close_quietly(self._file)
        try:
            self._write_sidecar()
        except PosesWriteError as exc:
            failures.append(exc)
        if len(failures) == 1:
            raise failures[0]
        if failures:
            err = PosesWriteError("; ".join(map(str, failures)))
            err.errno = failures[0].errno
            raise err

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
            return
        try:
            self.close()
        except PosesWriteError as err:  # the body's exception goes on; this one is said, not lost
            log.warning("%s", err)


class LiveRows:
    """A live session's Poses CSV rows: one per published camera frame, in (epoch, frame) order.

    The live loop takes the newest frame (latency first), so a frame that was published may never get
    a pose: its row says ``skipped``, or ``dropped`` where the tracker found its ring slot rewritten
    before it read it (a pose's ``dropped_frames``). Fed the run's frame headers and poses as they
    arrive; the two come on different sockets, and a subscriber takes from them in turn, so a pose may
    come before the header of an earlier frame that was skipped. A pose goes out once its own frame's
    header is in (the headers come in order, so every earlier one is in too), taking every earlier frame
    still without a pose with it; with no frame stream at all, at once. A frame without a pose goes
    out when a later pose does, when its exposure is :attr:`HOLD_NS` older than the newest frame's,
    or at :meth:`finish`. The tracker never goes back to an older frame, so nothing that went out can
    still get a pose; one that comes anyway (after the hold) is counted in ``counts["late"]``.

    A frame header the session did not receive (a gap in the frame stream's ``seq``: the publisher drops
    at its high-water mark when the machine stalls) still gets its row: where the gap is as long as the
    gap in frame numbers, the missing frames are known and their rows are made (``counts["inferred"]``;
    exposure time interpolated), with the pose if one came, else reason ``missed``. Where the camera
    also skipped numbers, which of them were published is not known: those go in ``counts["unplaced"]``
    (a frame of them that has a pose still gets its row from the pose).

    Each call returns the rows that are due, as ``(epoch, frame, t_exposure_ns, Pose)``.
    """

    #: how long (ns of exposure time) a frame without a pose waits for one
    HOLD_NS = 2_000_000_000

    def __init__(self):
        self._frames: dict = {}  # (epoch, frame) -> t_exposure_ns, a header without a pose yet
        self._poses: dict = {}  # (epoch, frame) -> (t_exposure_ns, Pose), waiting for its header
        self._dropped: set = set()
        self._newest = None  # (key, t_exposure_ns) of the newest frame header
        self.last = None  # the key of the last row out
        self._last_header = None  # (seq, key, t_exposure_ns) of the last frame header received
        self._missed: set = set()  # inferred frames: their header never came
        self.counts = {"rows": 0, "tracked": 0, "skipped": 0, "dropped": 0, "missed": 0, "late": 0, "inferred": 0,
                       "unplaced": 0}

    def frame(self, epoch: int, frame: int, t_exposure_ns: int, seq: int | None = None) -> list:
        """A published frame's header; ``seq`` its header's ``seq`` (gaps: headers not received)."""
        key = (int(epoch), int(frame))
        if seq is not None:
            self._infer(key, int(t_exposure_ns), int(seq))
        if self.last is not None and key <= self.last:
            return []  # its row went out already (a pose after it came first, then the hold passed)
        self._frames[key] = int(t_exposure_ns)
        if self._newest is None or key > self._newest[0]:
            self._newest = (key, int(t_exposure_ns))
        return self._due()

    def _infer(self, key, t_ns: int, seq: int) -> None:
        """Rows for the frames between the last header and this one whose headers were not received."""
        last, self._last_header = self._last_header, (seq, key, t_ns)
        if last is None or seq <= last[0] or key[0] != last[1][0] or key <= last[1]:
            return  # the first header, or a restarted publisher / new capture start: no gap to count
        gap = seq - last[0] - 1
        if gap <= 0:
            return
        first, span = last[1][1], key[1] - last[1][1]
        if span - 1 != gap:  # the camera skipped numbers too: which frames were published is unknown
            self.counts["unplaced"] += gap
            return
        for n in range(1, span):
            k = (key[0], first + n)
            if self.last is not None and k <= self.last:
                continue
            self._frames.setdefault(k, last[2] + (t_ns - last[2]) * n // span)
            self._missed.add(k)
        self.counts["inferred"] += gap

    def pose(self, epoch: int, frame: int, t_exposure_ns: int, pose: Pose, dropped=()) -> list:
        """A pose, with the frames the tracker dropped since its previous one (``dropped_frames``)."""
        key = (int(epoch), int(frame))
        self._dropped.update((key[0], int(f)) for f in dropped)
        if self.last is not None and key <= self.last:
            self.counts["late"] += 1
            return []
        self._poses[key] = (int(t_exposure_ns), pose)
        return self._due()

    def finish(self) -> list:
        """Every row still waiting (the run has ended)."""
        return self._due(final=True)

    def _due(self, final: bool = False) -> list:
        keys = set(self._frames) | set(self._poses)
        if not keys:
            return []
        if final:
            upto = max(keys)
        else:
            upto = None
            if self._newest is None:  # no frame stream recorded: every pose goes out as it comes
                upto = max(self._poses) if self._poses else None
            else:
                ready = [k for k in self._poses if k <= self._newest[0]]
                if ready:
                    upto = max(ready)
                held = [k for k, t in self._frames.items() if t < self._newest[1] - self.HOLD_NS]
                if held and (upto is None or max(held) > upto):
                    upto = max(held)
            if upto is None:
                return []
        rows = []
        for key in sorted(k for k in keys if k <= upto):
            if key in self._poses:
                t, pose = self._poses.pop(key)
                self._frames.pop(key, None)
                self.counts["tracked"] += 1
            else:
                t = self._frames.pop(key)
                reason = "dropped" if key in self._dropped else "missed" if key in self._missed else "skipped"
                pose = Pose.lost(reason)
                self.counts[reason] += 1
            rows.append((key[0], key[1], t, pose))
        self.counts["rows"] += len(rows)
        self.last = upto
        self._dropped = {k for k in self._dropped if k > upto}
        self._missed = {k for k in self._missed if k > upto}
        return rows


def _close_quietly(f) -> None:
    """Close a file whose last flush may fail (what is still buffered is then lost; the file is closed)."""
    try:
        f.close()
    except OSError:
        pass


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
    epoch : ndarray (F,) int, or None
        The capture start of each frame, where the file has the ``epoch`` column.
    reason : ndarray (F,) str, or None
        Why a row has no pose (:data:`REASONS`; "" in found rows), where the file has the ``reason`` column.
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
    epoch: np.ndarray | None = None
    reason: np.ndarray | None = None

    @property
    def n_bones(self) -> int:
        return int(self.bones.shape[1])

    def __len__(self):
        return int(self.frame.size)

    def pose(self, i: int) -> Pose:
        if not self.found[i]:
            return Pose.lost(str(self.reason[i]) if self.reason is not None else "not found", float(self.confidence[i]))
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

    A torn last row (a final line without its newline that does not parse: the writer was killed or
    the disk filled mid-row) is dropped with a warning naming the file. A sidecar that is not a JSON
    object is ignored with a warning (the CSV alone has N and the times); ``sidecar`` is then ``{}``,
    as when there is no sidecar.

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
    body, tail = _split_torn(text)
    reader = csv.reader(io.StringIO(body if body else tail))
    try:
        header = next(reader)
    except StopIteration:
        raise PosesError(f"{path}: empty file, expected a header row") from None
    except csv.Error as exc:
        raise PosesError(f"{path}: line 1: {exc}") from None
    bone_cols = [c for c in header if c.startswith("bone_rad_")]
    n_bones = len(bone_cols)
    with_epoch, with_reason = "epoch" in header, "reason" in header
    expected = columns(n_bones, epoch=with_epoch, reason=with_reason)
    if header != expected:
        missing = [c for c in expected if c not in header]
        extra = [c for c in header if c not in expected]
        what = f"missing {missing[:3]}" if missing else f"unexpected {extra[:3]}" if extra else "columns out of order"
        raise PosesError(f"{path}: line 1: not a Poses CSV header ({what})")
    if n_bones < 1:
        raise PosesError(f"{path}: line 1: no bone_rad_ columns")
    # the optional columns are read apart (reason is text, epoch a whole number); the rest as numbers
    i_epoch = 1 if with_epoch else None
    i_reason = expected.index("reason") if with_reason else None
    rows, epochs, reasons = [], [], []

    def parse(lineno, row):
        rows.append(_parse_row(path, lineno, row, expected, i_epoch, i_reason))
        if with_epoch:
            epochs.append(int(row[i_epoch]))
        if with_reason:
            reasons.append(row[i_reason])

    lineno = 1
    try:
        for lineno, row in enumerate(reader, start=2):
            if row:
                parse(lineno, row)
    except csv.Error as exc:
        raise PosesError(f"{path}: line {lineno}: {exc}") from None
    if body and tail:
        lineno = body.count("\n") + 1 if body.endswith("\n") else body.count("\r") + 1
        try:
            parse(lineno, next(csv.reader([tail])))
        except (PosesError, csv.Error, StopIteration) as exc:
            why = str(exc).removeprefix(f"{path}: line {lineno}: ") or "no values"
            log.warning("%s: line %d: dropped a torn last row (no newline, %s)", path, lineno, why)
    numeric = [j for j, c in enumerate(expected) if c not in ("epoch", "reason")]
    arr = np.array(rows, dtype=float).reshape(-1, len(expected))[:, numeric]
    sidecar = _read_sidecar(sidecar_path(path), path)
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
        epoch=np.array(epochs, dtype=np.int64) if with_epoch else None,
        reason=np.array(reasons, dtype=str) if with_reason else None,
    )


def _split_torn(text: str) -> tuple[str, str]:
    """Split a CSV's text into its whole lines and a last line without its newline ("" when there is none)."""
    if text.endswith(("\n", "\r")):
        return text, ""
    cut = max(text.rfind("\n"), text.rfind("\r")) + 1
    return text[:cut], text[cut:]


def _parse_row(path: Path, lineno: int, row: list[str], expected: list[str], i_epoch=None, i_reason=None) -> np.ndarray:
    """One data row's values (NaN where empty, and in the ``epoch`` and ``reason`` cells, which are
    checked here and read by the caller); PosesError naming the file, line and column when malformed."""
    if len(row) != len(expected):
        raise PosesError(f"{path}: line {lineno}: expected {len(expected)} values, got {len(row)}")
    values = np.full(len(expected), np.nan)
    first_geometric = expected.index("confidence") + 1
    for j, cell in enumerate(row):
        if j == i_reason:
            continue
        if cell == "":
            if j < first_geometric:
                raise PosesError(f"{path}: line {lineno}: column {expected[j]} is empty")
            continue
        if j == i_epoch:
            if not cell.lstrip("-").isdigit():
                raise PosesError(f"{path}: line {lineno}: column epoch: expected a whole number, got {cell[:30]!r}")
            continue
        try:
            values[j] = float(cell)
        except ValueError:
            raise PosesError(f"{path}: line {lineno}: column {expected[j]}: not a number: {cell[:30]!r}") from None
    if not (math.isfinite(values[0]) and values[0] == round(values[0])):
        raise PosesError(f"{path}: line {lineno}: column frame: expected a whole number, got {row[0][:30]!r}")
    i_found = expected.index("found")
    if values[i_found] not in (0.0, 1.0):
        raise PosesError(f"{path}: line {lineno}: column found: expected 0 or 1")
    if i_reason is not None:
        allowed = ("",) if values[i_found] == 1.0 else REASONS
        if row[i_reason] not in allowed:
            raise PosesError(f"{path}: line {lineno}: column reason: expected "
                             + ("nothing in a found row" if values[i_found] == 1.0 else f"one of {', '.join(REASONS)}")
                             + f", got {row[i_reason][:30]!r}")
    if values[i_found] == 1.0 and not np.isfinite(values[first_geometric:]).all():
        j = first_geometric + int(np.argmax(~np.isfinite(values[first_geometric:])))
        what = "is empty" if row[j] == "" else f"is not finite ({row[j][:30]!r})"
        raise PosesError(f"{path}: line {lineno}: column {expected[j]} {what} in a found row")
    return values


def _read_sidecar(sp: Path, csv_path: Path) -> dict:
    """The sidecar as a dict: {} when there is none, or (with a warning) when it is not a JSON object."""
    try:
        text = sp.read_text()
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        why = f"cannot read ({exc.strerror})" if isinstance(exc, OSError) else "not text"
    else:
        try:
            sidecar = json.loads(text)
        except json.JSONDecodeError as exc:
            why = f"not valid JSON ({exc})"
        else:
            if isinstance(sidecar, dict):
                return sidecar
            why = "not a JSON object"
    log.warning("%s: %s; ignored, %s is read without it (N from its header; fps, source and bone lengths "
                "unknown: rewrite the sidecar to have them)", sp, why, csv_path.name)
    return {}
