"""One trial as it runs: its clock, the phase due, its samples, its switches and the files it leaves.

No sockets: :class:`trials.node.TrialsNode` feeds it poses and stimuli from the wire; ``vfish trial
rescore`` feeds it a Poses CSV. Times are seconds from the trial's start: the first frame with the fish found at least ``[trials]
start_after_s`` after the exposure of camera frame 0 of the capture start the trial saw first (frame
0's exposure is estimated from the first frame seen and the camera period, so a trials node that joins
a few frames late keeps the camera's clock; the wait lets the tracker settle before the trial begins).
Frames before the start are not scored.

Files (in the session folder): ``trials.csv`` (one row per phase and zone, :data:`trials.scoring.COLUMNS`),
``trial.json`` (the protocol's name, the schedule row, the timeline, the zones, every switch, the
per-phase figures), ``switches.csv`` (each display switch: when it was due, the camera frame of the
newest pose when it was sent, the camera frame of the first stimulus that showed it, and the
animator's answer; where the protocol has looks, the look sent to the display, the camera frame of
the first refresh the display drew it at (its ``shown`` message), and the display's answer),
``trial_samples.csv`` (frame, t_s, head in tank mm), ``trial.png`` (:mod:`trials.pictures`) and, for
looks with a texture of their own, a copy of each image in ``looks/`` (trial.json names them).

Memory and CPU stay flat however long the trial: each phase is scored as its frames come
(:class:`trials.scoring.PhaseTally`, the figures of :func:`trials.scoring.score_trial` to the last bit),
and the samples go to ``trial_samples.csv`` as they come (``samples_path``, the session's file, so a
crash keeps them; else a temporary file), from which the picture is drawn at the end.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
from array import array
from pathlib import Path

import numpy as np

from trials import pictures, scoring
from trials.protocol import Protocol, preference_pair, schedule, timeline
from trials.zones import Zone, default_zones, membership

#: poses kept before they are scored and written in one go (bounds the memory between live figures)
BATCH = 1000
#: the columns of trial_samples.csv
SAMPLE_COLUMNS = ["frame", "t_s", "head_x_mm", "head_y_mm"]


def zones_for(protocol: Protocol, calibration, body_length_mm: float) -> list[Zone]:
    """The protocol's zones, or the default ones (:func:`trials.zones.default_zones`)."""
    if protocol.zones:
        return [Zone(z.name, z.points, z.display) for z in protocol.zones]
    return default_zones(calibration, protocol.displays, body_length_mm)


