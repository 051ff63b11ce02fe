"""``vfish track``, ``vfish eval`` and ``vfish bench track`` end to end on small files."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from rig import body
from rig import cli as rig_cli
from rig.config import ConfigError, FishConfig
from rig.poses import Pose, PosesWriter, read_poses
from tests.tracker import shapes
from tracker import bench, cli, evaluate, video


def fish_frames(n=30, h=120, w=160, step=1.0):
    """Frames of a fish swimming to the right (``step`` px a frame), and its true snout x per frame."""
    frames, snouts = [], []
    for i in range(n):
        img = shapes.add_noise(shapes.blank(h, w), 2.0, seed=i)
        shapes.tapered_fish(img, (20 + step * i, 60), 0.0, 80, head_radius=7)
        frames.append(img)
        snouts.append(20 + step * i - 7)
    return frames, snouts


def write_video(path, frames, fourcc="FFV1", fps=50.0):
    h, w = frames[0].shape
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h), False)
    assert wr.isOpened()
    for f in frames:
        wr.write(f)
    wr.release()


def test_track_a_video_writes_poses_sidecar_and_preview(tmp_path, capsys):
    frames, snouts = fish_frames(w=320, step=6.0)
    clip = tmp_path / "clip.mkv"
    write_video(clip, frames)
    out = tmp_path / "poses.csv"
    rc = cli.track_main([str(clip), "-o", str(out), "--bones", "6", "--preview", str(tmp_path / "ov.mp4"), "--no-progress"])
    assert rc == 0
    table = read_poses(out)
    assert len(table) == 30 and table.n_bones == 6
    assert table.found.all()
    np.testing.assert_allclose(table.head[:, 0], snouts, atol=1.5)  # lossless video: the snout tip every frame
    np.testing.assert_allclose(table.t_s, np.arange(30) / 50.0, atol=1e-6)
    side = json.loads((tmp_path / "poses.json").read_text())
    assert side["fps"] == 50.0 and side["n_bones"] == 6 and side["failed_frames"] == [] and side["frames"] == 30
    assert side["tracker"]["polarity"] == "dark"
    cap = cv2.VideoCapture(str(tmp_path / "ov.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 30
    assert "fish found in 30" in capsys.readouterr().out


def test_track_an_image_folder_takes_one_channel(tmp_path):
    frames, snouts = fish_frames(8, w=240, step=15.0)  # moves more than its length: the background is learned
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"f{i:03d}.png"), cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))  # grey stored as 3 channels
    out = tmp_path / "p.csv"
    assert cli.track_main([str(folder), "-o", str(out), "--no-progress", "--fps", "10"]) == 0
    table = read_poses(out)
    assert table.found.all()
    np.testing.assert_allclose(table.head[:, 0], snouts, atol=1.5)
    np.testing.assert_allclose(table.t_s, np.arange(8) / 10.0)


def test_track_a_truncated_file_tracks_what_it_can_and_names_the_failed_frames(tmp_path, capsys):
    frames, _ = fish_frames(30, w=320, step=6.0)
    clip = tmp_path / "clip.avi"
    write_video(clip, frames, "MJPG")
    data = clip.read_bytes()
    bad = tmp_path / "truncated.avi"
    bad.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "p.csv"
    rc = cli.track_main([str(bad), "-o", str(out), "--no-progress"])
    assert rc == 1
    err = capsys.readouterr().err
    table = read_poses(out)
    assert len(table) == 30
    side = json.loads((tmp_path / "p.json").read_text())
    failed = side["failed_frames"]
    assert failed and failed == list(range(failed[0], 30))
    assert table.found[: failed[0]].all() and not table.found[failed[0]:].any()
    assert f"{len(failed)} frames failed to decode: {failed[0]}-29" in err


def test_track_of_a_truncated_file_is_not_drowned_in_ffmpeg_messages(tmp_path, monkeypatch):
    """FFmpeg complains once per bad packet of a truncated Matroska file; the command's own line says it
    all, and the environment variable still brings FFmpeg's warnings back."""
    monkeypatch.setenv("OPENCV_FFMPEG_LOGLEVEL", "8")  # what vfish sets; undone after the test
    clip = tmp_path / "clip.mkv"
    assert rig_cli.main(["synth", "-o", str(clip), "--truth", str(tmp_path / "truth.csv"), "--seconds", "0.5",
                         "--size", "320x256", "--no-progress"]) == 0
    data = clip.read_bytes()
    bad = tmp_path / "truncated.mkv"
    bad.write_bytes(data[: int(len(data) * 0.5)])
    command = [sys.executable, "-c", "import sys; from rig.cli import main; sys.exit(main(sys.argv[1:]))",
               "track", str(bad), "-o", str(tmp_path / "p.csv"), "--no-progress"]
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"}
    quiet = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert quiet.returncode == 1
    assert len(quiet.stderr.strip().splitlines()) == 1 and "frames failed to decode" in quiet.stderr
    assert "prematurely" not in quiet.stdout
    # with the variable set, OpenCV passes FFmpeg's messages through its own log (on stdout)
    loud = subprocess.run(command, capture_output=True, text=True, env={**env, "OPENCV_FFMPEG_LOGLEVEL": "24"}, timeout=120)
    assert loud.returncode == 1 and "ended prematurely" in loud.stdout + loud.stderr


