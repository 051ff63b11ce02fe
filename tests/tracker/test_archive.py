"""``vfish track`` over many inputs: names, resuming, -j, a real Dask LocalCluster, recorded times."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capture.recorder import Plan, Recorder
from capture.source import CapturedFrame
from rig.config import RecordConfig
from rig.errors import CommandError
from rig.poses import read_poses
from tests.tracker import shapes
from tracker import archive, cli

ROOT = Path(__file__).resolve().parents[2]


def fish_frame(i, h=128, w=160):
    img = np.full((h, w), 200, np.uint8)
    shapes.tapered_fish(img, (30 + 2 * (i % 40), 64), 0.0, 70, head_radius=6)
    return img


def record(folder, n=40, skip=(), fps=100.0, t0=10**12, mode="roi"):
    """A recording of ``n`` frames (the camera indices in ``skip`` dropped), 10 ms apart."""
    plan = Plan.fixed("ffv1", mode, (128, 160), crop_px=96)
    rec = Recorder(folder, RecordConfig(enabled=True, min_free_mb=0), fps, (128, 160), np.uint8, plan=plan, epoch=5)
    for i in range(n):
        if i in skip:
            continue
        t = t0 + i * 10_000_000
        assert rec.submit(CapturedFrame(fish_frame(i), i, t, t + 1, -1))
    assert rec.close()["error"] == ""
    return folder


def test_a_recording_with_dropped_frames_gets_its_recorded_times_and_frames(tmp_path):
    rec = record(tmp_path / "rec", skip=range(10, 15))
    out = tmp_path / "p.csv"
    assert cli.track_main([str(rec), "-o", str(out), "--no-progress"]) == 0
    t = read_poses(out)
    want = [i for i in range(40) if not 10 <= i < 15]
    assert list(t.frame) == want
    np.testing.assert_allclose(t.t_s, [0.01 * i for i in want], atol=1e-12)  # exposure time since the first
    assert set(t.epoch) == {5}
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["complete"] and side["t0_exposure_ns"] == 10**12 and side["record_mode"] == "roi"
    assert t.found.all()


@pytest.mark.parametrize("paths, names", [
    (["s/a/recording", "s/b/recording"], ["a__recording.csv", "b__recording.csv"]),
    (["v/x/clip.mkv", "v/y/clip.mkv", "v/z.avi"], ["x__clip.csv", "y__clip.csv", "z.csv"]),
    (["one/clip.mkv"], ["clip.csv"]),
])
def test_outputs_are_named_by_the_path_below_the_common_parent(tmp_path, paths, names):
    assert archive.output_names([str(tmp_path / p) for p in paths]) == names


def test_two_inputs_that_would_share_a_name_are_refused(tmp_path):
    with pytest.raises(CommandError, match=r"clip\.mkv and .*clip\.avi would both be written to clip\.csv"):
        archive.output_names([str(tmp_path / "clip.mkv"), str(tmp_path / "clip.avi")])


def test_a_folder_of_sessions_expands_to_its_recordings_and_videos(tmp_path):
    for s in ("a", "b"):
        record(tmp_path / "sessions" / s / "recording", n=3)
    (tmp_path / "sessions" / "a" / "notes.txt").write_text("not a video")
    (tmp_path / "sessions" / "clip.avi").write_bytes(b"")
    got = archive.expand([str(tmp_path / "sessions")])
    assert got == [str(tmp_path / "sessions" / "a" / "recording"), str(tmp_path / "sessions" / "b" / "recording"),
                   str(tmp_path / "sessions" / "clip.avi")]


def test_many_inputs_resume_skipping_finished_and_redoing_half_written(tmp_path, capsys):
    inputs = [str(record(tmp_path / "s" / k / "recording", n=20)) for k in ("a", "b")]
    out = tmp_path / "poses"
    assert cli.track_main([*inputs, "-o", str(out), "-j", "1", "--no-progress"]) == 0
    first = {p.name: p.read_bytes() for p in out.glob("*.csv")}
    assert sorted(first) == ["a__recording.csv", "b__recording.csv"]
    half = out / "b__recording.csv"
    half.write_bytes(first["b__recording.csv"][:500])  # killed half-way: its sidecar not complete
    side = json.loads(half.with_suffix(".json").read_text())
    side["complete"] = False
    half.with_suffix(".json").write_text(json.dumps(side))
    a_mtime = os.stat(out / "a__recording.csv").st_mtime_ns
    capsys.readouterr()
    assert cli.track_main([*inputs, "-o", str(out), "-j", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "1 of 2 inputs already tracked" in captured.err and "b__recording.csv: 20 frames" in captured.out
    assert os.stat(out / "a__recording.csv").st_mtime_ns == a_mtime
    assert half.read_bytes() == first["b__recording.csv"]


CLUSTER = """
import subprocess, sys
from distributed import LocalCluster

if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        cmd = [sys.executable, "-m", "rig.cli", "track", *sys.argv[2:], "-o", sys.argv[1], "--cluster",
               cluster.scheduler_address, "--no-progress"]
        sys.exit(subprocess.run(cmd, check=False, timeout=300).returncode)
