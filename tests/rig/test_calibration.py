"""rig.calibration and `vfish calibrate`: calibration.toml, px <-> mm, ChArUco boards, display placement."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rig import calibration as cal
from rig import charuco
from rig.calibrate_cli import board_main, camera_main, display_main

# the board drawn at 127 dpi: 5 px per mm, squares of 20 mm = 100 px, a margin of one square
SQUARE_MM, DPI = 20.0, 127.0
PX_PER_MM = DPI / 25.4


def board_image():
    image, board = charuco.draw((9, 6), SQUARE_MM, DPI)
    return image, board


def camera_view(seed=3):
    """The board seen by the camera at an angle: (camera image, H board-image px -> camera px)."""
    image, _ = board_image()
    h_b, w_b = image.shape
    src = np.float32([[0, 0], [w_b - 1, 0], [w_b - 1, h_b - 1], [0, h_b - 1]])
    dst = np.float32([[180, 140], [1130, 215], [1060, 900], [150, 820]])  # a tilted, rotated, foreshortened board
    hc = cv2.getPerspectiveTransform(src, dst)
    cam = cv2.warpPerspective(image, hc, (1280, 1024), flags=cv2.INTER_LINEAR, borderValue=128)
    cam = cv2.GaussianBlur(cam, (0, 0), 0.7)
    rng = np.random.default_rng(seed)
    cam = np.clip(cam.astype(float) * 0.8 + 30 + rng.normal(0, 2.0, cam.shape), 0, 255).astype(np.uint8)
    return cam, hc


def board_mm_to_camera_px(mm, hc):
    """Board mm -> the camera pixel it was drawn at: board-image px (pixel centres) through ``hc``."""
    sq = charuco.square_px(SQUARE_MM, DPI)
    xb = np.asarray(mm, float) * PX_PER_MM + (sq - 0.5)
    q = np.c_[xb, np.ones(len(xb))] @ hc.T
    return q[:, :2] / q[:, 2:]


def test_camera_from_a_board_at_an_angle_is_within_0_2_mm_over_the_board(tmp_path):
    cam, hc = camera_view()
    path = tmp_path / "board.png"
    cv2.imwrite(str(path), cam)
    out = tmp_path / "calibration.toml"
    assert camera_main([str(path), "--tank-mm", "300,200", "--square-mm", str(SQUARE_MM), "--dpi", str(DPI),
                        "--board-origin-mm", "10,5", "-o", str(out)]) == 0
    c = cal.load_calibration(out)
    u, v = np.meshgrid(np.linspace(0, 180, 19), np.linspace(0, 120, 13))
    mm = np.c_[u.ravel(), v.ravel()]
    got = c.px_to_mm(board_mm_to_camera_px(mm, hc))
    err = np.linalg.norm(got - (mm + (10.0, 5.0)), axis=1)
    assert err.max() < 0.2
    assert c.reprojection_mm < 0.2
    back = c.mm_to_px(mm + (10.0, 5.0))
    assert np.abs(back - board_mm_to_camera_px(mm, hc)).max() < 0.2 * PX_PER_MM * 2
    assert c.tank_mm == (300.0, 200.0)


def test_camera_without_a_board_in_the_image_names_the_file(tmp_path):
    path = tmp_path / "grey.png"
    cv2.imwrite(str(path), np.full((200, 300), 128, np.uint8))
    with pytest.raises(Exception, match="grey.png: no ChArUco board of 9x6 squares found"):
        camera_main([str(path), "--tank-mm", "300,200", "-o", str(tmp_path / "c.toml")])


def test_camera_needs_the_tank_size(tmp_path):
    with pytest.raises(Exception, match="--tank-mm W,H"):
        camera_main(["x.png", "-o", str(tmp_path / "c.toml")])


def test_four_typed_corners_give_the_homography(tmp_path):
    out = tmp_path / "calibration.toml"
    corners = ["100,50", "1100,50", "1100,850", "100,850"]
    assert camera_main(["--corners", *corners, "--size", "1280x1024", "--tank-mm", "400,320", "-o", str(out)]) == 0
    c = cal.load_calibration(out)
    np.testing.assert_allclose(c.px_to_mm([[100, 50], [600, 450], [1100, 850]]), [[0, 0], [200, 160], [400, 320]], atol=1e-9)
    assert c.reprojection_mm == pytest.approx(0.0, abs=1e-9)


def test_lens_distortion_from_several_views_round_trips():
    # views of a board through a lens with barrel distortion: the fitted lens undoes it
    board = charuco.Board.at_dpi((9, 6), SQUARE_MM, DPI)
    k = np.array([[900.0, 0, 639.5], [0, 900.0, 511.5], [0, 0, 1]])
    d = np.array([-0.12, 0.03, 0.0, 0.0, 0.0])
    corners = board.cv().getChessboardCorners().astype(float)
    rng = np.random.default_rng(1)
    views = []
    for i in range(7):
        rvec = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3)])
        tvec = np.array([-90.0 + rng.uniform(-20, 20), -60.0 + rng.uniform(-20, 20), 400.0 + rng.uniform(-50, 50)])
        px, _ = cv2.projectPoints(corners, rvec, tvec, k, d)
        views.append(charuco.View(px.reshape(-1, 2), corners[:, :2], np.arange(len(corners)), (1280, 1024)))
    from rig.calibrate_cli import calibrate_from_views

    c = calibrate_from_views(views, (300.0, 200.0))
    assert c.distorted
    np.testing.assert_allclose(c.px_to_mm(views[0].px), corners[:, :2], atol=0.05)
    np.testing.assert_allclose(c.mm_to_px(corners[:, :2]), views[0].px, atol=0.05)


def test_board_png_has_its_dpi(tmp_path):
    from PIL import Image

    out = tmp_path / "board.png"
    assert board_main(["-o", str(out), "--dpi", "200", "--square-mm", "25.4"]) == 0
    with Image.open(out) as im:
        assert round(im.info["dpi"][0]) == 200
        assert im.size == (11 * 200, 8 * 200)  # 9x6 squares of 200 px and a margin of one square


# -- the file --------------------------------------------------------------------------------

def example() -> cal.Calibration:
    return cal.sim_calibration(1280, 1024, (63.5, 50.7, 1215.5, 972.3), 0.2, ("left", "right"))


def test_toml_round_trip(tmp_path):
    c = example()
    cal.save_calibration(c, tmp_path / "c.toml")
    back = cal.load_calibration(tmp_path / "c.toml")
    np.testing.assert_array_equal(back.homography, c.homography)
    assert back.tank_mm == c.tank_mm and back.displays == c.displays
    text = (tmp_path / "c.toml").read_text()
    for key in ("[camera]", "homography", "camera_matrix", "dist_coeffs", "reprojection_mm", "[tank]", "width_mm",
                "[display.left]", "wall", "offset_mm"):
        assert key in text


def test_sim_calibration_is_a_scale_from_the_tank_corner():
    c = example()
    np.testing.assert_allclose(c.px_to_mm([[63.5, 50.7], [1215.5, 972.3]]), [[0, 0], [230.4, 184.32]], atol=1e-9)
    assert c.displays["left"].wall == "left" and c.displays["right"].wall == "right"
    assert c.displays["left"].offset_mm == pytest.approx(184.32 / 2)


@pytest.mark.parametrize("wall, point, angle", [
    ("top", (50.0, 0.0), 0.0), ("bottom", (50.0, 80.0), math.pi), ("left", (0.0, 50.0), -math.pi / 2), ("right", (200.0, 50.0), math.pi / 2),
])
def test_glass_faces_the_tank(wall, point, angle):
    c = cal.from_homography(np.eye(3), (200.0, 80.0), 0.0, (200, 80), {"d": cal.DisplayPlacement(wall, 50.0, 100.0, 60.0)})
    p, a = c.glass("d")
    np.testing.assert_allclose(p, point)
    assert a == pytest.approx(angle)
    inward = np.array([-math.sin(a), math.cos(a)])
    centre = np.array([100.0, 40.0])
    assert (centre - p) @ inward > 0  # the tank lies on the glass's inner side


def test_missing_file_names_the_command(tmp_path):
    with pytest.raises(cal.CalibrationError, match=r"no calibration: run `vfish calibrate camera`"):
        cal.load_calibration(tmp_path / "calibration.toml")


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("[tank]", "[tanks]"), r"\[tanks\]: unknown section"),
    (lambda t: t.replace("reprojection_mm", "reproj_mm"), r"\[camera\] reproj_mm: unknown key"),
    (lambda t: t.replace('wall = "left"', 'wall = "up"'), r"\[display.left\] wall: expected one of top, bottom, left, right"),
    (lambda t: t.replace("width_mm = 230.4", 'width_mm = "wide"'), r"\[tank\] width_mm: expected a number"),
    (lambda t: t.replace("homography = [", "homography = [[1.0],"), r"\[camera\] homography: expected 3 rows of 3 numbers"),
    (lambda t: t + "\n[display.extra]\nwall = \"top\"\n", r"\[display.extra\] offset_mm: missing"),
    (lambda t: t.replace("[tank]\nwidth_mm = 230.4\nheight_mm = 184.32\n", ""), r"no \[tank\] section"),
])
def test_bad_files_name_the_key(tmp_path, edit, message):
    path = tmp_path / "c.toml"
    path.write_text(edit(example().to_toml()))
    with pytest.raises(cal.CalibrationError, match=message):
        cal.load_calibration(path)


def test_display_records_its_placement_and_shows_the_pattern(tmp_path):
    out = tmp_path / "calibration.toml"
    cal.save_calibration(example(), out)
    png = tmp_path / "pattern.png"
    try:
        code = display_main(["main", "--headless", "--wall", "bottom", "--offset-mm", "120", "--width-mm", "100",
                             "--height-mm", "56.25", "--png", str(png), "-o", str(out)])
    except Exception as exc:  # no EGL here
        if "EGL" in str(exc) or "OpenGL" in str(exc):
            pytest.skip(str(exc))
        raise
    assert code == 0
    c = cal.load_calibration(out)
    assert c.displays["main"] == cal.DisplayPlacement("bottom", 120.0, 100.0, 56.25)
    assert set(c.displays) == {"left", "right", "main"}
    assert png.exists()


def test_test_pattern_square_is_50_mm():
    from display.testpattern import SQUARE, pattern_image

    img = pattern_image((1000, 500), (200.0, 100.0))  # 5 px per mm
    ys, xs = np.nonzero(np.all(img == SQUARE, axis=2))
    assert xs.max() - xs.min() == pytest.approx(250, abs=2) and ys.max() - ys.min() == pytest.approx(250, abs=2)
    assert np.all(img[0, :] == 255) and np.all(img[:, -1] == 255)  # the frame on the screen's edges


def test_vfish_run_without_a_calibration_stops_at_once_naming_the_command(tmp_path, capsys):
    from rig.cli import main as vfish

    config = tmp_path / "rig.toml"
    config.write_text(f'[capture]\nsource = "v4l2"\n[rig]\nruntime_dir = "{tmp_path / "run"}"\ncalibration = "{tmp_path / "calibration.toml"}"\n')
    assert vfish(["run", "--config", str(config), "--sessions", str(tmp_path / "sessions")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no calibration: run `vfish calibrate camera`" in err[0]
    assert not (tmp_path / "sessions").exists()  # nothing written


def test_the_sim_writes_its_own_exact_calibration():
    from rig.config import load_config

    config = load_config(None, {"capture": {"source": "sim", "width": 640, "height": 512}, "rig": {"displays": ["left", "right"]}})
    c = cal.for_config(config)
    # the sim fish is [fish] length_mm (40) long and 100 px at 640x512: 0.4 mm per px, from the tank's corner
    assert c.mm_per_px_at((320, 256)) == pytest.approx(0.4)
    np.testing.assert_allclose(c.px_to_mm([[31.5, 25.1]]), [[0.0, 0.0]], atol=1e-9)
    assert (c.displays["left"].wall, c.displays["right"].wall) == ("left", "right")


def test_display_must_be_one_of_the_rigs(tmp_path):
    out = tmp_path / "calibration.toml"
    cal.save_calibration(example(), out)
    with pytest.raises(Exception, match=r"display 'side': not one of \[rig\] displays \(main\)"):
        display_main(["side", "--headless", "--wall", "top", "--offset-mm", "1", "-o", str(out)])


@pytest.mark.parametrize("section, key, replacement", [
    ("animator", "mm_per_px", r"calibration.toml \[camera\] homography \(vfish calibrate camera"),
    ("animator", "origin_x_px", r"calibration.toml \[camera\] homography"),
    ("animator", "glass_x_mm", r"calibration.toml \[display.NAME\] wall and offset_mm \(vfish calibrate display NAME\)"),
    ("animator", "screen_width_mm", r"calibration.toml \[display.NAME\] width_mm"),
    ("display", "width_mm", r"calibration.toml \[display.NAME\] width_mm and height_mm"),
    ("display", "height_mm", r"calibration.toml \[display.NAME\] width_mm and height_mm"),
])
def test_one_setting_per_quantity_old_keys_name_their_replacement(tmp_path, section, key, replacement):
    from rig.config import ConfigError, load_config

    path = tmp_path / "rig.toml"
    path.write_text(f"[{section}]\n{key} = 1.0\n")
    with pytest.raises(ConfigError, match=rf"rig.toml: \[{section}\] {key}: removed: .*{replacement}"):
        load_config(path)
    assert f"{key} =" not in load_config(None).to_toml().split(f"[{section}]")[1].split("\n[")[0]


def test_the_nodes_take_their_mm_from_the_calibration():
    from animator.node import build_animator
    from rig.config import load_config

    config = load_config(None, {"capture": {"source": "sim", "width": 640, "height": 512}, "rig": {"displays": ["left", "right"]}})
    right = build_animator(config, "right")
    assert right.cfg.screen_width_mm == pytest.approx(184.32)  # the right wall's height of the sim tank
    # a head at the tank's middle, seen from the right display: along its glass 0, a tank half-width away
    c = cal.for_config(config)
    middle_px = c.mm_to_px([[115.2, 92.16]])[0]
    x, distance = right.calibration.px_to_glass(middle_px)
    assert float(x) == pytest.approx(0.0, abs=1e-6) and float(distance) == pytest.approx(115.2)
