"""The whole tracker on hand-built shapes: an ellipse, a bent capsule, side fins, a vertical fish, a fish
touching the edge, an empty frame; and its per-frame behaviour (ROI, fallback, reset, dtypes)."""

import math
import re

import numpy as np
import pytest

from rig import body
from rig.config import FishConfig
from tests.tracker import shapes
from tracker.config import TrackerConfig
from tracker.pipeline import STEPS, Tracker, to_uint8


def make_tracker(frame_shape=(240, 320), **kw):
    tr = Tracker(TrackerConfig(**kw), FishConfig(), frame_shape)
    tr.learn_background([shapes.blank(*frame_shape)])
    return tr


def angle_diff(a, b):
    return abs(body.wrap_angle(a - b))


def check_pose_fields(pose, n_bones=8):
    assert pose.found
    assert pose.midline.shape == (21, 2)
    assert pose.bones.shape == (n_bones,)
    np.testing.assert_allclose(pose.head, pose.midline[0])
    np.testing.assert_allclose(pose.tail, pose.midline[-1])
    assert pose.heading == pytest.approx(body.wrap_angle(pose.bones[0] + math.pi))
    assert pose.length == pytest.approx(body.cumulative_arc_length(pose.midline)[-1], rel=0.02)
    steps = np.diff(body.cumulative_arc_length(pose.midline))
    np.testing.assert_allclose(steps, steps.mean(), rtol=0.02)  # evenly spaced by arc length
    assert 0.0 <= pose.confidence <= 1.0


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 90.0, 145.0])
def test_ellipse_midline_on_major_axis(angle_deg):
    img = shapes.blank()
    shapes.ellipse(img, (160, 120), (70, 12), angle_deg)
    pose = make_tracker().track(img)
    check_pose_fields(pose)
    a = math.radians(angle_deg)
    u = np.array([math.cos(a), math.sin(a)])
    n = np.array([-u[1], u[0]])
    rel = pose.midline - (160, 120)
    assert np.abs(rel @ n).max() < 1.0  # on the major axis
    ends = sorted([pose.head @ u - 160 * u[0] - 120 * u[1], pose.tail @ u - 160 * u[0] - 120 * u[1]])
    assert ends[0] == pytest.approx(-70, abs=1.5) and ends[1] == pytest.approx(70, abs=1.5)
    assert pose.length == pytest.approx(140, abs=3)
    for b in pose.bones:  # every bone along the axis, one way or the other
        assert min(angle_diff(b, a), angle_diff(b, a + math.pi)) < math.radians(3)