def test_track_refuses_a_missing_file(tmp_path):
    with pytest.raises(video.VideoError, match="no such file"):
        cli.track_main([str(tmp_path / "nope.mkv"), "-o", str(tmp_path / "p.csv"), "--no-progress"])


def test_frame_reader_patterns_and_ranges(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"img_{i:02d}.png"), np.full((4, 5), 10 * i, np.uint8))
    reads = list(video.FrameReader(str(tmp_path / "img_*.png")))
    assert [r.index for r in reads] == [0, 1, 2] and reads[2].pixels[0, 0] == 20
    with pytest.raises(video.VideoError, match="no file matches"):
        video.FrameReader(str(tmp_path / "none_*.png"))
    assert video.ranges([1, 2, 3, 7, 9, 10]) == "1-3, 7, 9-10"
    assert video.to_grey(np.zeros((2, 3, 3), np.uint16)).shape == (2, 3)


def _write_truth(path, poses, n_bones, sidecar=None):
    with PosesWriter(path, n_bones, sidecar or {"source": "sim", "seed": 7, "noise_sigma": 4.0}) as w:
        for i, p in enumerate(poses):
            w.write(i, i / 100.0, p)


def _pose(mid, fractions):
    bones = body.bone_angles_from_midline(mid, fractions)
    return Pose(True, 1.0, "", mid[0], mid[-1], body.heading_from_bones(bones), mid, bones,
                float(body.cumulative_arc_length(mid)[-1]), 100.0)


def test_eval_reports_errors_flips_and_difficulty(tmp_path, capsys):
    fr = FishConfig().fractions
    truth, tracked = [], []
    for i in range(10):
        mid = np.stack([np.linspace(10, 110, 21) + i, np.full(21, 50.0)], axis=-1)
        truth.append(_pose(mid, fr))
        if i == 3:
            tracked.append(Pose.lost("test"))
        elif i == 5:
            tracked.append(_pose(mid[::-1].copy(), fr))  # head and tail swapped
        else:
            tracked.append(_pose(mid + (0.0, 1.0), fr))  # 1 px off everywhere
    _write_truth(tmp_path / "truth.csv", truth, 8)
    _write_truth(tmp_path / "poses.csv", tracked, 8, {"source": "track"})
    rc = evaluate.main([str(tmp_path / "poses.csv"), str(tmp_path / "truth.csv"), "-o", str(tmp_path / "r.json")])
    assert rc == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["detection_rate"] == pytest.approx(0.9)
    assert r["flip_frames"] == 1 and r["flip_events"] == 1
    assert r["midline_px_unflipped"]["mean"] == pytest.approx(1.0, abs=1e-3)
    assert r["head_px"]["p50"] == pytest.approx(1.0, abs=1e-3)
    assert r["bone_deg"]["p50"] == pytest.approx(0.0, abs=1e-2)
    assert r["midline_pct"]["p50"] == pytest.approx(1.0, abs=1e-2)  # 1 px of a 100 px fish
    assert r["difficulty"]["seed"] == 7 and r["difficulty"]["noise_sigma"] == 4.0
    assert r["per_frame"]["missed"] == [3]
    text = capsys.readouterr().out
    assert "head/tail flips: 1 frames in 1 events" in text and "seed=7" in text


