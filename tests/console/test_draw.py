"""The console's camera image: downscaling, 8-bit conversion; the pose and the zones where the page draws them."""

import cv2
import numpy as np
import pytest

from console import draw


def frame(h=200, w=400, value=60):
    return np.full((h, w), value, np.uint8)


def straight_pose(head=(100.0, 100.0), length=200.0, n=4):
    """A straight fish facing left: head at ``head``, tail ``length`` px to the right (bone angle 0)."""
    hx, hy = head
    mid = [[hx + length * i / 20, hy] for i in range(21)]
    contour = [[hx, hy - 10], [hx + length, hy - 10], [hx + length, hy + 10], [hx, hy + 10]]
    return {"found": True, "head": [hx, hy], "tail": [hx + length, hy], "heading": np.pi, "midline": mid,
            "bones": [0.0] * n, "length": length, "contour": contour}


@pytest.mark.parametrize("bits,value,expected", [(16, 0xABCD, 0xAB), (12, 0x0ABC, 0xAB), (10, 0x02AB, 0xAA), (8, 300, 255)])
def test_uint16_frames_come_down_to_8_bits(bits, value, expected):
    out = draw.to_grey8(np.full((2, 3), value, np.uint16), bits)
    assert out.dtype == np.uint8 and out.shape == (2, 3) and (out == expected).all()


def test_uint8_frames_are_kept_and_bad_ones_refused():
    a = frame()
    assert draw.to_grey8(a) is a
    assert draw.to_grey8(a[:, :, None]).shape == a.shape
    with pytest.raises(ValueError, match=r"pixels: expected a grey frame \(h, w\), got shape \(2, 2, 3\)"):
        draw.to_grey8(np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValueError, match="pixels: expected uint8 or uint16, got float32"):
        draw.to_grey8(np.zeros((2, 2), np.float32))


def test_scale_never_enlarges():
    assert draw.scale_for((1024, 1280), 640) == 0.5
    assert draw.scale_for((100, 200), 640) == 1.0
    with pytest.raises(ValueError, match="width_px"):
        draw.scale_for((100, 200), 0)


def test_the_image_is_the_frame_downscaled_in_grey():
    a = np.zeros((200, 400), np.uint8)
    a[:, 200:] = 200
    before = a.copy()
    img, scale = draw.camera_image(a, width_px=200)
    assert scale == 0.5 and img.shape == (100, 200) and img.dtype == np.uint8
    assert (img[:, :100] == 0).all() and (img[:, 100:] == 200).all()
    assert (a == before).all()  # the frame is not touched
    img, scale = draw.camera_image(np.full((50, 60), 0x0AB0, np.uint16), width_px=640, bits=12)
    assert scale == 1.0 and img.shape == (50, 60) and (img == 0xAB).all()


def test_the_overlay_is_the_pose_in_the_scaled_image():
    shapes = draw.overlay(straight_pose(), scale=0.5)
    assert shapes["head"] == [50.0, 50.0]
    assert shapes["joints"] == [[50.0, 50.0], [75.0, 50.0], [100.0, 50.0], [125.0, 50.0], [150.0, 50.0]]
    assert shapes["midline"][0] == [50.0, 50.0] and shapes["midline"][-1] == [150.0, 50.0] and len(shapes["midline"]) == 21
    assert shapes["contour"] == [[50.0, 45.0], [150.0, 45.0], [150.0, 55.0], [50.0, 55.0]]
    assert shapes["zones"] == []


def test_no_fish_no_overlay_but_the_zones():
    zones = [("left", [[20, 20], [180, 20], [180, 180], [20, 180]]), ("bad", [[1, 1]])]
    for pose in (None, {"found": False, "head": None, "midline": None, "bones": None}):
        shapes = draw.overlay(pose, zones, scale=0.5)
        assert shapes == {"contour": None, "midline": None, "joints": None, "head": None,
                          "zones": [{"name": "left", "points": [[10.0, 10.0], [90.0, 10.0], [90.0, 90.0], [10.0, 90.0]]}]}


def test_a_pose_without_contour_or_bones():
    pose = straight_pose()
    pose["contour"] = None
    pose["bones"] = None
    shapes = draw.overlay(pose, scale=1.0)
    assert shapes["contour"] is None and shapes["joints"] is None
    assert shapes["head"] == [100.0, 100.0] and shapes["midline"][10] == [200.0, 100.0]


def test_bone_chain_follows_the_fractions():
    pose = straight_pose(head=(10.0, 10.0), length=80.0, n=4)
    chain = draw.bone_chain(pose)
    assert np.allclose(chain, [[10, 10], [30, 10], [50, 10], [70, 10], [90, 10]])
    chain = draw.bone_chain(pose, fractions=[0.5, 0.25, 0.125, 0.125])
    assert np.allclose(chain[:, 0], [10, 50, 70, 80, 90])
    # fractions for another N are not used: equal bones
    assert np.allclose(draw.bone_chain(pose, fractions=[0.5, 0.5])[:, 0], [10, 30, 50, 70, 90])
    assert draw.bone_chain({"found": False}) is None and draw.bone_chain(None) is None


def test_jpeg_round_trip():
    img, _ = draw.camera_image(frame(value=128), width_px=200)
    data = draw.encode_jpeg(img, 80)
    assert data[:2] == b"\xff\xd8"
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert back.shape == img.shape
    assert abs(int(back[90, 10]) - 128) <= 3
