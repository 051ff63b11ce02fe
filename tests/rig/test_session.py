"""The session record: every message on disk as it is recorded, a sidecar that keeps up, and a full disk
that is one line naming the file while the other files go on and every file gets closed."""

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import pytest

from rig.config import load_config
from rig.errors import VfishError
from rig.poses import read_poses
from rig import session
from rig.session import SessionError, SessionRecord
from tests.rig.diskfull import fail_writes

MID = [[5.0 * i, 0.0] for i in range(21)]


def msg(kind, header):
    """A decoded message as the launcher hands it to the record (kind, topic, header)."""
    return types.SimpleNamespace(kind=kind, topic=kind, header={"v": 1, **header})


def pose(i):
    return msg("pose", dict(seq=i, frame=i, t=dict(exposure=10**12 + i * 5 * 10**6), found=True, confidence=0.9, reason="",
                            head=[0.0, 0.0], tail=[100.0, 0.0], heading=3.1, midline=MID, bones=[0.1] * 8, length=100.0, area=500.0))


def stimulus(i):
    return msg("stimulus", dict(seq=i, frame=i, t={}, t_show=10**12 + i, x_mm=1.0, y_mm=2.0, depth_mm=3.0, heading=0.5,
                                bends=[0.01] * 7, behaviour="follow"))


def shown(i):
    return msg("shown", dict(seq=i, frame=i, t=dict(shown=10**12 + i), stimulus_seq=i, refresh=i, missed=0))


def stats(i):
    return msg("stats", dict(seq=i, frame=-1, t={}, name="capture", counts=dict(processed=i)))


def lines(path):
    return path.read_bytes().count(b"\n")


