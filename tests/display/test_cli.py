"""`vfish render` and `vfish bench render`: offline render to video and frames, the bench's report shape."""

import json

import cv2
import numpy as np
import pytest

from display import cli
from display.bench import main as bench_main
from rig import body, motion
from rig.config import FishConfig
from rig.errors import CommandError

pytestmark = pytest.mark.gl


@pytest.fixture(autouse=True)
def _one_thread(monkeypatch, gl_surface):
    # gl_surface: skip where EGL is missing; one llvmpipe thread on the shared machine
    monkeypatch.setenv("LP_NUM_THREADS", "1")


def test_render_builtin_to_video_and_frames(tmp_path):
    out, frames = tmp_path / "clip.mp4", tmp_path / "frames"
    rc = cli.render_main(["--motion", "builtin", "-o", str(out), "--frames", str(frames), "--seconds", "0.5", "--fps", "8", "--size", "96x54", "--zoom", "4"])
    assert rc == 0
    pngs = sorted(frames.glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{i:05d}.png" for i in range(4)]
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    ok, first = cap.read()
    assert ok and first.shape == (54, 96, 3)
    # the fish is there, and it moves its tail from frame to frame
    imgs = [cv2.imread(str(p)).astype(int) for p in pngs]
    assert np.abs(imgs[0] - imgs[0][0, 0]).max(axis=2).astype(bool).sum() > 100
    assert np.abs(imgs[1] - imgs[0]).max() > 3  # subtle from the side at 29 px, but there


def test_render_a_motion_file(tmp_path):
    path = motion.save_motion(tmp_path / "motion.json", motion.motion_from_wave(body.TravellingWave()).to_dict())
    rc = cli.render_main([str(path), "--frames", str(tmp_path / "f"), "--seconds", "0.25", "--fps", "8", "--size", "64x36", "--speed", "1"])
    assert rc == 0
    assert len(list((tmp_path / "f").glob("*.png"))) == 2


def test_stimulus_swims_and_wraps_around_the_screen():
    m = cli.load_motion_source("builtin")
    fish = FishConfig(length_mm=40.0)
    a = cli.stimulus_at(0.0, m, fish, 500.0, 1.0, 0.0, 0.0)
    b = cli.stimulus_at(1.0, m, fish, 500.0, 1.0, 0.0, 0.0)
    assert b["x_mm"] - a["x_mm"] == pytest.approx(40.0)
    far = cli.stimulus_at(15.0, m, fish, 500.0, 1.0, 0.0, 0.0)  # 600 mm travelled on a 580 mm loop
    assert far["x_mm"] == pytest.approx(20.0)
    assert len(a["bends"]) == 7 and a["depth_mm"] == 0.0
    still = cli.stimulus_at(3.0, m, fish, 500.0, 0.0, 10.0, 0.5)
    # the built-in standing wave is straight at whole beats: no yaw, no recoil
    assert still["x_mm"] == pytest.approx(0.0, abs=1e-9) and still["heading"] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["-o", "x.mp4"], "motion"),
        (["builtin"], "nothing to write"),
        (["builtin", "-o", "x.mp4", "--depth", "-3"], "depth"),
        (["builtin", "-o", "x.gif"], "unknown video type"),
    ],
)
def test_render_refuses_bad_requests(tmp_path, monkeypatch, argv, match):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CommandError, match=match):
        cli.render_main(argv)


def test_render_missing_motion_file_names_it(tmp_path):
    with pytest.raises(motion.MotionError, match="nope.json"):
        cli.render_main([str(tmp_path / "nope.json"), "-o", str(tmp_path / "x.mp4"), "--size", "32x18"])


@pytest.mark.parametrize("text, ok", [("320x180", (320, 180)), ("1920X1080", (1920, 1080)), ("12x12", None), ("big", None)])
def test_parse_size(text, ok):
    if ok:
        assert cli.parse_size(text) == ok
    else:
        with pytest.raises(Exception, match="pixels"):
            cli.parse_size(text)


def test_bench_writes_the_report_shape(tmp_path, capsys):
    out = tmp_path / "report.json"
    assert bench_main(["-o", str(out), "--frames", "3", "--warmup", "1"]) == 0
    report = json.loads(out.read_text())
    assert report["bench"] == "render"
    assert set(report["figures"]) == {"1280x720", "1920x1080", "clear_1920x1080", "960x540", "partial_960x540"}
    for fig in report["figures"].values():
        assert fig["unit"] == "ms" and fig["n"] == 3 and fig["p50"] > 0
    for key in ("mesh_vertices", "mesh_triangles", "mesh_texture", "LP_NUM_THREADS", "loadavg_before"):
        assert key in report["params"]
    assert "1920x1080/clear_1920x1080" in report["ratios"] and "partial_960x540/960x540" in report["ratios"]
    assert 0 < report["counts"]["partial_960x540_repainted_share"] < 0.1  # a 40 mm fish on a 24-inch monitor
    assert "clear_1920x1080" in capsys.readouterr().out
