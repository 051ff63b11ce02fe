"""The session folder: everything one run of the rig leaves behind (ARCHITECTURE.md, Files).

``sessions/<date-time>/`` (or ``--record DIR``) holds:

- ``config.toml`` — the effective config; ``version.txt`` — the software version; ``calibration.toml``;
- ``logs/<node>.log`` — every node's log lines;
- ``poses.csv`` (+ ``poses.json``) — the live pose stream as a Poses CSV with the ``epoch`` and
  ``reason`` columns (frames keyed on (epoch, frame): a restarted camera counts from 0 again), ``t_s``
  the exposure time from the start of the run;
- ``stimulus.csv`` — ``t_show_ns, frame, x_mm, y_mm, depth_mm, heading, behaviour, bend_00 .. bend_{N-2}``,
  what ``playback`` replays as a yoked control;
- ``shown.csv`` — ``t_shown_ns, frame, stimulus_seq, refresh, missed``; with several displays
  (``[rig] displays``) one ``stimulus.NAME.csv`` and ``shown.NAME.csv`` per display instead;
- ``control.csv`` — behaviour switches and other commands;
- ``stats.jsonl`` — every node's stats messages; ``latency.json`` — the latency histogram and figures;
- ``summary.json`` — when (wall clock), whether it went well (``status``), counts and figures, each with
  the span it covers (:mod:`rig.session_summary`); ``report.html`` with its PNGs — the same as plots
  (:mod:`rig.report`); and, when recording is on, the video.

A stream's file is made with its first message, so a run that fails before its first frame leaves its
config, logs and ``summary.json`` saying why, and no empty CSVs.

Every stream (the CSVs and ``stats.jsonl``) is flushed to the kernel as each message is recorded, so a
killed run (SIGKILL, OOM: not a power cut, nothing is fsynced) leaves every row, at most the last one
torn (:func:`rig.poses.read_poses` drops it). Measured on the 2-core development machine (ext4), a
rig-second of 549 messages (200 poses, 200 stimuli, 144 shown, 5 stats) costs 7.3-8.3 ms of CPU to
record, of which flushing per message is 0.4-1.0 ms (0.1 % of a core) more than flushing every 0.5 s;
``flush_s`` > 0 buys that back for a slow filesystem, losing at most that much of the streams on a kill.
``poses.json`` (its ``frames``: the rows flushed) is rewritten atomically every ``sidecar_s`` (5 s), so
after a kill it is at most that far behind. Logs are line-buffered.

A file that cannot be written (disk full, quota, I/O error) is a :class:`SessionError`, one line naming
it; the other files go on. (Over 400 lines: every file of the folder and its failure handling in one place.)
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import time
from pathlib import Path
from time import monotonic_ns

from rig import version
from rig.errors import VfishError
from rig.session_summary import Clock, LatencySeries, readable
from rig.poses import LiveRows, Pose, PosesError, PosesWriter, replace_text

FLUSH_S = 0.0  # every message: measured cheap (module docstring)
SIDECAR_S = 5.0


class SessionError(VfishError, OSError):
    """A session file cannot be written or closed (disk full, quota, I/O error); one line naming the file(s).

    Also an ``OSError`` with the failed call's ``errno``.
    """


def _session_error(message: str, errno: int | None) -> SessionError:
    err = SessionError(message)
    err.errno = errno
    return err


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def new_session_dir(base: str | Path = "sessions", name: str | None = None) -> Path:
    """A fresh ``base/<YYYY-MM-DD_HH-MM-SS>`` folder (suffixed if it exists)."""
    stamp = name or dt.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    path = Path(base) / stamp
    n = 1
    while path.exists():
        n += 1
        path = Path(base) / f"{stamp}_{n}"
    path.mkdir(parents=True)
    return path


def claim_session_dir(path: str | Path) -> Path:
    """The folder a user named for a run's session (``--record DIR``): created, or an empty one.

    Raises
    ------
    SessionError
        The folder holds anything already (another run's record would be overwritten), or cannot be made.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        there = sorted(p.name for p in path.iterdir())
    except OSError as exc:
        raise _session_error(f"{path}: cannot use it as the session folder ({_why(exc)})", exc.errno) from None
    if there:
        shown = ", ".join(there[:3]) + (", ..." if len(there) > 3 else "")
        raise _session_error(f"{path}: not empty ({shown}); a run writes its session into a new or empty folder, "
                             "so that no earlier record is overwritten", None)
    return path


def stimulus_columns(n_bones: int) -> list[str]:
    return ["t_show_ns", "frame", "x_mm", "y_mm", "depth_mm", "heading", "behaviour"] + [
        f"bend_{i:02d}" for i in range(max(0, n_bones - 1))
    ]


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` atomically (a temp file beside it, then ``os.replace``).

    Raises
    ------
    SessionError
        Naming the file; the previous content, if any, is kept.
    """
    path = Path(path)
    try:
        replace_text(path, text)
    except OSError as exc:
        raise _session_error(f"{path}: cannot write ({_why(exc)})", exc.errno) from None


class _Stream:
    """An append-only text file of the record: CSV rows or lines. Writes are buffered; :meth:`flush` flushes.

    The first failed write closes the file and raises :class:`SessionError` naming it; every later
    write raises the same error (the file's end is then whatever reached the disk).
    """

    def __init__(self, path: Path, header: list[str] | None = None):
        self.path = Path(path)
        self.rows = 0
        self.error: SessionError | None = None
        try:
            self.file = open(self.path, "w", newline="")
        except OSError as exc:
            raise _session_error(f"{self.path}: cannot create ({_why(exc)})", exc.errno) from None
        self.writer = csv.writer(self.file)
        if header is not None:
            self._do(self.writer.writerow, header)
            self._do(self.file.flush)

    def _do(self, fn, *args):
        if self.error is not None:
            raise self.error
        try:
            fn(*args)
        except OSError as exc:
            self.error = _session_error(f"{self.path}: cannot write ({_why(exc)})", exc.errno)
            try:
                self.file.close()  # what is still buffered is lost; the file is closed all the same
            except OSError:
                pass
            raise self.error from None

    def write(self, row) -> None:
        """Append one CSV row."""
        self._do(self.writer.writerow, row)
        self.rows += 1

    def write_line(self, line: str) -> None:
        """Append one line (``line`` without its newline)."""
        self._do(self.file.write, line + "\n")
        self.rows += 1

    def flush(self) -> None:
        if not self.file.closed:
            self._do(self.file.flush)

    def close(self) -> None:
        """Flush and close; raises the stream's SessionError if it failed now or before."""
        if not self.file.closed:
            self._do(self.file.close)
        if self.error is not None:
            raise self.error


class SessionRecord:
    """Writes the live streams of a run into its session folder.

    Parameters
    ----------
    path : Path
        The session folder (created).
    config : rig.config.Config
        The effective config (written as ``config.toml``).
    flush_s : float
        0 (default): each message is flushed as it is recorded. > 0: every stream is flushed by the first
        :meth:`add` at least this many seconds after the last flush (and by :meth:`flush` and :meth:`close`);
        the launcher adds every message, stats included (1 Hz per node), so nothing waits much longer.
    sidecar_s : float
        ``poses.json`` is rewritten (atomically, with the rows flushed so far as ``frames``) at a flush at
        least this many seconds after the last rewrite.

    Raises
    ------
    SessionError
        From any method, when a file cannot be written; one line naming it (all of them from
        :meth:`close`). A stream that failed stays failed (its messages raise the same error); the
        others go on.
    """

    def __init__(self, path: Path, config, flush_s: float = FLUSH_S, sidecar_s: float = SIDECAR_S):
        self.path = Path(path)
        self.config = config
        self.n_bones = config.fish.n_bones
        self.flush_s = float(flush_s)
        self.sidecar_s = float(sidecar_s)
        self.t0_ns = None
        self._poses = None
        self._poses_error: SessionError | None = None
        self._logs: dict = {}
        self._streams: dict = {}
        self.counts = {"pose": 0, "stimulus": 0, "shown": 0, "control": 0, "stats": 0}
        self.pose_rows = LiveRows()  # poses.csv: a row per published frame, fed the frame headers and the poses
        self.topics = TopicGaps()  # per topic: messages recorded, and missed (seq gaps), for summary.json
        self.clock = Clock()  # the wall clock beside the monotonic one, for summary.json
        self.series = LatencySeries()  # latency per stage against time, for the report
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            (self.path / "logs").mkdir(exist_ok=True)
        except OSError as exc:
            raise _session_error(f"{self.path}: cannot create the session folder ({_why(exc)})", exc.errno) from None
        write_atomic(self.path / "config.toml", config.to_toml())
        write_atomic(self.path / "version.txt", version.describe() + "\n")
        self._flushed_t = time.monotonic()

    #: the streams other than poses: file -> CSV header (None: JSON lines)
    STREAMS = {"shown.csv": ["t_shown_ns", "frame", "stimulus_seq", "refresh", "missed"], "control.csv": ["t_ns", "command", "args"],
               "stats.jsonl": None}

    def _stream(self, name: str) -> _Stream:
        """The stream ``name``, its file made with its first message."""
        stream = self._streams.get(name)
        if stream is None:
            kind = name.partition(".")[0]  # stimulus.left.csv, shown.left.csv: one display's of several
            header = stimulus_columns(self.n_bones) if kind == "stimulus" else self.STREAMS["shown.csv" if kind == "shown" else name]
            stream = self._streams[name] = _Stream(self.path / name, header)
        return stream

    def _display_file(self, topic: str) -> str:
        """``stimulus.csv``/``shown.csv`` of a rig with one display; ``stimulus.NAME.csv``/``shown.NAME.csv``
        each with several (``[rig] displays``)."""
        kind, _, display = topic.partition(".")
        return f"{kind}.{display}.csv" if display and len(self.config.rig.displays) > 1 else f"{kind}.csv"

    def write_calibration(self, text: str) -> None:
        """The run's ``calibration.toml`` (its text, :meth:`rig.calibration.Calibration.to_toml`)."""
        write_atomic(self.path / "calibration.toml", text)

    def log_line(self, node: str, line: str) -> None:
        path = self.path / "logs" / f"{node}.log"
        try:
            f = self._logs.get(node)
            if f is None:
                f = self._logs[node] = open(path, "a", buffering=1)
            f.write(line.rstrip("\n") + "\n")
        except OSError as exc:
            raise _session_error(f"{path}: cannot write ({_why(exc)})", exc.errno) from None

    def add(self, msg) -> None:
        """Record one message of the pose, stimulus, shown, control or stats topics."""
        kind, h = msg.kind, msg.header
        if kind != "control":  # control messages come from every sender at once, each with its own seq
            self.topics.add(msg.topic, h.get("seq"))
        if kind in ("frame", "pose", "stimulus", "shown"):  # each stage's latency against time, for the report
            self.series.add(h["t"], h["frame"], h.get("epoch", 0))
        if kind == "frame":  # a published frame: its row waits for its pose, or says why it has none
            t = h["t"]
            self._poses_do(self._write_rows, self.pose_rows.frame(h.get("epoch", 0), h["frame"], t.get("exposure", t.get("captured", 0)),
                                                                  h.get("seq")))
            return
        if kind == "pose":
            self._add_pose(h)
            stream = None
        elif kind == "stimulus":
            bends = list(h["bends"])[: max(0, self.n_bones - 1)]
            bends += [""] * (max(0, self.n_bones - 1) - len(bends))
            stream = self._stream(self._display_file(msg.topic))
            stream.write([h["t_show"], h["frame"], h["x_mm"], h["y_mm"], h["depth_mm"], h["heading"], h["behaviour"], *bends])
        elif kind == "shown":
            stream = self._stream(self._display_file(msg.topic))
            stream.write([h["t"].get("shown", ""), h["frame"], h["stimulus_seq"], h["refresh"], h["missed"]])
        elif kind == "control":
            stream = self._stream("control.csv")
            stream.write([h["t"].get("sent", ""), h["command"], json.dumps(h.get("args", {}))])
            stream.flush()
        elif kind == "stats":
            stream = self._stream("stats.jsonl")
            # stamped on arrival (stats carry no time of their own), for the report's frames per second
            stream.write_line(json.dumps({"topic": msg.topic, "t_received_ns": monotonic_ns(), **{k: v for k, v in h.items() if k not in ("v",)}}))
        else:
            return
        self.counts[kind] += 1
        if self.flush_s <= 0:
            if stream is not None:  # a pose is flushed by its writer (flush_every=1)
                stream.flush()
        elif time.monotonic() - self._flushed_t >= self.flush_s:
            self.flush()

    def _add_pose(self, h) -> None:
        t = h["t"]
        pose = Pose.from_fields(h)
        if pose.found and (len(pose.bones) != self.n_bones or len(pose.midline) != 21):
            pose = Pose.lost("pose does not match the [fish] bone chain", pose.confidence)
        rows = self.pose_rows.pose(h.get("epoch", 0), h["frame"], t.get("exposure", 0), pose, h.get("dropped_frames") or ())
        self._poses_do(self._write_rows, rows)

    def _write_rows(self, rows) -> None:
        """Write the pose rows that are due (:class:`rig.poses.LiveRows`), ``t_s`` from the first exposure."""
        for epoch, frame, t_exposure, pose in rows:
            if self.t0_ns is None:
                self.t0_ns = t_exposure
            self._write_pose(epoch, frame, (t_exposure - self.t0_ns) / 1e9, pose)

    def pose_summary(self) -> dict:
        """Write the pose rows still waiting (the run is over), and say how many frames have no pose and why
        (for summary.json)."""
        if self._poses_error is None:
            self._poses_do(self._write_rows, self.pose_rows.finish())
        c = self.pose_rows.counts
        return {"rows": c["rows"], "with_pose": c["tracked"], "skipped": c["skipped"], "dropped": c["dropped"],
                "missed": c["missed"], "inferred": c["inferred"], "unplaced": c["unplaced"],
                "note": "poses.csv has a row per published frame; the live loop takes the newest frame, so a row says "
                        "skipped where it took a newer one and dropped where the frame's ring slot was rewritten before it "
                        "was read: vfish track on the recording gives every frame. inferred: rows made for frames whose "
                        "message the session did not receive (a seq gap), missed where no pose came for them either; "
                        "unplaced: frames not received where the camera also skipped numbers, so no row could be placed"}

    def recorded_summary(self) -> dict:
        """Per topic, the messages recorded and those missed (``seq`` gaps), for summary.json's ``recorded``."""
        return self.topics.summary()

    def _write_pose(self, epoch, frame, t_s, pose) -> None:
        if self._poses is None:
            self._poses = PosesWriter(
                self.path / "poses.csv", self.n_bones, flush_every=1 if self.flush_s <= 0 else None, sidecar_s=self.sidecar_s,
                sidecar={"source": "live", "n_bones": self.n_bones, "bone_fractions": self.config.fish.fractions.tolist(),
                         "fps": self.config.capture.fps, "version": version.describe()},
                epoch=True, reason=True,
            )
        self._poses.write(frame, t_s, pose, epoch=epoch)

    def _poses_do(self, fn, *args) -> None:
        """Run a PosesWriter call; its failure (a PosesWriteError) becomes this record's SessionError."""
        if self._poses_error is not None:
            raise self._poses_error
        try:
            fn(*args)
        except PosesError as exc:
            if not isinstance(exc, OSError):
                raise
            self._poses_error = _session_error(str(exc), exc.errno)
            if self._poses is not None:
                try:
                    self._poses.close()
                except PosesError:
                    pass
            raise self._poses_error from None

    def flush(self) -> None:
        """Flush every stream (and rewrite ``poses.json`` if ``sidecar_s`` has passed); each is tried.

        Raises
        ------
        SessionError
            Naming every file that failed now.
        """
        self._flushed_t = time.monotonic()
        failures = []
        for stream in self._streams.values():
            if stream.error is None:
                try:
                    stream.flush()
                except SessionError as exc:
                    failures.append(exc)
        if self._poses is not None and self._poses_error is None:
            try:
                self._poses_do(self._poses.flush)
            except SessionError as exc:
                failures.append(exc)
        _raise_all(failures, f"{self.path}: cannot flush")

    def write_json(self, name: str, content: dict) -> None:
        write_atomic(self.path / name, json.dumps(content, indent=2) + "\n")

    def write_summary(self, summary: dict, status: str) -> dict:
        """Write ``summary.json`` as a biologist reads it (:func:`rig.session_summary.readable`: wall
        clock, ``status``, spans, rounding) and ``report.html`` with its plots (:mod:`rig.report`) beside
        it; returns the summary written. A report that cannot be drawn is named in the summary's
        ``report`` and in the raised error's place: the summary is what must not be lost.

        ``status``: ``ok`` or what failed (:func:`rig.session_summary.run_status`).
        """
        frames = summary.get("stages", {}).get("capture", {}).get("counts", {}).get("published", self.counts["pose"])
        summary = {**summary, "recorded": self.recorded_summary()}
        out = readable(summary, self.clock, status, int(frames or 0))
        self.write_json("summary.json", out)
        try:
            self.flush()
            from rig.report import write_report

            exposures = [s[0][0] for s in self.series.samples.values() if s]
            write_report(self.path, out, self.series.samples, min(exposures) if exposures else None,
                         frame_size=(self.config.capture.width, self.config.capture.height), fps=self.config.capture.fps)
        except Exception as exc:  # a plot that fails must not cost the run its summary
            out["report"] = f"not written: {type(exc).__name__}: {exc}"
            self.write_json("summary.json", out)
        return out

    def close(self) -> None:
        """Close every file, each in its own try.

        Raises
        ------
        SessionError
            One line naming every file that failed, now or earlier in the run.
        """
        failures = []
        if self._poses_error is None:
            try:
                self._poses_do(self._write_rows, self.pose_rows.finish())
            except SessionError as exc:
                failures.append(exc)
        if self._poses_error is not None:
            if self._poses_error not in failures:
                failures.append(self._poses_error)
        elif self._poses is not None:
            try:
                self._poses_do(self._poses.close)
            except SessionError as exc:
                failures.append(exc)
        for stream in self._streams.values():
            try:
                stream.close()
            except SessionError as exc:
                failures.append(exc)
        for node, f in self._logs.items():
            try:
                f.close()
            except OSError as exc:
                failures.append(_session_error(f"{self.path / 'logs' / (node + '.log')}: cannot write ({_why(exc)})", exc.errno))
        _raise_all(failures, f"{self.path}: the session is incomplete")


class TopicGaps:
    """Per topic, the messages a session received and the ones it missed, from gaps in the header's ``seq``
    (a per-topic counter of its publisher): a publisher drops at its high-water mark when the machine
    stalls, and what was dropped must be counted, never silently lost. A ``seq`` that goes back is a
    restarted publisher (counted in ``restarts``; its ``seq`` starts again)."""

    def __init__(self):
        self._topics: dict = {}  # topic -> [received, missed, restarts, last seq]

    def add(self, topic: str, seq) -> int:
        """Count a message of ``topic``; returns how many of the topic were missed just before it."""
        c = self._topics.setdefault(topic, [0, 0, 0, None])
        c[0] += 1
        gap = 0
        if seq is not None:
            seq = int(seq)
            if c[3] is not None:
                if seq <= c[3]:
                    c[2] += 1
                else:
                    gap = seq - c[3] - 1
                    c[1] += gap
            c[3] = seq
        return gap

    def missed(self, prefix: str = "") -> int:
        return sum(c[1] for t, c in self._topics.items() if t.startswith(prefix))

    def summary(self) -> dict:
        """``{"missed": total, "topics": {topic: {"received", "missed", "restarts"}}, "note"}``."""
        topics = {t: {"received": c[0], "missed": c[1], "restarts": c[2]} for t, c in sorted(self._topics.items())}
        return {"missed": self.missed(), "topics": topics,
                "note": "messages of each topic the session received, and missed: gaps in the publisher's seq, lost "
                        "when the machine stalled (a missed stimulus or shown has no row; a missed frame's row is "
                        "inferred in poses.csv, see poses); what a publisher sent before the session joined is not counted"}


def _raise_all(failures: list, what: str) -> None:
    """Raise the one failure, or one SessionError naming them all."""
    if len(failures) == 1:
        raise failures[0]
    if failures:
        raise _session_error(f"{what}: {len(failures)} files failed: " + "; ".join(map(str, failures)), failures[0].errno)