class TrialRun:
    """Trial ``trial`` of ``protocol``: what is due when, and what the fish did.

    Parameters
    ----------
    protocol : trials.protocol.Protocol
    trial : int
        Row of the schedule (1-based).
    seconds : float
        Scale the phases to this total (0: as written).
    calibration : rig.calibration.Calibration
        Camera px -> tank mm, and the displays (for the default zones).
    body_length_mm : float
        ``[fish] length_mm`` (the default choice zones' depth).
    period_s : float
        The camera's frame period.
    start_s : float
        The trial's start after camera frame 0 (``[trials] start_after_s``).
    samples_path : path or None
        Where trial_samples.csv is written as the samples come (None: a temporary file that
        :meth:`write` copies into its folder). ``phases`` and this may be replaced before the first sample.
    """

    def __init__(self, protocol: Protocol, trial: int, seconds: float, calibration, body_length_mm: float, period_s: float,
                 start_s: float = 0.0, samples_path=None):
        self.protocol = protocol
        self.trial = int(trial)
        self.row = schedule(protocol)[self.trial - 1] if 1 <= self.trial <= protocol.trials else None
        self.phases = timeline(protocol, self.trial, seconds)
        self.calibration = calibration
        self.zones = zones_for(protocol, calibration, body_length_mm)
        self.pair = preference_pair(protocol)
        self.period_s = float(period_s)
        self.start_s = float(start_s)
        self.t0_ns = None  # the trial's start (exposure ns)
        self.frame0_ns = None  # camera frame 0's exposure (ns)
        self.epoch = None
        self.current = -1  # index of the phase whose switches were sent
        self.frames = 0  # samples taken (frames from the trial's start)
        self.samples_path = samples_path
        self._batch: list = []  # (frame, t_s, head px or None) not yet scored and written
        self.batch = BATCH
        self._tallies = None  # per phase, its figures so far (made at the first sample)
        self._file = None  # trial_samples.csv being written
        self._written = None  # trial_samples.csv once the trial's files are written
        self.switches: list[dict] = []
        self._pending: dict = {}  # display -> the switch waiting for a stimulus that shows it
        self._pending_look: dict = {}  # display -> the switch waiting for a refresh that draws its look

    @property
    def duration_s(self) -> float:
        return self.phases[-1].t1

    # -- the clock -----------------------------------------------------------------------------
    def clock(self, frame: int, exposure_ns: int, epoch: int = 0, found: bool = True) -> float:
        """Seconds from the trial's start of a frame's exposure, negative before it. The trial starts at
        the first frame with the fish found at least ``start_s`` after camera frame 0 (whose exposure
        the first call estimates)."""
        if self.t0_ns is None:
            if self.frame0_ns is None:
                self.frame0_ns = int(exposure_ns - round(frame * self.period_s * 1e9))
                self.epoch = epoch
            camera_s = (exposure_ns - self.frame0_ns) / 1e9
            if camera_s < self.start_s or not found:
                return min(camera_s - self.start_s, -1e-9)
            self.t0_ns = int(exposure_ns)
        return (exposure_ns - self.t0_ns) / 1e9

    @property
    def camera_start_s(self):
        """When the trial started, in seconds after camera frame 0 (None before it)."""
        if self.t0_ns is None or self.frame0_ns is None:
            return None
        return (self.t0_ns - self.frame0_ns) / 1e9

    def due(self, t_s: float) -> list:
        """The phases that began by ``t_s`` and whose switches have not been sent, oldest first; each
        is marked sent."""
        out = []
        while self.current + 1 < len(self.phases) and t_s >= self.phases[self.current + 1].t0:
            self.current += 1
            out.append(self.phases[self.current])
        return out

    def finished(self, t_s: float) -> bool:
        return t_s >= self.duration_s

    # -- what happened ---------------------------------------------------------------------------
    def add_pose(self, frame: int, t_s: float, head_px) -> None:
        """One camera frame's pose: ``head_px`` (x, y) image px, or None where the fish was not found;
        frames before the trial's start are left out."""
        if t_s < 0:
            return
        if self._written is not None:
            raise RuntimeError(f"trial {self.trial}: a pose after the trial's files were written")
        self._batch.append((int(frame), float(t_s), None if head_px is None else (float(head_px[0]), float(head_px[1]))))
        self.frames += 1
        if len(self._batch) >= self.batch:
            self._score_batch()

    def _score_batch(self) -> None:
        """Score the poses taken since the last batch and append them to trial_samples.csv."""
        if self._tallies is None:
            self._tallies = [scoring.PhaseTally(p, self.zones, self.period_s) for p in self.phases]
        if not self._batch:
            return
        batch, self._batch = self._batch, []
        head = np.full((len(batch), 2), math.nan)
        at = [i for i, b in enumerate(batch) if b[2] is not None]
        if at:
            head[at] = self.calibration.px_to_mm(np.array([batch[i][2] for i in at], float))
        inside = membership(self.zones, head)
        found = np.all(np.isfinite(head), axis=1)
        rows = []
        for (frame, t, _), mm, zin, ok in zip(batch, head.tolist(), inside.tolist(), found.tolist()):
            for tally in self._tallies:
                if tally.phase.t0 <= t < tally.phase.t1:
                    tally.add(t, mm if ok else None, zin if ok else None)
            x, y = mm
            rows.append([frame, f"{t:.6f}", "" if math.isnan(x) else f"{x:.4f}", "" if math.isnan(y) else f"{y:.4f}"])
        if self._file is None:
            if self.samples_path is None:
                self._file = tempfile.TemporaryFile("w+", newline="")
            else:
                Path(self.samples_path).parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.samples_path, "w+", newline="")
            csv.writer(self._file).writerow(SAMPLE_COLUMNS)
        csv.writer(self._file).writerows(rows)
        self._file.flush()

    def sent(self, phase, display: str, stimulus: str, frame: int, t_s: float, look: str | None = None) -> dict:
        """A switch of ``display`` to ``stimulus`` for ``phase`` was sent when the newest pose was ``frame``,
        with ``look`` to the display (None: no look sent); returns its record (its ``answer`` is the
        animator's, ``look_answer`` the display's, set when they come)."""
        record = {"phase": phase.name, "display": display, "stimulus": stimulus, "due_s": round(phase.t0, 6),
                  "sent_s": round(t_s, 6), "sent_frame": int(frame), "shown_frame": None, "shown_s": None, "answer": None,
                  "look": look, "look_frame": None, "look_s": None, "look_answer": None}
        self.switches.append(record)
        self._pending[display] = record
        if look is not None:
            self._pending_look[display] = record
        return record

    def looked(self, display: str, look: str, frame: int, t_s: float | None) -> None:
        """A refresh of ``display`` drew ``look`` (its ``shown`` message, descending from camera frame
        ``frame``): the first one after a look was sent is when it took effect."""
        record = self._pending_look.get(display)
        if record is not None and record["look"] == look:
            record["look_frame"] = int(frame)
            record["look_s"] = None if t_s is None else round(t_s, 6)
            del self._pending_look[display]

    def shown(self, display: str, stimulus: str, frame: int, t_s: float | None) -> None:
        """A stimulus of ``display`` showing ``stimulus`` (descending from camera frame ``frame``): the
        first one after a switch is when it took effect."""
        record = self._pending.get(display)
        if record is not None and record["stimulus"] == stimulus:
            record["shown_frame"] = int(frame)
            record["shown_s"] = None if t_s is None else round(t_s, 6)
            del self._pending[display]

    # -- the figures -------------------------------------------------------------------------------
    def samples(self):
        """Every sample so far, as trial_samples.csv holds it: exposure times (s) and head points (tank
        mm, NaN where untracked); (n,), (n, 2)."""
        self._score_batch()
        t, xy = array("d"), array("d")
        f = open(self._written, newline="") if self._written is not None else self._file
        if f is not None:
            f.seek(0)
            reader = csv.reader(f)
            next(reader, None)
            nan = math.nan
            for _, ti, x, y in reader:
                t.append(float(ti))
                xy.append(float(x) if x else nan)
                xy.append(float(y) if y else nan)
            if f is self._file:
                f.seek(0, 2)
            else:
                f.close()
        return np.frombuffer(t, float), np.frombuffer(xy, float).reshape(-1, 2)

    def phase_rows(self, index: int) -> list[dict]:
        """Phase ``index``'s rows of trials.csv so far (the live figures: no rescoring)."""
        self._score_batch()
        return self._tallies[index].rows(self.pair, self.trial)

    def rows(self) -> list[dict]:
        """Every phase's rows of trials.csv so far (:func:`trials.scoring.score_trial` of the samples)."""
        return [row for i in range(len(self.phases)) for row in self.phase_rows(i)]

    def summary(self, rows=None) -> dict:
        rows = self.rows() if rows is None else rows
        phases = []
        for p in self.phases:
            mine = [r for r in rows if r["phase"] == p.name]
            phases.append({"phase": p.name, "t0_s": p.t0, "t1_s": p.t1, "show": p.show,
                           "preference_index": mine[0]["preference_index"] if mine else None,
                           "distance_mm": mine[0]["distance_mm"] if mine else 0.0,
                           "untracked_s": mine[0]["untracked_s"] if mine else p.seconds,
                           "time_in_zone_s": {r["zone"]: r["time_in_zone_s"] for r in mine}})
        return {"protocol": self.protocol.name, "protocol_file": Path(self.protocol.source).name, "trial": self.trial,
                "schedule_row": self.row, "preference": list(self.pair), "period_s": self.period_s,
                "t0_ns": self.t0_ns, "epoch": self.epoch, "start_after_s": self.start_s, "camera_start_s": self.camera_start_s,
                "frames": self.frames, "zones": [{"name": z.name, "display": z.display, "rest": z.rest,
                                                       "points_mm": [list(p) for p in z.points]} for z in self.zones],
                "switches": self.switches, "phases": phases,
                "looks": {n: {**look.spec(), "copy": f"looks/{n}{Path(look.texture).suffix}" if look.texture else ""}
                          for n, look in self.protocol.looks.items()}}

    def write(self, out_dir, prefix: str = "") -> dict:
        """Write trials.csv, trial.json, switches.csv, trial_samples.csv and trial.png into ``out_dir``
        (``prefix`` before each name); returns the summary."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        rows = self.rows()
        write_rows(out / f"{prefix}trials.csv", rows)
        with open(out / f"{prefix}switches.csv", "w", newline="") as f:
            w = csv.DictWriter(f, SWITCH_COLUMNS)
            w.writeheader()
            w.writerows({k: ("" if v is None else v) for k, v in s.items()} for s in self.switches)
        self._finish_samples(out / f"{prefix}trial_samples.csv")
        summary = self.summary(rows)
        for look in summary["looks"].values():  # the images the displays drew, for the methods
            if look["copy"] and not (out / look["copy"]).exists():
                try:
                    (out / "looks").mkdir(exist_ok=True)
                    shutil.copyfile(look["texture"], out / look["copy"])
                except OSError:  # gone since the trial started: the scores are written all the same
                    look["copy"] = ""
        (out / f"{prefix}trial.json").write_text(json.dumps(summary, indent=2) + "\n")
        t, head = self.samples()
        meta = " ".join(f"{k}={v}" for k, v in (self.row or {}).items() if k not in ("trial", "mirrored") and v != "")
        pictures.trial_picture(out / f"{prefix}trial.png", t, head, self.phases, self.zones, self.calibration.tank_mm,
                               title=f"{self.protocol.name}: trial {self.trial}{' (mirrored)' if self.row and self.row['mirrored'] else ''} {meta}")
        return summary


    def _finish_samples(self, path: Path) -> None:
        """Close trial_samples.csv, copied to ``path`` where it was written elsewhere."""
        self._score_batch()
        if self._written is not None:
            if Path(self._written).resolve() != path.resolve():
                shutil.copyfile(self._written, path)
            self._written = path
            return
        if self._file is None:  # no sample
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(SAMPLE_COLUMNS)
        elif self.samples_path is not None and Path(self.samples_path).resolve() == path.resolve():
            self._file.close()
        else:
            self._file.seek(0)
            with open(path, "w", newline="") as f:
                shutil.copyfileobj(self._file, f)
            self._file.close()
        self._file, self._written = None, path


#: the columns of switches.csv (``look`` empty with a ``look_answer``: the display's own look; without one:
#: no look was sent, as for a blank screen or a protocol without looks)
SWITCH_COLUMNS = ["phase", "display", "stimulus", "due_s", "sent_s", "sent_frame", "shown_frame", "shown_s", "answer",
                  "look", "look_frame", "look_s", "look_answer"]


def write_rows(path, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, scoring.COLUMNS)
        w.writeheader()
        w.writerows(scoring.format_row(r) for r in rows)
