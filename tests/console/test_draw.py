"""The console's camera image: downscaling, 8-bit conversion, and the pose and zones drawn where they are."""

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


def test_no_pose_is_the_downscaled_frame_in_grey():
    a = np.zeros((200, 400), np.uint8)
    a[:, 200:] = 200
    img = draw.camera_view(a, None, width_px=200)
    assert img.shape == (100, 200, 3) and img.dtype == np.uint8
    assert (img[:, :, 0] == img[:, :, 1]).all() and (img[:, :, 1] == img[:, :, 2]).all()
    assert (img[:, :100] == 0).all() and (img[:, 100:] == 200).all()
    lost = {"found": False, "head": None, "midline": None, "bones": None}
    assert (draw.camera_view(a, lost, width_px=200) == img).all()


def test_pose_is_drawn_where_it_is_in_the_scaled_image():
    a = frame()
    before = a.copy()
    img = draw.camera_view(a, straight_pose(), width_px=200)  # scale 0.5
    assert (a == before).all()  # the frame is not touched
    # the head ring (radius 5 around (50, 50)) in red, the bones' joints (every 25 px) in magenta
    assert tuple(img[50, 55]) == draw.HEAD and tuple(img[50, 45]) == draw.HEAD
    for x in (75, 100, 125, 150):
        assert tuple(img[50, x]) == draw.BONES
    # the contour's long sides, 5 px above and below the midline, in green
    assert tuple(img[45, 100]) == draw.CONTOUR and tuple(img[55, 100]) == draw.CONTOUR
    # far from the fish, the frame's grey
    assert tuple(img[90, 10]) == (60, 60, 60)


def test_midline_shows_where_no_bone_is():
    pose = straight_pose()
    pose["bones"] = None
    img = draw.camera_view(frame(), pose, width_px=400)  # scale 1: midline along y = 100 from x = 100
    assert tuple(img[100, 150]) == draw.MIDLINE


def test_zones_are_outlined():
    img = draw.camera_view(frame(), None, zones=[("left", [[20, 20], [180, 20], [180, 180], [20, 180]])], width_px=200)
    assert tuple(img[10, 50]) == draw.ZONE  # the top edge at y = 20 / 2
    assert tuple(img[50, 10]) == draw.ZONE  # the left edge
    assert tuple(img[50, 50]) == (60, 60, 60)  # inside, no fill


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
    img = draw.camera_view(frame(value=128), straight_pose(), width_px=200)
    data = draw.encode_jpeg(img, 80)
    assert data[:2] == b"\xff\xd8"
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert back.shape == img.shape
    assert abs(int(back[90, 10, 0]) - 128) <= 3
