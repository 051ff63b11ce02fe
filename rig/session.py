"""The session folder: everything one run of the rig leaves behind (ARCHITECTURE.md, Files).

``sessions/<date-time>/`` (or ``--record DIR``) holds:

- ``config.toml`` — the effective config; ``version.txt`` — the software version; ``calibration.json``;
- ``logs/<node>.log`` — every node's log lines;
- ``poses.csv`` (+ ``poses.json``) — the live pose stream as a Poses CSV, ``t_s`` the exposure time
  from the start of the run;
- ``stimulus.csv`` — ``t_show_ns, frame, x_mm, y_mm, depth_mm, heading, behaviour, bend_00 .. bend_{N-2}``,
  what ``playback`` replays as a yoked control;
- ``shown.csv`` — ``t_shown_ns, frame, stimulus_seq, refresh, missed``;
- ``control.csv`` — behaviour switches and other commands;
- ``stats.jsonl`` — every node's stats messages; ``latency.json`` — the latency histogram and figures;
- ``summary.json`` — counts and figures at the end; and, when recording is on, the video.

Every CSV is flushed as it goes, so a killed run leaves whole rows.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
from pathlib import Path

from rig import version
from rig.poses import Pose, PosesWriter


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


def stimulus_columns(n_bones: int) -> list[str]:
    return ["t_show_ns", "frame", "x_mm", "y_mm", "depth_mm", "heading", "behaviour"] + [
        f"bend_{i:02d}" for i in range(max(0, n_bones - 1))
    ]


class _CsvStream:
    def __init__(self, path: Path, header: list[str]):
        self.file = open(path, "w", newline="")
        self.writer = csv.writer(self.file)
        self.writer.writerow(header)
        self.rows = 0

    def write(self, row):
        self.writer.writerow(row)
        self.rows += 1
        if self.rows % 50 == 0:
            self.file.flush()

    def close(self):
        if not self.file.closed:
            self.file.close()


class SessionRecord:
    """Writes the live streams of a run into its session folder.

    Parameters
    ----------
    path : Path
        The session folder (created).
    config : rig.config.Config
        The effective config (written as ``config.toml``).
    """

    def __init__(self, path: Path, config):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / "logs").mkdir(exist_ok=True)
        self.config = config
        self.n_bones = config.fish.n_bones
        (self.path / "config.toml").write_text(config.to_toml())
        (self.path / "version.txt").write_text(version.describe() + "\n")
        self.t0_ns = None
        self._poses = None
        self._stimulus = _CsvStream(self.path / "stimulus.csv", stimulus_columns(self.n_bones))
        self._shown = _CsvStream(self.path / "shown.csv", ["t_shown_ns", "frame", "stimulus_seq", "refresh", "missed"])
        self._control = _CsvStream(self.path / "control.csv", ["t_ns", "command", "args"])
        self._stats = open(self.path / "stats.jsonl", "w")
        self._logs: dict = {}
        self.counts = {"pose": 0, "stimulus": 0, "shown": 0, "control": 0, "stats": 0}

    def write_calibration(self, calibration: dict) -> None:
        (self.path / "calibration.json").write_text(json.dumps(calibration, indent=2) + "\n")

    def log_line(self, node: str, line: str) -> None:
        f = self._logs.get(node)
        if f is None:
            f = self._logs[node] = open(self.path / "logs" / f"{node}.log", "a", buffering=1)
        f.write(line.rstrip("\n") + "\n")

    def add(self, msg) -> None:
        """Record one message of the pose, stimulus, shown, control or stats topics."""
        kind, h = msg.kind, msg.header
        if kind == "pose":
            self._add_pose(h)
        elif kind == "stimulus":
            bends = list(h["bends"])[: max(0, self.n_bones - 1)]
            bends += [""] * (max(0, self.n_bones - 1) - len(bends))
            self._stimulus.write([h["t_show"], h["frame"], h["x_mm"], h["y_mm"], h["depth_mm"], h["heading"], h["behaviour"], *bends])
        elif kind == "shown":
            self._shown.write([h["t"].get("shown", ""), h["frame"], h["stimulus_seq"], h["refresh"], h["missed"]])
        elif kind == "control":
            self._control.write([h["t"].get("sent", ""), h["command"], json.dumps(h.get("args", {}))])
            self._control.file.flush()
        elif kind == "stats":
            self._stats.write(json.dumps({"topic": msg.topic, **{k: v for k, v in h.items() if k not in ("v",)}}) + "\n")
        else:
            return
        self.counts[kind] += 1

    def _add_pose(self, h) -> None:
        if self._poses is None:
            self._poses = PosesWriter(
                self.path / "poses.csv", self.n_bones, flush_every=50,
                sidecar={"source": "live", "n_bones": self.n_bones, "bone_fractions": self.config.fish.fractions.tolist(),
                         "fps": self.config.capture.fps, "version": version.describe()},
            )
        t = h["t"]
        if self.t0_ns is None:
            self.t0_ns = t.get("exposure", 0)
        t_s = (t.get("exposure", self.t0_ns) - self.t0_ns) / 1e9
        pose = Pose.from_fields(h)
        if pose.found and (len(pose.bones) != self.n_bones or len(pose.midline) != 21):
            pose = Pose.lost("pose does not match the [fish] bone chain", pose.confidence)
        self._poses.write(h["frame"], t_s, pose)

    def write_json(self, name: str, content: dict) -> None:
        (self.path / name).write_text(json.dumps(content, indent=2) + "\n")

    def close(self) -> None:
        if self._poses is not None:
            self._poses.close()
        for stream in (self._stimulus, self._shown, self._control):
            stream.close()
        self._stats.close()
        for f in self._logs.values():
            f.close()
