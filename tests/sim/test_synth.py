"""``vfish synth``: a lossless clip and its truth, round trip (sim.synth)."""

import json

import cv2
import numpy as np
import pytest

from rig.errors import CommandError
from rig.poses import read_poses
from sim.camera import SimCamera
from sim.config import SimConfig
from sim.synth import main

ARGS = ["--seconds", "0.2", "--fps", "50", "--size", "240x192", "--length", "50", "--seed", "4", "--no-progress"]


def test_round_trip_clip_and_truth(tmp_path, capsys):
    clip, truth = tmp_path / "clip.mkv", tmp_path / "truth.csv"
    assert main(["-o", str(clip), "--truth", str(truth), "--verify", *ARGS]) == 0
    assert "bit-exact" in capsys.readouterr().out
    table = read_poses(truth)
    assert len(table) == 10 and table.found.all() and table.n_bones == 8
    np.testing.assert_allclose(table.t_s, np.arange(10) / 50.0)
    sc = json.loads(truth.with_suffix(".json").read_text())
    assert sc["frames"] == 10 and sc["fps"] == 50.0 and sc["frame_size"] == [240, 192] and sc["seed"] == 4
    assert sc["video"] == "clip.mkv" and sc["codec"] == "FFV1" and sc["sim"]["fish_length_px"] == 50.0
    # the clip reads back bit-exact and is what the camera renders; the truth is the camera's
    cam = SimCamera(240, 192, 50.0, seed=4, sim=SimConfig(fish_length_px=50.0))
    cap = cv2.VideoCapture(str(clip))
    for i in range(10):
        ok, img = cap.read()
        assert ok
        np.testing.assert_array_equal(img[..., 0], cam.render(i))
        np.testing.assert_allclose(table.midline[i], cam.truth(i).midline, atol=1e-4)  # CSV keeps 4 decimals
    assert not cap.read()[0]
    cap.release()


def test_flags_reach_the_generator(tmp_path):
    truth = tmp_path / "t.csv"
    args = ["-o", str(tmp_path / "c.avi"), "--truth", str(truth), "--wave", "standing", "--freq", "2.5",
            "--noise", "0", "--no-distractor", *ARGS]
    assert main(args) == 0
    sc = json.loads(truth.with_suffix(".json").read_text())
    assert (sc["wave"], sc["freq_hz"], sc["noise_sigma"], sc["distractor"]) == ("standing", 2.5, 0.0, False)
    assert sc["travelling_index"] == pytest.approx(0.0, abs=1e-6)


def test_config_sets_defaults(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[sim]\nfin_opacity = 0.2\n[fish]\nn_bones = 4\n")
    truth = tmp_path / "t.csv"
    assert main(["-o", str(tmp_path / "c.mkv"), "--truth", str(truth), "--config", str(cfg), *ARGS]) == 0
    assert read_poses(truth).n_bones == 4
    assert json.loads(truth.with_suffix(".json").read_text())["fin_opacity"] == 0.2


def test_missing_folders_are_made(tmp_path):
    clip, truth = tmp_path / "a" / "b" / "c.mkv", tmp_path / "d" / "t.csv"
    assert main(["-o", str(clip), "--truth", str(truth), *ARGS]) == 0
    assert clip.stat().st_size > 0 and truth.exists()


@pytest.mark.parametrize(
    "extra, match",
    [
        (["-o", "x.mp4", "--truth", "t.csv"], "mkv or .avi"),
        (["-o", "x.mkv", "--truth", "t.txt"], ".csv"),
        (["-o", "x.mkv", "--truth", "t.csv", "--size", "12x3"], "--size"),
        (["-o", "x.mkv", "--truth", "t.csv", "--size", "big"], "WIDTHxHEIGHT"),
        (["-o", "x.mkv", "--truth", "t.csv", "--fps", "-2"], "--fps"),
        (["-o", "x.mkv", "--truth", "t.csv", "--noise", "abc"], "--noise"),
        (["-o", "x.mkv", "--truth", "t.csv", "--wave", "sideways"], "--wave"),
        (["-o", "x.mkv", "--truth", "t.csv", "--size", "100x100", "--length", "300"], "too long"),
        (["--truth", "t.csv"], "required"),
        (["-o", "x.mkv", "--truth", "t.csv", "--bogus"], "unrecognized"),
    ],
)
def test_bad_arguments_are_one_line_errors(tmp_path, monkeypatch, extra, match):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CommandError, match=match) as info:
        main(extra)
    assert "\n" not in str(info.value)


def test_unwritable_paths(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(CommandError, match="cannot make folder"):
        main(["-o", str(blocker / "c.mkv"), "--truth", str(tmp_path / "t.csv"), *ARGS])
    (tmp_path / "dir.mkv").mkdir()
    with pytest.raises(CommandError, match="is a folder"):
        main(["-o", str(tmp_path / "dir.mkv"), "--truth", str(tmp_path / "t.csv"), *ARGS])


def test_help_exits_cleanly(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "--distractor" in capsys.readouterr().out