def test_eval_refuses_a_different_number_of_bones(tmp_path):
    mid = np.stack([np.linspace(10, 110, 21), np.full(21, 50.0)], axis=-1)
    _write_truth(tmp_path / "truth.csv", [_pose(mid, FishConfig().fractions)], 8)
    _write_truth(tmp_path / "poses.csv", [_pose(mid, body.bone_fractions(6))], 6)
    with pytest.raises(evaluate.EvalError, match="N = 6 .* N = 8"):
        evaluate.main([str(tmp_path / "poses.csv"), str(tmp_path / "truth.csv")])


def test_eval_names_files_given_the_wrong_way_round(tmp_path):
    mid = np.stack([np.linspace(10, 110, 21), np.full(21, 50.0)], axis=-1)
    pose = _pose(mid, FishConfig().fractions)
    _write_truth(tmp_path / "truth.csv", [pose], 8, {"source": "sim", "generator": "sim.camera.SimCamera"})
    _write_truth(tmp_path / "poses.csv", [pose], 8, {"source": "clip.mkv", "tracker": {"polarity": "dark"}})
    with pytest.raises(evaluate.EvalError, match=r"truth.csv is ground truth .*/poses.csv is tracked poses: the order is vfish eval POSES TRUTH"):
        evaluate.main([str(tmp_path / "truth.csv"), str(tmp_path / "poses.csv")])
    assert evaluate.main([str(tmp_path / "poses.csv"), str(tmp_path / "truth.csv")]) == 0


def test_table_from_poses_round_trips_through_evaluate():
    fr = FishConfig().fractions
    mid = np.stack([np.linspace(0, 100, 21), np.linspace(0, 50, 21)], axis=-1)
    poses = [_pose(mid, fr), Pose.lost("x")]
    tab = evaluate.table_from_poses(poses, 8, {"seed": 1}, frames=[4, 5])
    assert list(tab.frame) == [4, 5] and tab.found.tolist() == [True, False]
    r = evaluate.evaluate(tab, evaluate.table_from_poses([poses[0], poses[0]], 8, frames=[4, 5]))
    assert r["detection_rate"] == 0.5 and r["midline_px"]["max"] == pytest.approx(0.0)


def _write_clip(path, frames):
    import cv2

    h, w = frames[0].shape
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (w, h), False)
    for f in frames:
        out.write(f)
    out.release()
    return path