class Clock:
    """A monotonic clock the test moves (seconds)."""

    def __init__(self):
        self.now = 100.0

    def monotonic(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr("rig.session.time", types.SimpleNamespace(monotonic=c.monotonic))
    monkeypatch.setattr("rig.poses.time", types.SimpleNamespace(monotonic=c.monotonic))
    return c


def test_every_message_is_on_disk_as_soon_as_it_is_recorded(tmp_path):
    d = tmp_path / "s"
    rec = SessionRecord(d, load_config())
    for i in range(60):
        for m in (pose(i), stimulus(i), shown(i), stats(i)):
            rec.add(m)
        assert [lines(d / n) for n in ("poses.csv", "stimulus.csv", "shown.csv", "stats.jsonl")] == [i + 2, i + 2, i + 2, i + 1]
    assert len(read_poses(d / "poses.csv")) == 60  # read while the record is still open
    rec.close()


def test_a_killed_record_leaves_every_row_and_a_current_sidecar(tmp_path):
    """The audit's case: 120 poses, stimuli and stats, then SIGKILL (sidecar_s=0: rewritten at every flush)."""
    d = tmp_path / "s"
    child = textwrap.dedent(f"""
        import os, signal, sys, types
        sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
        from rig.config import load_config
        from rig.session import SessionRecord
        from tests.rig.test_session import pose, stimulus, stats
        s = SessionRecord({str(d)!r}, load_config(), sidecar_s=0.0)
        for i in range(120):
            for m in (pose(i), stimulus(i), stats(i)):
                s.add(m)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert [lines(d / n) for n in ("poses.csv", "stimulus.csv", "stats.jsonl")] == [121, 121, 120]
    t = read_poses(d / "poses.csv")
    assert len(t) == 120 and t.sidecar["frames"] == 120


def test_the_pose_sidecar_is_rewritten_every_sidecar_s(tmp_path, clock):
    d = tmp_path / "s"
    rec = SessionRecord(d, load_config())  # sidecar_s 5 s by default
    for i in range(10):
        rec.add(pose(i))
        clock.now += 0.4
    assert json.loads((d / "poses.json").read_text())["frames"] == 0
    clock.now += 1.5
    rec.add(pose(10))
    assert json.loads((d / "poses.json").read_text())["frames"] == 11
    rec.close()
    assert json.loads((d / "poses.json").read_text())["frames"] == 11
    assert sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp")) == []


def test_with_flush_s_the_streams_are_flushed_at_least_that_often(tmp_path, clock):
    d = tmp_path / "s"
    rec = SessionRecord(d, load_config(), flush_s=0.5)
    for i in range(4):  # at 0, 0.125, 0.25 and 0.375 s
        rec.add(stimulus(i))
        rec.add(pose(i))
        clock.now += 0.125
    assert (lines(d / "stimulus.csv"), lines(d / "poses.csv")) == (1, 1)  # the headers; the rows are buffered
    rec.add(shown(0))  # 0.5 s after the last flush: any message flushes every stream
    assert (lines(d / "stimulus.csv"), lines(d / "poses.csv"), lines(d / "shown.csv")) == (5, 5, 2)
    rec.close()


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EIO])
def test_a_stream_that_cannot_be_written_is_one_line_naming_it_and_the_others_go_on(tmp_path, monkeypatch, code):
    d = tmp_path / "s"
    state = fail_writes(monkeypatch, "stimulus.csv", budget=300, errno=code, at="flush")
    rec = SessionRecord(d, load_config())
    with pytest.raises(SessionError) as info:
        for i in range(20):
            rec.add(stimulus(i))
            rec.add(shown(i))
    err = info.value
    assert str(err) == f"{d / 'stimulus.csv'}: cannot write ({os.strerror(code)})" and err.errno == code
    assert isinstance(err, VfishError) and isinstance(err, OSError) and state["failed"] == 1
    with pytest.raises(SessionError, match="stimulus.csv: cannot write"):  # stays failed
        rec.add(stimulus(99))
    rec.add(shown(99))
    rec.add(pose(0))
    with pytest.raises(SessionError, match=r"^[^;]*stimulus.csv: cannot write") as info:  # the one failure, again
        rec.close()
    assert lines(d / "shown.csv") == i + 2 and len(read_poses(d / "poses.csv")) == 1
    assert all(s.file.closed for s in rec._streams.values()) and rec._poses._file.closed


def test_close_closes_every_file_and_names_every_failure(tmp_path, monkeypatch):
    d = tmp_path / "s"
    failing = ("poses.csv", "stimulus.csv", "shown.csv", "stats.jsonl")
    state = fail_writes(monkeypatch, failing, budget=10**9, at="flush")
    rec = SessionRecord(d, load_config(), flush_s=3600.0)  # everything stays buffered until close
    for i in range(5):
        for m in (pose(i), stimulus(i), shown(i), stats(i)):
            rec.add(m)
    rec.add(msg("control", dict(seq=0, frame=-1, t=dict(sent=1), command="behaviour", args={"name": "hover"})))
    rec.log_line("capture", "started")
    state["budget"] = 0  # the disk is full when the run ends
    with pytest.raises(SessionError) as info:
        rec.close()
    text = str(info.value)
    assert text.startswith(f"{d}: the session is incomplete: 4 files failed: ") and "\n" not in text
    for name in failing:
        assert f"{d / name}: cannot write (No space left on device)" in text
    assert all(s.file.closed for s in rec._streams.values()) and rec._poses._file.closed
    assert all(f.closed for f in rec._logs.values())
    assert lines(d / "control.csv") == 2 and json.loads((d / "poses.json").read_text())["frames"] == 0


def test_a_full_disk_at_the_start_and_for_the_json_files_is_one_line(tmp_path, monkeypatch):
    d = tmp_path / "s"
    fail_writes(monkeypatch, "config.toml", budget=0)
    with pytest.raises(SessionError, match=r"s/config.toml: cannot write \(No space left on device\)$"):
        SessionRecord(d, load_config())
    monkeypatch.undo()
    rec = SessionRecord(d, load_config())
    rec.write_json("summary.json", {"a": 1})
    fail_writes(monkeypatch, ("summary.json", "logs/tracker.log"), budget=5)
    with pytest.raises(SessionError, match=r"summary.json: cannot write \(No space left on device\)$"):
        rec.write_json("summary.json", {"a": 2, "b": [1, 2, 3]})
    assert json.loads((d / "summary.json").read_text()) == {"a": 1}  # the previous one is kept
    with pytest.raises(SessionError, match=r"logs/tracker.log: cannot write \(No space left on device\)$"):
        rec.log_line("tracker", "a line longer than five characters")
    monkeypatch.undo()
    rec.close()


def test_a_record_folder_must_be_new_or_empty(tmp_path):
    """``--record DIR`` of an earlier run would have its CSVs overwritten: refused, naming what is there."""
    fresh = session.claim_session_dir(tmp_path / "a" / "b")
    assert fresh.is_dir() and not any(fresh.iterdir())
    empty = tmp_path / "empty"
    empty.mkdir()
    assert session.claim_session_dir(empty) == empty
    (empty / "poses.csv").write_text("frame\n")
    with pytest.raises(session.SessionError, match=r"empty: not empty \(poses\.csv\)"):
        session.claim_session_dir(empty)
    assert (empty / "poses.csv").read_text() == "frame\n"


def test_vfish_sim_refuses_a_record_folder_that_holds_a_session(tmp_path, capsys):
    from rig.cli import main

    used = tmp_path / "run1"
    used.mkdir()
    (used / "stimulus.csv").write_text("t_show_ns\n")
    config = tmp_path / "rig.toml"  # a runtime dir of its own: another rig may be running on this machine
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\n')
    assert main(["sim", "--config", str(config), "--seconds", "1", "--record", str(used)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "run1: not empty (stimulus.csv)" in err
    assert (used / "stimulus.csv").read_text() == "t_show_ns\n"


@pytest.mark.parametrize("command", [["sim", "--quiet", "--sessions"], ["run", "--quiet", "--sessions"],
                                     ["bench", "latency", "--session"], ["bench", "soak", "--minutes", "1", "--session"]])
def test_a_config_no_node_can_work_with_is_refused_before_anything_is_written(tmp_path, capsys, command):
    """A sim fish too long for its frame: one line, and no session folder, no node started."""
    from rig.cli import main

    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\n[capture]\nsource = "sim"\n[sim]\nfish_length_px = 4000\n')
    sessions = tmp_path / "sessions"
    seconds = [] if "soak" in command else ["--seconds", "1"]
    assert main([*command[:-1], "--config", str(config), *seconds, command[-1], str(sessions)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "fish_length_px 4000 is too long for a tank" in err
    assert not sessions.exists() and not (tmp_path / "run").exists()


def test_a_run_that_fails_before_its_first_frame_leaves_its_status_and_no_empty_streams(tmp_path, capsys):
    """A camera that is not there: the folder says why, in summary.json and report.html, and holds no CSV."""
    from rig.cli import main

    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nruntime_dir = "{tmp_path / "run"}"\nrestart_limit = 0\nnodes = ["capture", "tracker"]\n'
                      '[capture]\nsource = "v4l2"\ndevice = "/dev/video-not-here"\n')
    assert main(["run", "--config", str(config), "--quiet", "--sessions", str(tmp_path / "s")]) == 2
    (folder,) = (tmp_path / "s").iterdir()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"].startswith("failed: node capture failed: ") and "/dev/video-not-here" in summary["status"]
    assert summary["frames"] == 0
    assert not [p.name for p in folder.iterdir() if p.suffix == ".csv"]
    assert summary["status"] in (folder / "report.html").read_text().replace("&#x27;", "'").replace("&quot;", '"')
    capsys.readouterr()