def test_bent_capsule_midline_follows_the_arc():
    img = shapes.blank()
    axis = shapes.capsule_arc(img, (160, 40), 130, math.radians(50), math.radians(130), 18)
    pose = make_tracker().track(img)
    check_pose_fields(pose)
    r = np.hypot(*(pose.midline - (160, 40)).T)
    assert np.abs(r[1:-1] - 130).max() < 1.0
    assert np.abs(r - 130).max() < 3.0  # the round caps end a little off the circle
    arc = 130 * math.radians(80)
    assert pose.length == pytest.approx(arc + 18, abs=4)  # the axis plus the two round caps
    ends = [pose.head, pose.tail]
    ends_true = [axis[0], axis[-1]]
    d = min(np.hypot(*(ends[0] - ends_true[0])) + np.hypot(*(ends[1] - ends_true[1])),
            np.hypot(*(ends[0] - ends_true[1])) + np.hypot(*(ends[1] - ends_true[0])))
    assert d < 2 * (9 + 2)  # each end within a cap radius (+2 px) of the axis end
    bends = body.bends_from_bones(pose.bones)
    assert np.all(np.sign(bends) == np.sign(bends[len(bends) // 2]))  # one steady curl
    t0 = (axis[0] - axis[1]) / np.hypot(*(axis[0] - axis[1]))
    t1 = (axis[-1] - axis[-2]) / np.hypot(*(axis[-1] - axis[-2]))
    truth = np.concatenate([[axis[0] + 9 * t0], axis, [axis[-1] + 9 * t1]])  # the axis with its caps
    if np.hypot(*(pose.head - truth[0])) > np.hypot(*(pose.head - truth[-1])):
        truth = truth[::-1]
    expected = body.bone_angles_from_midline(truth, FishConfig().fractions)
    err = np.abs(body.wrap_angle(pose.bones - expected))
    assert err[1:-1].max() < math.radians(2)
    assert err.max() < math.radians(7)  # the end bones lean with the vertices on the round caps (~2 px)


def test_side_fins_are_filtered_out():
    img = shapes.blank()
    axis = shapes.tapered_fish(img, (70, 120), 0.0, 180, head_radius=14)
    for side in (-1, 1):  # two pectoral fins sticking out sideways at 25 % of the body
        shapes.ellipse(img, (70 + 45, 120 + side * 18), (6, 12), 0.0)
    pose = make_tracker().track(img)
    check_pose_fields(pose)
    assert np.abs(pose.midline[:, 1] - 120).max() < 1.0  # the fins do not pull the midline aside
    assert pose.head[0] == pytest.approx(70 - 14, abs=1.5)  # snout tip at the wide end
    assert pose.tail[0] == pytest.approx(axis[-1, 0] + 2, abs=2.0)
    np.testing.assert_allclose(pose.bones, 0.0, atol=math.radians(2))
    assert pose.heading == pytest.approx(math.pi, abs=math.radians(2)) or pose.heading == pytest.approx(-math.pi, abs=math.radians(2))


def test_vertical_fish_bones_point_down():
    img = shapes.blank(320, 240)
    shapes.tapered_fish(img, (120, 50), math.pi / 2, 200, head_radius=13)
    pose = make_tracker((320, 240)).track(img)
    check_pose_fields(pose)
    assert np.abs(pose.midline[:, 0] - 120).max() < 0.8
    assert pose.head[1] == pytest.approx(50 - 13, abs=1.5)
    np.testing.assert_allclose(pose.bones, math.pi / 2, atol=math.radians(2))
    assert pose.heading == pytest.approx(-math.pi / 2, abs=math.radians(2))


def test_fish_touching_the_edge_is_found_with_low_confidence():
    img = shapes.blank()
    shapes.tapered_fish(img, (120, 120), math.pi, 160, head_radius=12)  # the tail runs off the left edge
    pose = make_tracker().track(img)
    assert pose.found
    assert pose.confidence < 0.5
    assert "edge" in pose.reason


def test_empty_frame_is_not_found():
    tr = make_tracker()
    pose = tr.track(shapes.add_noise(shapes.blank(), 3.0, seed=1))
    assert not pose.found
    assert pose.reason.startswith("no blob")
    assert pose.midline is None and pose.bones is None
    assert tr.last_fallback


def test_tracks_a_moving_fish_in_its_roi_without_flips():
    tr = make_tracker()
    heads = []
    for i in range(30):
        img = shapes.add_noise(shapes.blank(), 3.0, seed=i)
        shapes.tapered_fish(img, (60 + 3 * i, 120), 0.0, 150, head_radius=12)
        pose = tr.track(img)
        assert pose.found
        heads.append(pose.head[0] - (60 + 3 * i - 12))
        assert set(tr.last_timings) == set(STEPS)
    assert np.abs(heads).max() < 1.5  # the head is always the snout tip, never the tail
    assert tr.fallbacks == 1  # only the first frame searched the whole frame


def test_a_fish_much_longer_than_its_running_median_is_low_confidence_with_the_length_in_the_reason():
    tr = make_tracker()
    for i in range(20):
        img = shapes.add_noise(shapes.blank(), 3.0, seed=i)
        shapes.tapered_fish(img, (60 + 2 * i, 120), 0.0, 150, head_radius=12)
        pose = tr.track(img)
        assert pose.found and pose.reason == ""
    img = shapes.add_noise(shapes.blank(), 3.0, seed=99)
    shapes.tapered_fish(img, (100, 120), 0.0, 210, head_radius=12)
    pose = tr.track(img)
    assert pose.found and pose.confidence < 0.5
    m = re.fullmatch(r"length (\d+) px far from its running median", pose.reason)
    assert m is not None, pose.reason
    assert int(m.group(1)) == pytest.approx(pose.length, abs=1)


def test_resting_fish_does_not_melt_into_the_background():
    # no learned background: the first frame (fish in it) starts the model through a grey closing
    cfg = TrackerConfig(background_close_px=41, stripe_rows=64)
    tr = Tracker(cfg, FishConfig())
    img = shapes.add_noise(shapes.blank(), 2.0, seed=3)
    shapes.tapered_fish(img, (80, 120), 0.0, 150, head_radius=12)
    for i in range(200):  # the model is visited ~50 times; the fish never moves
        pose = tr.track(img)
        assert pose.found, f"lost the resting fish at frame {i}: {pose.reason}"
    assert pose.head[0] == pytest.approx(80 - 12, abs=1.5)


def test_uint16_frames_track_like_uint8():
    img8 = shapes.blank()
    shapes.tapered_fish(img8, (70, 120), 0.2, 170, head_radius=12)
    p8 = make_tracker().track(img8)
    tr16 = Tracker(TrackerConfig(), FishConfig())
    tr16.learn_background([shapes.blank().astype(np.uint16) << 8])
    p16 = tr16.track(img8.astype(np.uint16) << 8)
    np.testing.assert_allclose(p16.midline, p8.midline, atol=0.6)


def test_reset_forgets_the_fish():
    tr = make_tracker()
    img = shapes.blank()
    shapes.tapered_fish(img, (70, 120), 0.0, 150, head_radius=12)
    tr.track(img)
    tr.reset()
    assert tr.background.model is None
    assert tr.frames == 0
    pose = tr.track(shapes.blank())  # the empty frame becomes the new background
    assert not pose.found


@pytest.mark.parametrize("bad", [np.zeros((240, 321), np.uint8), np.zeros((240, 320), np.float32), np.zeros((240, 320, 3), np.uint8)])
def test_bad_frames_raise(bad):
    tr = make_tracker()
    with pytest.raises(ValueError, match="frame"):
        tr.track(bad)


def test_constructor_checks_frame_shape():
    with pytest.raises(ValueError, match="frame_shape"):
        Tracker(TrackerConfig(), FishConfig(), (4, 4))


@pytest.mark.parametrize("n_bones", [1, 3, 12])
def test_number_of_bones_follows_fish_config(n_bones):
    img = shapes.blank()
    shapes.tapered_fish(img, (70, 120), 0.0, 170, head_radius=12)
    tr = Tracker(TrackerConfig(), FishConfig(n_bones=n_bones), (240, 320))
    tr.learn_background([shapes.blank()])
    assert tr.track(img).bones.shape == (n_bones,)


def test_to_uint8():
    np.testing.assert_array_equal(to_uint8(np.array([[0, 256, 65535]], np.uint16)), [[0, 1, 255]])
    np.testing.assert_array_equal(to_uint8(np.array([[0, 256, 4095]], np.uint16), bits=12), [[0, 16, 255]])
    with pytest.raises(ValueError, match="bits"):
        to_uint8(np.zeros((2, 2), np.uint16), bits=8)


def test_a_12_bit_camera_is_scaled_by_its_declared_bits_not_by_its_first_frame():
    # the first frame is dim (peaks at 300 of 4095); the light comes up later: nothing saturates
    dim = (shapes.blank(level=19)).astype(np.uint16) * 16 - 4  # about 300
    bright = shapes.blank().astype(np.uint16) * 16  # 3200 of 4095
    tr = Tracker(TrackerConfig(), FishConfig(), bits=12)
    tr.track(dim)
    assert tr.background.model.max() == 19  # 300 / 16, rounded: the first frame fixes no scale
    img = shapes.blank()
    shapes.tapered_fish(img, (70, 120), 0.2, 170, head_radius=12)
    tr.learn_background([bright])
    p12 = tr.track(img.astype(np.uint16) * 16)
    p8 = make_tracker().track(img)
    assert p12.found
    np.testing.assert_allclose(p12.midline, p8.midline, atol=0.6)
    # the frame message's bits win over the tracker's
    tr16 = Tracker(TrackerConfig(), FishConfig())
    tr16.learn_background([bright], bits=12)
    assert tr16.track(img.astype(np.uint16) * 16, bits=12).found


def test_mog2_option_tracks_a_moving_fish():
    tr = Tracker(TrackerConfig(background="mog2"), FishConfig(), (240, 320))
    tr.learn_background([shapes.blank()])
    found = 0
    for i in range(10):
        img = shapes.add_noise(shapes.blank(), 2.0, seed=i)
        shapes.tapered_fish(img, (60 + 4 * i, 120), 0.0, 150, head_radius=12)
        found += tr.track(img).found
    assert found >= 8


def test_full_frame_search_ignores_a_large_faint_difference():
    # half the tank got 15 grey levels darker than the learned background (light drift); the fish
    # must still be found as itself, not as half the tank
    img = shapes.blank()
    img[:, :160] -= 15
    shapes.tapered_fish(img, (200, 120), 0.0, 90, head_radius=8)
    pose = make_tracker().track(img)
    assert pose.found
    assert pose.head[0] == pytest.approx(200 - 8, abs=1.5)
    assert pose.area < 3000


def test_a_lamp_flicker_that_darkens_one_frame_keeps_the_fish_in_its_roi():
    # the whole frame is 12 grey levels darker for one frame (mains flicker): the region's threshold
    # rises with its border at once, so the blob is still the fish, not the whole region
    tr = make_tracker()
    areas = []
    for i in range(24):
        img = shapes.blank(level=188 if i == 20 else 200)
        shapes.tapered_fish(img, (60 + 3 * i, 120), 0.0, 120, head_radius=10, value=48 if i == 20 else 60)
        pose = tr.track(shapes.add_noise(img, 1.5, seed=i))
        assert pose.found, f"frame {i}: {pose.reason}"
        areas.append(pose.area)
    assert tr.fallbacks == 1  # only the first frame searched the whole frame
    assert areas[20] == pytest.approx(np.median(areas), rel=0.15)


def test_a_fish_whose_tail_another_crosses_stays_the_one_followed():
    # the resting fish (the larger, chosen first) has its tail crossed by one swimming right, 8 px a frame
    # (one blob for about 15 frames): the swimmer is cut away from it or the merge coasts, so the resting
    # fish stays the one followed; its snout tip is at (200, 31)
    tr = make_tracker(frame_shape=(240, 640))
    for i in range(45):
        img = shapes.add_noise(shapes.blank(240, 640), 1.5, seed=i)
        shapes.tapered_fish(img, (200, 40), 0.5 * math.pi, 110, head_radius=9)  # resting, head up, tail tip at y = 150
        shapes.tapered_fish(img, (60 + 8 * i, 150), math.pi, 100, head_radius=9)  # swimming, head right
        pose = tr.track(img)
        assert pose.found, f"frame {i}: {pose.reason}"
        if pose.confidence >= 0.5:
            assert pose.head == pytest.approx((200.0, 31.0), abs=2.0), f"frame {i}"
    # the swimmer is past (its tail at x = 60 + 8 * 44 - 100 = 312): the resting fish's midline centres
    # on (200, 91)
    assert pose.confidence > 0.8
    assert pose.midline.mean(axis=0) == pytest.approx((200.0, 91.0), abs=2.0)


def test_debris_on_the_tail_tip_is_cut_away_and_the_tail_runs_on_under_it():
    # a fish swimming right, 2 px a frame, comes to rest with a blob of debris lying over its tail tip: the
    # debris is cut from the blob, and the tail continues straight beneath it to the fish's length
    tr = make_tracker()
    for i in range(40):
        img = shapes.add_noise(shapes.blank(), 2.0, seed=i)
        shapes.tapered_fish(img, (170 + 2 * min(i, 20), 120), math.pi, 140, head_radius=10, tail_radius=3.0)
        if i >= 25:
            shapes.ellipse(img, (58, 120), (15, 12), 0.0, value=120)
        pose = tr.track(img)
        assert pose.found, f"frame {i}: {pose.reason}"
        if i == 24:
            free = pose
    assert tr.last_blob.cut_at is not None
    np.testing.assert_allclose(tr.last_blob.cut_at, [(58.0, 120.0)], atol=2.0)
    # the drawn tail tip is at x = 210 - 140 - 3 = 67 (inside the debris)
    assert pose.length == pytest.approx(free.length, rel=0.02)
    assert pose.tail == pytest.approx(free.tail, abs=2.0)
    assert pose.head == pytest.approx(free.head, abs=0.5)


def test_light_that_dims_is_followed_by_the_background():
    tr = make_tracker(stripe_rows=24)  # the model is visited every 10 frames
    areas = []
    for i in range(300):
        level = 200 - i // 5  # 60 grey levels darker after 300 frames
        img = shapes.add_noise(shapes.blank(level=level), 2.0, seed=i)
        shapes.tapered_fish(img, (60 + (i % 100), 120), 0.0, 120, head_radius=10, value=level - 120)
        pose = tr.track(img)
        assert pose.found, f"frame {i}: {pose.reason}"
        areas.append(pose.area)
    assert max(areas[-50:]) < 1.3 * np.median(areas[:50])  # the dimmed tank did not join the fish


def test_debris_touching_the_snout_lowers_the_confidence():
    tr = make_tracker()
    for i in range(20):
        img = shapes.add_noise(shapes.blank(), 2.0, seed=i)
        shapes.tapered_fish(img, (80, 120), 0.0, 150, head_radius=12)
        assert tr.track(img).confidence > 0.8
    img = shapes.add_noise(shapes.blank(), 2.0, seed=99)
    shapes.tapered_fish(img, (80, 120), 0.0, 150, head_radius=12)
    shapes.ellipse(img, (58, 120), (14, 9), 0.0, value=110)  # a blob of debris stuck on the snout
    pose = tr.track(img)
    assert pose.found and pose.confidence < 0.5
    assert "length" in pose.reason or "head jumped" in pose.reason


def test_config_refuses_a_smallest_blob_larger_than_the_largest():
    from rig.config import ConfigError, build_section

    with pytest.raises(ConfigError, match=r"f.toml: \[tracker\] min_area_px: expected <= max_area_px \(1000\), got 5000"):
        build_section("tracker", {"min_area_px": 5000.0, "max_area_px": 1000.0}, "f.toml")
    assert build_section("tracker", {"min_area_px": 1000.0, "max_area_px": 1000.0}, "f.toml").min_area_px == 1000.0



def test_mog2_option_keeps_a_resting_fish():
    samples = [shapes.add_noise(shapes.blank(), 2.0, seed=s) for s in range(10)]
    for i, img in enumerate(samples):
        shapes.tapered_fish(img, (60 + 20 * i, 60 + 12 * i), 0.3, 120, head_radius=10)
    tr = Tracker(TrackerConfig(background="mog2"), FishConfig(), (240, 320))
    tr.learn_background(samples)
    for i in range(600):  # 3 s at 200 fps in one place: MOG2 alone takes it into the background in ~50 frames
        img = shapes.add_noise(shapes.blank(), 2.0, seed=100 + i)
        shapes.tapered_fish(img, (90, 150), 0.0, 150, head_radius=12)
        pose = tr.track(img)
        assert pose.found, f"lost the resting fish at frame {i}: {pose.reason}"
    assert pose.head[0] == pytest.approx(90 - 12, abs=1.5)


@pytest.mark.parametrize("key, replacement", [("snout_tip", "snout tip"), ("axis_vertices", "subpixel_vertices")])
def test_removed_tracker_keys_are_errors_naming_their_replacement(tmp_path, key, replacement):
    from rig.config import ConfigError, load_config

    cfg = tmp_path / "rig.toml"
    cfg.write_text(f"[tracker]\n{key} = true\n")
    with pytest.raises(ConfigError, match=f"rig.toml: \\[tracker\\] {key}: removed: .*{replacement}"):
        load_config(str(cfg))


def test_a_fish_merged_side_by_side_with_another_never_flips_and_is_followed_after():
    # a resting fish, head up (snout tip at (150, 41)), alone for 20 frames; another, head down, swims in
    # from the right, lies
    # alongside it (one blob whose two ends are a head and a tail of different fish) and swims away again:
    # no pose turns the heading round, the merge is said, and the resting fish is the one followed after
    tr = make_tracker(frame_shape=(240, 320))
    xs = list(range(280, 160, -8)) + [160] * 10 + list(range(168, 290, 8))
    reasons = []
    for i, x in enumerate([None] * 20 + xs):
        img = shapes.add_noise(shapes.blank(240, 320), 1.5, seed=i)
        shapes.tapered_fish(img, (150, 50), 0.5 * math.pi, 110, head_radius=9)
        if x is not None:
            shapes.tapered_fish(img, (x, 170), -0.5 * math.pi, 110, head_radius=9)
        pose = tr.track(img)
        reasons.append(pose.reason)
        if pose.found:
            assert abs(angle_diff(pose.heading, -0.5 * math.pi)) < 0.5 * math.pi, f"frame {i}: heading {pose.heading:.2f}"
    assert any(r.startswith("merged with another body") for r in reasons)
    assert pose.found and pose.confidence > 0.8
    assert pose.head == pytest.approx((150.0, 41.0), abs=2.0)


def test_a_fish_that_two_others_join_is_followed_through_the_merge_not_lost():
    # a resting fish, head right (snout tip at (159, 120)); a pair side by side swims down onto its snout
    # (one blob about three fish large), lies there 8 frames and leaves upward: the merge is followed and
    # said (the search after the blob left its region takes the merge, larger than the fish, not nothing)
    tr = make_tracker(frame_shape=(240, 320))
    ys = [None] * 20 + list(range(-60, 120, 10)) + [120] * 8 + list(range(110, -120, -10))
    merged = []
    for i, y in enumerate(ys):
        img = shapes.add_noise(shapes.blank(240, 320), 1.5, seed=i)
        shapes.tapered_fish(img, (150, 120), math.pi, 100, head_radius=9)
        if y is not None:
            for x in (166, 181):
                shapes.tapered_fish(img, (x, y), -0.5 * math.pi, 100, head_radius=9)
        pose = tr.track(img)
        if y == 120:
            merged.append(pose.reason.startswith("merged with another body"))
        elif y is None or y <= 100:  # apart (at 110 the pair's heads touch its snout)
            assert pose.found and pose.head == pytest.approx((159.0, 120.0), abs=2.0), f"frame {i}"
    assert merged == [True] * 8
    assert pose.found and pose.confidence > 0.8
    assert pose.head == pytest.approx((159.0, 120.0), abs=2.0)