"""


def test_jobs_and_a_local_cluster_write_the_same_csvs_byte_for_byte(tmp_path):
    """A real 2-worker LocalCluster, in a process of its own (its threads stay out of this one)."""
    pytest.importorskip("distributed")
    inputs = [str(record(tmp_path / "s" / k / "recording", n=15, skip=(3,))) for k in ("a", "b", "c")]
    assert cli.track_main([*inputs, "-o", str(tmp_path / "j1"), "-j", "1", "--no-progress"]) == 0
    assert cli.track_main([*inputs, "-o", str(tmp_path / "j2"), "-j", "2", "--no-progress"]) == 0
    script = tmp_path / "cluster.py"
    script.write_text(CLUSTER)
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "dask"), *inputs], check=False, capture_output=True,
                         text=True, timeout=400, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
    for name in ["a__recording.csv", "b__recording.csv", "c__recording.csv"]:
        want = (tmp_path / "j1" / name).read_bytes()
        assert (tmp_path / "j2" / name).read_bytes() == want
        assert (tmp_path / "dask" / name).read_bytes() == want


def test_a_bad_input_among_many_is_refused_before_anything_is_tracked(tmp_path):
    good = record(tmp_path / "s" / "a" / "recording", n=3)
    bad = tmp_path / "s" / "b.avi"
    bad.write_bytes(b"not a video at all" * 10)
    with pytest.raises(Exception, match=r"b\.avi"):
        cli.track_main([str(good), str(bad), "-o", str(tmp_path / "out"), "--no-progress"])
    assert not list((tmp_path / "out").glob("*.csv"))


def test_preview_takes_one_input(tmp_path):
    with pytest.raises(CommandError, match="--preview: only with one input"):
        cli.track_main(["a.mkv", "b.mkv", "-o", str(tmp_path), "--preview", "x.mp4"])


def test_the_longest_inputs_are_tracked_first_and_reported_in_the_order_given(tmp_path, monkeypatch, capsys):
    """No long input is left running alone at the end: jobs go out longest first."""
    inputs = [str(record(tmp_path / "s" / k / "recording", n=n)) for k, n in (("a", 5), ("b", 20), ("c", 10))]
    started = []
    run_job = archive.run_job
    monkeypatch.setattr(archive, "run_job", lambda job, progress=None: started.append(Path(job["input"]).parent.name)
                        or run_job(job, progress))
    assert cli.track_main([*inputs, "-o", str(tmp_path / "poses"), "-j", "1", "--no-progress"]) == 0
    assert started == ["b", "c", "a"]
    lines = capsys.readouterr().out.splitlines()
    assert [Path(line.split(":")[0]).name for line in lines] == ["a__recording.csv", "b__recording.csv", "c__recording.csv"]
    assert [int(line.split(": ")[1].split()[0]) for line in lines] == [5, 20, 10]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_one_input_into_one_csv_is_tracked_whatever_j_says(tmp_path, capsys, jobs):
    source = str(record(tmp_path / "s" / "recording", n=6))
    plain, with_j = tmp_path / "plain.csv", tmp_path / "with_j.csv"
    assert cli.track_main([source, "-o", str(plain), "--no-progress"]) == 0
    assert cli.track_main([source, "-o", str(with_j), "-j", jobs, "--no-progress"]) == 0
    assert with_j.read_bytes() == plain.read_bytes()
    assert f"{with_j}: 6 frames" in capsys.readouterr().out


def test_workers_are_forked_only_while_no_other_thread_runs():
    """A fork inherits the tracker the parent loaded; a lock another thread holds would stay held in the
    child, so with a second thread running the workers are spawned. In a process of its own: threads
    other tests left in this one would decide it."""
    import subprocess
    import sys

    code = ("import threading\n"
            "from tracker import archive\n"
            "before = archive.start_method()\n"
            "release = threading.Event()\n"
            "other = threading.Thread(target=release.wait)\n"
            "other.start()\n"
            "during = archive.start_method()\n"
            "release.set()\n"
            "other.join()\n"
            "print(before, during, archive.start_method())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["fork", "spawn", "fork"]


def test_the_progress_bar_is_made_at_its_first_update_and_not_at_all_without_a_total(capsys):
    bar = archive._Bar(None, 2)
    bar.update(5)
    assert bar.bar is None
    bar = archive._Bar(10, 2)
    assert bar.bar is None
    bar.update(4)
    assert bar.bar.n == 4 and bar.bar.total == 10
    bar.close()
    assert "tracking 2 inputs" in capsys.readouterr().err


def test_a_dask_worker_preloading_the_module_has_the_tracker_loaded_before_its_first_job():
    """``dask worker ADDRESS --preload tracker.archive`` calls ``dask_setup``: numba's code is loaded then."""
    code = ("from tracker import archive, geometry\n"
            "assert not geometry.sharpness.signatures\n"
            "archive.dask_setup(None)\n"
            "assert geometry.sharpness.signatures and geometry.closed_arc.signatures\n")
    run = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=300,
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