def test_bench_track_writes_the_report_shape(tmp_path):
    frames, _ = fish_frames(12)
    clip = _write_clip(tmp_path / "clip.mkv", frames)
    out = tmp_path / "bench.json"
    assert bench.main(["--clip", str(clip), "--frames", "12", "--rounds", "2", "-o", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["bench"] == "track"
    assert {"tracker", "floor", "segment", "bones"} <= set(r["figures"])
    # two rounds of 12 frames, pooled; each round's ratio
    assert r["figures"]["tracker"]["n"] == 24 and r["figures"]["tracker"]["unit"] == "ms"
    assert r["params"]["frames"] == 12 and r["params"]["rounds"] == 2
    assert r["counts"]["frames"] == 24 and 0.0 <= r["counts"]["fallback_share"] <= 1.0
    assert len(r["counts"]["tracker/floor_by_round"]) == 2 and all(v > 0 for v in r["counts"]["tracker/floor_by_round"])
    assert len(r["counts"]["tracker_warm/floor_warm_by_round"]) == 2
    assert "tracker/floor" in r["ratios"]
    assert r["params"]["threads"] == 1 and r["params"]["width"] == 160
    # the node's pass: every frame sent on the frame topic came back, both pipelines timed on them
    assert r["params"]["wire_fps"] == 200.0
    assert r["counts"]["wire_frames_sent"] == 12
    assert r["counts"]["wire_frames_received"] + r["counts"]["wire_frames_skipped"] == 12
    assert r["counts"]["wire_frames_received"] >= 10
    assert r["ratios"]["tracker_wire/floor_wire"] > 0
    assert r["params"]["source"] == str(clip)


def test_bench_track_takes_its_frames_from_vfish_synth_without_a_clip(tmp_path):
    out = tmp_path / "bench.json"
    assert bench.main(["--frames", "6", "--size", "160x128", "--length", "40", "--rounds", "1", "--wire-fps", "0", "-o", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["params"]["source"].startswith("vfish synth") and r["params"]["width"] == 160 and r["params"]["height"] == 128
    assert r["counts"]["frames"] == 6


def test_floor_background_is_the_median_of_its_frames_without_the_fish():
    frames = [np.full((20, 30), 200, np.uint8) for _ in range(3)]
    for k, f in enumerate(frames):
        f[5:10, 5 + 8 * k : 10 + 8 * k] = 60  # the fish in a different place in each frame
    frames[0][0, 0] = 230  # one bright outlier sample: the brightest-value model would keep it
    bg = bench.floor_background(frames)
    assert bg.dtype == np.uint8 and bg.shape == (20, 30)
    assert np.all(bg == 200)


def test_bench_wire_pass_times_both_pipelines_on_received_frames():
    frames, _ = fish_frames(16)
    from rig.config import FishConfig
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker

    tracker = Tracker(TrackerConfig(), FishConfig(), frames[0].shape)
    tracker.learn_background(frames)
    w = bench.run_wire(frames, tracker, tracker.background.model.copy(), fps=100.0, block=4)
    assert w["sent"] == 16 and w["received"] + w["skipped"] == 16
    # blocks of 4: frames 0-3, 8-11 to the tracker, 4-7, 12-15 to the floor (the tracker also runs there)
    assert w["received"] == 16 and len(w["tracker"]) == 8 and len(w["floor"]) == 8
    assert tracker.frames == 16
    assert all(t > 0 for t in w["tracker"] + w["floor"])
    with pytest.raises(ValueError, match="fps"):
        bench.run_wire(frames, tracker, tracker.background.model, fps=0)


def test_bench_track_can_leave_the_wire_pass_out(tmp_path):
    frames, _ = fish_frames(6)
    clip = _write_clip(tmp_path / "clip.mkv", frames)
    out = tmp_path / "bench.json"
    assert bench.main(["--clip", str(clip), "--rounds", "1", "--wire-fps", "0", "-o", str(out)]) == 0
    r = json.loads(out.read_text())
    assert "wire_frames_sent" not in r["counts"] and "tracker_wire/floor_wire" not in r["ratios"]


def test_bench_track_runs_the_tracker_with_the_config_file(tmp_path, monkeypatch):
    frames, _ = fish_frames(6)
    clip = str(_write_clip(tmp_path / "clip.mkv", frames))
    seen = {}
    real_run = bench.run

    def spy(frames, config=None, fish=None, **kwargs):
        seen["config"], seen["fish"] = config, fish
        return real_run(frames, config, fish, **kwargs)

    monkeypatch.setattr(bench, "run", spy)
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[tracker]\ncontour_points = 100\ncentre_broad_ends = false\n\n[fish]\nn_bones = 5\n")
    out = tmp_path / "bench.json"
    assert bench.main(["--clip", clip, "--rounds", "1", "--wire-fps", "0", "--config", str(cfg), "-o", str(out)]) == 0
    assert seen["config"].contour_points == 100 and seen["config"].centre_broad_ends is False and seen["fish"].n_bones == 5
    r = json.loads(out.read_text())
    assert r["params"]["config"] == str(cfg) and r["params"]["n_bones"] == 5
    assert r["params"]["tracker_settings"] == {"contour_points": 100, "centre_broad_ends": False}
    assert r["counts"]["found"] > 0
    # without a file: every default, nothing listed
    assert bench.main(["--clip", clip, "--rounds", "1", "--wire-fps", "0", "-o", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["params"]["config"] is None and r["params"]["tracker_settings"] == {} and r["params"]["n_bones"] == 8


@pytest.mark.parametrize("text, message", [
    ('[tracker]\nbackground = "mog2"\n', "mog2"),
    ("[tracker]\ncontour_point = 100\n", "contour_point"),
    ("[tracker]\ncontour_points = 5\n", "contour_points"),
])
def test_bench_track_refuses_a_config_the_tracker_node_cannot_run(tmp_path, monkeypatch, text, message):
    monkeypatch.setattr(bench, "synth_clip", lambda *a: pytest.fail("a clip written for a config that was refused"))
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        bench.main(["--config", str(cfg)])
    assert "bad.toml" in str(err.value)


def test_track_reads_the_config_file(tmp_path):
    frames, _ = fish_frames(10, w=320, step=12.0)
    clip = tmp_path / "clip.mkv"
    write_video(clip, frames)
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[fish]\nn_bones = 4\n\n[tracker]\nnoise_k = 5.0\nsmooth_points = 5\n")
    out = tmp_path / "p.csv"
    assert cli.track_main([str(clip), "-o", str(out), "--config", str(cfg), "--no-progress"]) == 0
    assert read_poses(out).n_bones == 4
    side = json.loads((tmp_path / "p.json").read_text())
    assert side["tracker"]["noise_k"] == 5.0 and side["tracker"]["smooth_points"] == 5


def test_track_refuses_a_bad_config_key(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[tracker]\nnoise_kk = 5.0\n")
    from rig.config import ConfigError

    with pytest.raises(ConfigError, match="noise_kk"):
        cli.track_main(["x.mkv", "-o", str(tmp_path / "p.csv"), "--config", str(cfg)])


def test_bench_wire_pass_counts_every_frame_skipped_when_the_publisher_sends_none(monkeypatch):
    frames, _ = fish_frames(6)
    from rig.config import FishConfig
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker

    monkeypatch.setattr(bench, "_send_frames", lambda frames, endpoint, fps, done: None)  # forked: runs in the child
    tracker = Tracker(TrackerConfig(), FishConfig(), frames[0].shape)
    w = bench.run_wire(frames, tracker, frames[0], fps=100.0)
    assert w == {"tracker": [], "floor": [], "received": 0, "skipped": 6, "sent": 6}


@pytest.mark.parametrize("option, value", [("--fps", "-5"), ("--fps", "0"), ("--max-frames", "0"), ("--max-frames", "-2"),
                                           ("--max-frames", "x")])
def test_track_refuses_a_rate_or_frame_count_that_is_not_positive(tmp_path, capsys, option, value):
    frames, _ = fish_frames(3)
    clip = tmp_path / "clip.mkv"
    write_video(clip, frames)
    with pytest.raises(SystemExit) as err:
        cli.track_main([str(clip), "-o", str(tmp_path / "p.csv"), option, value, "--no-progress"])
    assert err.value.code == 2
    assert f"argument {option}: expected a" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()
