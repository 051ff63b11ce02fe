"""Each step of the tracker on small hand-built inputs with exact expected outputs."""

import math

import cv2
import numpy as np
import pytest

from rig import body
from tracker import background as bgm
from tracker import bones as bonesm
from tracker import confidence as conf
from tracker import headtail as ht
from tracker import ends
from tracker import fins as fn
from tracker import midcurve as mc
from tracker import refine as rf
from tracker import segment as seg
from tracker import vertices as vx


def rect_contour(x0, y0, x1, y1):
    """Closed pixel chain around a rectangle, counter-clockwise in image axes (every pixel kept)."""
    top = [(x, y0) for x in range(x0, x1)]
    right = [(x1, y) for y in range(y0, y1)]
    bottom = [(x, y1) for x in range(x1, x0, -1)]
    left = [(x0, y) for y in range(y1, y0, -1)]
    return np.array(top + right + bottom + left, dtype=float)


def ellipse_contour(a, b, n=200, centre=(0.0, 0.0), angle=0.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([centre[0] + c * x - s * y, centre[1] + s * x + c * y], axis=-1)


# ---------------------------------------------------------------------------------- background


def test_learn_background_takes_the_brightest_value_for_a_dark_fish():
    f1 = np.array([[10, 200], [30, 40]], np.uint8)
    f2 = np.array([[50, 100], [20, 90]], np.uint8)
    np.testing.assert_array_equal(bgm.learn_background([f1, f2]), [[50, 200], [30, 90]])
    np.testing.assert_array_equal(bgm.learn_background([f1, f2], "bright"), [[10, 100], [20, 40]])


@pytest.mark.parametrize(
    "frames, match",
    [([], "at least one"), ([np.zeros((2, 2), np.uint8), np.zeros((3, 2), np.uint8)], "shape"),
     ([np.zeros((2, 2), np.float32)], "uint8")],
)
def test_learn_background_checks_its_input(frames, match):
    with pytest.raises(ValueError, match=match):
        bgm.learn_background(frames)


def test_learn_background_checks_polarity():
    with pytest.raises(ValueError, match="polarity"):
        bgm.learn_background([np.zeros((2, 2), np.uint8)], "grey")


def test_running_background_refreshes_one_stripe_per_frame_and_decays():
    rb = bgm.RunningBackground("dark", stripe_rows=2, decay_shift=2, close_px=0)
    rb.set(np.full((4, 3), 100, np.uint8))
    frame = np.full((4, 3), 60, np.uint8)
    frame[0, 0] = 120  # brighter than the model: taken at once
    rb.update(frame)
    # rows 0-1 visited: 100 - ceil(40 / 4) = 90, the bright pixel 120; rows 2-3 untouched
    np.testing.assert_array_equal(rb.model[:2], [[120, 90, 90], [90, 90, 90]])
    np.testing.assert_array_equal(rb.model[2:], 100)
    rb.update(frame)
    np.testing.assert_array_equal(rb.model[2:], 90)
    rb.update(frame, keep_box=(1, 0, 3, 1))  # the fish's box is left alone
    np.testing.assert_array_equal(rb.model[0], [120, 90, 90])
    np.testing.assert_array_equal(rb.model[1], [82, 82, 82])  # 90 - ceil(30 / 4)


def test_running_background_bright_polarity_is_the_mirror():
    rb = bgm.RunningBackground("bright", stripe_rows=4, decay_shift=1, close_px=0)
    rb.set(np.full((4, 2), 50, np.uint8))
    rb.update(np.full((4, 2), 70, np.uint8))
    np.testing.assert_array_equal(rb.model, 60)
    np.testing.assert_array_equal(rb.difference(np.full((4, 2), 65, np.uint8), (0, 0, 2, 4)), 5)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_running_background_stripe_is_the_decay_formula_for_every_shift(polarity):
    """Model minus ceil(excess / 2**shift) toward the frame (dark), the frame where it is beyond the
    model, the keep box untouched: written out with integers, on random pixels."""
    rng = np.random.default_rng(7)
    for shift in range(9):
        rb = bgm.RunningBackground(polarity, stripe_rows=7, decay_shift=shift, close_px=0)
        expected = rng.integers(0, 256, (40, 33)).astype(np.int64)
        rb.set(expected.astype(np.uint8))
        for k in range(12):
            frame = rng.integers(0, 256, (40, 33))
            box = None if k % 3 == 0 else (5, int(rng.integers(0, 40)), 20, int(rng.integers(0, 41)))
            r0 = rb._row
            rb.update(frame.astype(np.uint8), box)
            old, cur = expected[r0 : r0 + 7], frame[r0 : r0 + 7]
            excess = (old - cur) if polarity == "dark" else (cur - old)
            step = -(-excess // 2**shift)  # ceil
            new = np.where(excess > 0, old - step if polarity == "dark" else old + step, cur)
            if box is not None:
                ya, yb = max(box[1], r0) - r0, min(box[3], r0 + 7) - r0
                if yb > ya:
                    new[ya:yb, 5:20] = old[ya:yb, 5:20]
            expected[r0 : r0 + 7] = new
            np.testing.assert_array_equal(rb.model, expected, err_msg=f"shift {shift}, frame {k}")


def test_grey_closing_removes_a_thin_dark_fish_from_the_first_frame():
    img = np.full((40, 60), 200, np.uint8)
    img[18:23, 5:55] = 50
    rb = bgm.RunningBackground(close_px=9)
    rb.update(img)  # no model yet: starts from the closing
    np.testing.assert_array_equal(rb.model, 200)


@pytest.mark.parametrize("kw, match", [(dict(polarity="x"), "polarity"), (dict(stripe_rows=0), "stripe_rows"),
                                        (dict(decay_shift=9), "decay_shift"), (dict(close_px=-1), "close_px")])
def test_running_background_checks_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        bgm.RunningBackground(**kw)


def _noisy(shape, sigma, seed, level=180):
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(level, sigma, shape), 0, 255).round().astype(np.uint8)


def test_noise_sigma_of_frames_with_known_noise():
    frames = [_noisy((120, 160), 3.0, seed) for seed in range(6)]
    frames[2][40:60, 20:120] = 40  # a fish in one frame moves the estimate little
    assert bgm.noise_sigma(frames) == pytest.approx(3.0, rel=0.1)
    assert bgm.noise_sigma(frames[:1]) == 0.0
    assert bgm.noise_sigma([np.full((40, 40), 100, np.uint8)] * 3) == 0.5


def test_mog2_primed_from_noisy_samples_does_not_take_the_noise_for_foreground():
    samples = [_noisy((120, 160), 4.0, seed) for seed in range(20)]
    for i, f in enumerate(samples):  # the fish, somewhere else in each sample
        f[50:62, 5 + 7 * i : 45 + 7 * i] = 60
    background = bgm.learn_background(samples)
    frame = _noisy((120, 160), 4.0, 99)
    frame[80:92, 40:100] = 60
    primed = bgm.Mog2Background()
    primed.set(background, samples)
    mask = primed.difference(frame, (0, 0, 160, 120))
    assert (mask[80:92, 40:100] == 255).mean() > 0.95  # the fish is foreground
    noise = np.ones(mask.shape, bool)
    noise[78:94, 38:102] = False
    assert (mask[noise] == 255).mean() < 0.01  # the tank is not
    bare = bgm.Mog2Background()
    bare.set(background)  # a noise-free image: MOG2 learns no variance
    assert (bare.difference(frame, (0, 0, 160, 120))[noise] == 255).mean() > 0.1


def test_mog2_learns_nothing_inside_the_keep_box():
    samples = [_noisy((80, 100), 2.0, seed) for seed in range(10)]
    mog = bgm.Mog2Background(learning_rate=0.05)
    mog.set(bgm.learn_background(samples), samples)
    frame = _noisy((80, 100), 2.0, 50)
    frame[30:40, 20:70] = 60  # a fish that rests for 200 frames
    for _ in range(200):
        mog.update(frame, keep_box=(15, 25, 75, 45))
    assert (mog.difference(frame.copy(), (0, 0, 100, 80))[30:40, 20:70] == 255).mean() > 0.95
    for _ in range(200):
        mog.update(frame)  # without the box it fades into the model
    assert (mog.difference(frame.copy(), (0, 0, 100, 80))[30:40, 20:70] == 255).mean() < 0.05


def test_difference_saturates_at_zero():
    b = np.array([[100, 100]], np.uint8)
    f = np.array([[40, 130]], np.uint8)
    np.testing.assert_array_equal(bgm.difference(b, f, (0, 0, 2, 1)), [[60, 0]])
    np.testing.assert_array_equal(bgm.difference(b, f, (0, 0, 2, 1), "bright"), [[0, 30]])


# ---------------------------------------------------------------------------------- segment


def test_robust_level_and_auto_threshold():
    samples = np.array([1, 2, 3, 4, 100], np.uint8)
    med, sigma = seg.robust_level(samples)
    assert med == 3.0 and sigma == pytest.approx(1.4826)
    assert seg.auto_threshold(samples, noise_k=2.0, min_threshold=1.0) == pytest.approx(3 + 2 * 1.4826)
    assert seg.auto_threshold(samples, noise_k=2.0, min_threshold=20.0) == 20.0
    with pytest.raises(ValueError, match="noise_k"):
        seg.auto_threshold(samples, noise_k=0)
    with pytest.raises(ValueError, match="empty"):
        seg.robust_level(np.zeros(0))


def test_border_samples_are_the_frame_of_the_image():
    img = np.arange(12).reshape(3, 4)
    np.testing.assert_array_equal(np.sort(seg.border_samples(img)), [0, 1, 2, 3, 4, 7, 8, 9, 10, 11])


def test_fish_mask_and_contours_keep_every_boundary_pixel():
    diff = np.zeros((10, 12), np.uint8)
    diff[2:6, 3:9] = 50
    mask, _ = seg.fish_mask(diff, 20)
    assert mask.sum() == 24 * 255
    contours = seg.find_contours(mask, offset=(100, 200))
    assert len(contours) == 1
    pts = contours[0].reshape(-1, 2)
    assert len(pts) == 2 * (6 - 1) + 2 * (4 - 1)  # CHAIN_APPROX_NONE: every border pixel
    assert pts[:, 0].min() == 103 and pts[:, 1].max() == 205


def test_select_blob_by_area_and_nearest_position():
    mask = np.zeros((60, 80), np.uint8)
    mask[10:20, 10:20] = 255  # 100 px^2 at (14.5, 14.5)
    mask[30:50, 40:60] = 255  # 400 px^2 at (49.5, 39.5)
    mask[5:7, 70:72] = 255  # speck
    contours = seg.find_contours(mask)
    big = seg.select_blob(contours, 50, 1000, mask.shape)
    assert big and big.area == pytest.approx(400, abs=1) and big.box == (40, 30, 60, 50)
    np.testing.assert_allclose(big.centroid, (49.5, 39.5), atol=0.1)
    near = seg.select_blob(contours, 50, 1000, mask.shape, near=(10, 10))
    assert near.box == (10, 10, 20, 20) and near.candidates == 2
    none = seg.select_blob(contours, 1000, 5000, mask.shape)
    assert not none and "no blob" in none.reason


def test_select_blob_gate_leaves_out_blobs_far_from_the_prediction():
    mask = np.zeros((60, 80), np.uint8)
    mask[10:20, 10:20] = 255  # centroid (14.5, 14.5)
    mask[30:50, 40:60] = 255  # centroid (49.5, 39.5)
    contours = seg.find_contours(mask)
    diff = mask // 4
    # nearest within the gate; the larger, more fish-like blob is beyond it
    near = seg.select_blob(contours, 50, 1000, mask.shape, near=(10, 10), diff=diff, length=40.0, gate=10.0)
    assert near.box == (10, 10, 20, 20) and near.candidates == 1
    # both beyond it: no blob rather than another fish
    none = seg.select_blob(contours, 50, 1000, mask.shape, near=(10, 10), diff=diff, length=40.0, gate=5.0)
    assert not none and none.candidates == 0
    assert seg.select_blob(contours, 50, 1000, mask.shape, near=(10, 10), diff=diff, length=40.0, gate=60.0).candidates == 2


def test_select_blob_flags_frame_and_region_edges():
    mask = np.zeros((40, 40), np.uint8)
    mask[0:10, 5:20] = 255
    blob = seg.select_blob(seg.find_contours(mask), 10, 1000, mask.shape)
    assert blob.touches_edge and not blob.touches_roi
    mask2 = np.zeros((40, 40), np.uint8)
    mask2[10:20, 10:20] = 255
    roi_blob = seg.select_blob(seg.find_contours(mask2[10:30, 10:30], offset=(10, 10)), 10, 1000, mask2.shape, region=(10, 10, 30, 30))
    assert roi_blob.touches_roi and not roi_blob.touches_edge


def test_expand_box_clips_to_the_frame():
    assert seg.expand_box((10, 10, 20, 20), 5, (100, 100)) == (5, 5, 25, 25)
    assert seg.expand_box((2, 3, 98, 99), 5.5, (100, 100)) == (0, 0, 100, 100)


def body_with_tail(w=200, h=60):
    """A mask: a body (a bar 20 px wide, x 20..119) and a thin tail (4 px wide, x 120..159), row 30."""
    m = np.zeros((h, w), np.uint8)
    m[20:40, 20:120] = 255
    m[28:32, 120:160] = 255
    return m


def test_without_foreign_cores_leaves_a_fish_with_a_thin_tail_alone():
    assert seg.without_foreign_cores(body_with_tail(), 5.0) is None


def test_without_foreign_cores_cuts_a_disc_at_the_tail_tip_and_keeps_the_tail():
    m = body_with_tail()
    cv2.circle(m, (170, 30), 12, 255, -1)  # debris at the tail tip, joined only by the tail
    fish, centres, core = seg.without_foreign_cores(m, 5.0)
    np.testing.assert_allclose(centres, [(170.0, 30.0)], atol=0.5)
    np.testing.assert_allclose(core, (69.5, 29.5), atol=0.5)  # the body's middle
    np.testing.assert_array_equal(fish[20:40, 20:120], 255)  # the body
    np.testing.assert_array_equal(fish[28:32, 120:152], 255)  # the tail, to 18 px from the disc's centre
    assert not fish[:, 160:].any()  # the disc: within its radius plus one of its core, cleared


def test_without_foreign_cores_keeps_the_core_nearest_the_fish_and_refuses_to_cut_a_fish_in_two():
    m = np.zeros((60, 200), np.uint8)
    cv2.circle(m, (40, 30), 15, 255, -1)
    cv2.circle(m, (150, 30), 20, 255, -1)
    m[28:32, 40:150] = 255  # two bodies joined by a thin bridge
    fish, centres, _ = seg.without_foreign_cores(m, 5.0, near=(45, 30))  # the smaller one is the fish
    np.testing.assert_allclose(centres, [(150.0, 30.0)], atol=0.5)
    np.testing.assert_array_equal(fish[:, :124], m[:, :124])  # the small body and the bridge
    assert not fish[:, 130:].any()
    _, centres, _ = seg.without_foreign_cores(m, 5.0)  # without a prediction, the larger one
    np.testing.assert_allclose(centres, [(40.0, 30.0)], atol=0.5)
    m = body_with_tail()
    m[28:32, 160:199] = 255
    cv2.circle(m, (170, 30), 12, 255, -1)  # the tail runs on across the disc: no cut
    assert seg.without_foreign_cores(m, 5.0) is None


def test_core_glance_says_whether_a_blob_has_another_core_worth_cutting_and_where_its_largest_is():
    m = body_with_tail()
    for radius in (5.0, 7.0):  # shrunk by 1 and by 2
        several, core = seg.core_glance(m, radius)
        assert not several
        np.testing.assert_allclose(core, (69.5, 29.5), atol=1.0)  # the body's middle
    cv2.circle(m, (170, 30), 12, 255, -1)
    assert seg.core_glance(m, 5.0)[0] and seg.core_glance(m, 7.0)[0]
    assert not seg.core_glance(m, 5.0, min_fraction=0.9)[0]  # the disc's core is smaller than the body's
    assert seg.core_glance(np.zeros((20, 20), np.uint8), 5.0) == (False, None)


def test_without_foreign_cores_checks_its_input():
    with pytest.raises(ValueError, match="radius"):
        seg.without_foreign_cores(body_with_tail(), 0.0)
    with pytest.raises(ValueError, match="uint8"):
        seg.without_foreign_cores(body_with_tail().astype(np.float32), 5.0)


# ---------------------------------------------------------------------------------- vertices


def test_signed_area_of_a_square():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert vx.signed_area(sq) == pytest.approx(1.0)
    assert vx.signed_area(sq[::-1]) == pytest.approx(-1.0)


def test_tip_sharpness_is_highest_at_the_ends_of_an_ellipse():
    c = ellipse_contour(40, 8, 200)
    s = vx.tip_sharpness(c, 10)
    assert {int(np.argmax(s[:100])), int(np.argmax(s[100:])) + 100} == {0, 100}
    # point 0 of the ellipse (40 cos t, 8 sin t), t = 2 pi i / 200: the cosine between its chords to points -10 and +10
    a, b = c[-10] - c[0], c[10] - c[0]
    assert s[0] == pytest.approx(a @ b / np.hypot(*a) / np.hypot(*b), abs=1e-12)
    with pytest.raises(ValueError, match="k must be"):
        vx.tip_sharpness(c, 100)


def test_tip_sharpness_marks_concave_points():
    # an L shape: the inner corner at index 3 is concave
    ell = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4], [0, 2], [0, 1]], float)
    s = vx.tip_sharpness(ell, 1)
    assert s[3] < -1.0 and s[1] > -1.0


@pytest.mark.parametrize("angle", [0.0, 0.7, math.pi / 2, 2.5])
@pytest.mark.parametrize("method", ["curvature", "rect"])
def test_vertex_estimates_find_the_ends_of_an_ellipse(angle, method):
    c = ellipse_contour(50, 9, 240, centre=(100, 80), angle=angle)
    pair = vx.estimate_curvature(c) if method == "curvature" else vx.estimate_rect(c)
    assert pair
    assert {pair.i, pair.j} == {0, 120}


def test_curvature_estimate_holds_in_a_c_bend_where_the_rectangle_fails():
    # a thin C: the two tips are close together, the long axis of the box runs across the body
    a = np.linspace(-0.9 * np.pi, 0.9 * np.pi, 120)
    outer = np.stack([40 * np.cos(a), 40 * np.sin(a)], axis=-1)
    inner = np.stack([32 * np.cos(a[::-1]), 32 * np.sin(a[::-1])], axis=-1)
    c = np.concatenate([outer, inner])
    pair = vx.estimate_curvature(c)
    tips = {0, 119, 120, 239}
    assert min(abs(pair.i - t) for t in tips) <= 12 and min(abs(pair.j - t) for t in tips) <= 12
    assert np.sign(c[pair.i, 1]) != np.sign(c[pair.j, 1])  # one on each end of the C
    rect = vx.estimate_rect(c)
    assert min(abs(rect.i - t) for t in tips) > 5 or min(abs(rect.j - t) for t in tips) > 5  # the paper's estimate misses


def test_refine_vertex_centres_an_off_centre_estimate_in_the_cap():
    # a capsule with round caps of radius 5: right cap from (50, 0) over (55, 5) to (50, 10)
    t = np.linspace(-np.pi / 2, np.pi / 2, 31)
    cap_r = np.stack([50 + 5 * np.cos(t), 5 + 5 * np.sin(t)], axis=-1)
    bottom = np.stack([np.linspace(50, 10, 41)[1:-1], np.full(39, 10.0)], axis=-1)
    cap_l = np.stack([10 - 5 * np.cos(t), 5 - 5 * np.sin(t)], axis=-1)
    top = np.stack([np.linspace(10, 50, 41)[1:-1], np.zeros(39)], axis=-1)
    c = np.concatenate([cap_r, bottom, cap_l, top])
    apex = 15  # (55, 5)
    for start in (apex - 5, apex + 4):
        r = rf.refine_vertex(c, start, span=40)
        assert r.ok and abs(r.index - apex) <= 1


def test_refine_vertex_says_why_when_the_sides_never_go_parallel():
    circle = ellipse_contour(20, 20, 100)
    r = rf.refine_vertex(circle, 0, span=10)
    assert not r and "did not refine" in r.reason and r.index == 0


def test_centre_between_corners_moves_to_the_middle_of_a_broad_end():
    c = rect_contour(0, 0, 80, 20)  # the right end x = 80 runs from index 80 (top) to 100 (bottom)
    assert vx.centre_between_corners(c, 86, window=15, k=4) == 90
    ellipse = ellipse_contour(50, 9, 240)
    assert vx.centre_between_corners(ellipse, 0) == 0  # a pointed end stays
    assert vx.centre_between_corners(c, (86, 94), window=15, k=4) == [90, 90]  # several in one go


def test_extreme_point_averages_the_flat_top():
    c = rect_contour(0, 0, 10, 4)
    np.testing.assert_allclose(ends.extreme_point(c, 2, (0.0, -1.0), 20), (5.0, 0.0))


def test_split_sides_runs_both_sides_from_h_to_t():
    c = np.arange(20, dtype=float).reshape(10, 2)
    a, b = rf.split_sides(c, 2, 6)
    np.testing.assert_array_equal(a[:, 0], [4, 6, 8, 10, 12])
    np.testing.assert_array_equal(b[:, 0], [4, 2, 0, 18, 16, 14, 12])
    with pytest.raises(ValueError, match="different"):
        rf.split_sides(c, 3, 13)


# ---------------------------------------------------------------------------------- middle curve


def test_fin_filter_drops_a_bump_on_one_side():
    x = np.arange(0, 41, dtype=float)
    a = np.stack([x, np.zeros_like(x)], axis=-1)
    b = np.stack([x, np.full_like(x, 10.0)], axis=-1)
    b[18:23, 1] = [14, 18, 20, 18, 14]  # a fin sticking out of side B
    f = fn.filter_fins(a, b)
    assert not set(range(19, 22)) & set(f.keep_b.tolist())
    assert f.keep_a.size == 41
    assert f.nearest_in_b.shape == (41,) and f.nearest_in_a.shape == (41,)


def test_middle_curve_of_two_parallel_sides_is_the_centre_line():
    x = np.arange(0, 41, dtype=float)
    a = np.stack([x, np.zeros_like(x)], axis=-1)
    b = np.stack([x, np.full_like(x, 10.0)], axis=-1)
    a[0] = b[0] = (-5.0, 5.0)
    a[-1] = b[-1] = (45.0, 5.0)
    f = fn.filter_fins(a, b)
    curve = mc.middle_curve(a, b, f, caps=(2, 2, 2, 2), smooth=5)
    assert curve
    np.testing.assert_allclose(curve.points[1:-1, 1], 5.0)
    np.testing.assert_allclose(curve.points[[0, -1]], [(-5, 5), (45, 5)])
    assert np.all(np.diff(curve.points[:, 0]) > 0)
    np.testing.assert_allclose(curve.widths, 10.0)


def test_middle_curve_positions_order_pairs_of_thinned_sides():
    x = np.arange(0, 41, dtype=float)
    a = np.stack([x, np.zeros_like(x)], axis=-1)
    b = np.stack([x, np.full_like(x, 10.0)], axis=-1)
    a[0] = b[0] = (-5.0, 5.0)
    a[-1] = b[-1] = (45.0, 5.0)
    # the default positions are i / (N - 1): passing them gives the same curve
    even = (np.arange(41) / 40.0, np.arange(41) / 40.0)
    plain = mc.middle_curve(a, b, fn.filter_fins(a, b), caps=(2, 2, 2, 2), smooth=5)
    given = mc.middle_curve(a, b, fn.filter_fins(a, b), caps=(2, 2, 2, 2), smooth=5, positions=even)
    np.testing.assert_array_equal(given.points, plain.points)
    np.testing.assert_array_equal(given.u, plain.u)
    # thinned middles: u is each pair's place on the unthinned sides
    keep = np.array([0, 1, 2, 3, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 34, 36, 37, 38, 39, 40])
    ta, tb = a[keep], b[keep]
    curve = mc.middle_curve(ta, tb, fn.filter_fins(ta, tb), caps=(2, 2, 2, 2), smooth=5, positions=(keep / 40.0, keep / 40.0))
    assert curve
    # pairs across the body (the slanted ends are not), each twice (mutual nearest), at their unthinned places
    np.testing.assert_allclose(curve.u, np.repeat(keep[4:-4], 2) / 40.0)
    np.testing.assert_allclose(curve.points[1:-1, 1], 5.0)
    assert np.all(np.diff(curve.points[:, 0]) > 0)


def test_middle_curve_says_why_when_the_sides_do_not_match():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    curve = mc.middle_curve(a, a.copy(), fn.filter_fins(a, a.copy()), caps=(1, 1, 1, 1))
    assert not curve and "do not match" in curve.reason


def test_moving_average_keeps_the_ends():
    p = np.array([[0, 0], [1, 3], [2, 0], [3, 3], [4, 0]], float)
    out = mc.moving_average(p, 3)
    np.testing.assert_allclose(out[:, 0], [0, 1, 2, 3, 4])
    np.testing.assert_allclose(out[:, 1], [0, 1, 2, 1, 0])
    with pytest.raises(ValueError, match="window"):
        mc.moving_average(p, 0)


def test_half_level_crossing_finds_the_edge_of_a_ramp():
    img = np.zeros((5, 20), np.uint8)
    img[:, :10] = 100
    img[:, 10] = 50  # edge at x = 10 (half-way between 100 and 0)
    edge = ends.half_level_crossing(img, (9.0, 2.0), (1.0, 0.0), background=0.0)
    np.testing.assert_allclose(edge, (10.0, 2.0), atol=1e-6)
    assert ends.half_level_crossing(img, (1.0, 2.0), (-1.0, 0.0)) is None  # leaves the image


def parabola_head(tip, angle, r=2.0, contrast=80.0, blur=0.0, size=(48, 64), ss=10):
    """A snout: the parabola u = -v^2 / (2 r) (radius r at its tip) facing ``angle``, 20 px long, each
    pixel its exact coverage (1/ss sampling) times ``contrast``, then a Gaussian blur of sigma ``blur``."""
    h, w = size
    ys, xs = np.mgrid[0 : h * ss, 0 : w * ss]
    x, y = (xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5
    ux, uy = math.cos(angle), math.sin(angle)
    u = (x - tip[0]) * ux + (y - tip[1]) * uy
    v = -(x - tip[0]) * uy + (y - tip[1]) * ux
    img = ((u <= -v * v / (2.0 * r)) & (u > -20.0)).reshape(h, ss, w, ss).mean(axis=(1, 3)) * contrast
    return (cv2.GaussianBlur(img, (0, 0), blur) if blur else img).astype(np.float32)


def test_snout_tip_finds_the_tip_of_a_parabola():
    tip = (40.3, 24.6)
    img = parabola_head(tip, 0.0)
    np.testing.assert_allclose(ends.snout_tip(img, (39.6, 24.6), (1.0, 0.0), 2.5, 6.0, 7.0), tip, atol=0.05)
    # the contrast cancels
    a = ends.snout_tip(parabola_head(tip, 0.0, contrast=30.0), (39.6, 24.6), (1.0, 0.0), 2.5, 6.0, 7.0)
    b = ends.snout_tip(parabola_head(tip, 0.0, contrast=120.0), (39.6, 24.6), (1.0, 0.0), 2.5, 6.0, 7.0)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_snout_tip_follows_a_head_turned_from_the_given_axis():
    # the point furthest along the given axis lies r * tan(0.15) = 0.3 px across from the tip
    tip = (40.3, 24.6)
    for angle in (0.15, -0.15):
        img = parabola_head(tip, angle)
        np.testing.assert_allclose(ends.snout_tip(img, (39.6, 24.6), (1.0, 0.0), 2.5, 6.0, 7.0), tip, atol=0.08)


def test_snout_tip_lies_beyond_the_half_level_edge_of_a_blurred_snout():
    tip = (40.3, 24.6)
    img = parabola_head(tip, 0.0, r=1.0, blur=0.8)  # a 70 px fish's snout in the sim's blur
    edge = ends.half_level_crossing(img, (38.3, 24.6), (1.0, 0.0), background=0.0)
    assert tip[0] - edge[0] > 0.4  # the half level falls inside the rounded tip
    x, y = ends.snout_tip(img, edge, (1.0, 0.0), 2.5, 6.0, 7.0)
    # the blur's leak across the cut puts it 0.2 px beyond the tip
    assert 0.0 < x - tip[0] < 0.25 and abs(y - tip[1]) < 0.01


def test_snout_tip_is_none_where_its_grid_leaves_the_image():
    img = parabola_head((60.0, 24.6), 0.0)
    assert ends.snout_tip(img, (59.3, 24.6), (1.0, 0.0), 2.5, 6.0, 7.0) is None


def test_extend_tail_runs_a_short_tail_on_straight_under_the_cut_body():
    poly = np.array([(0.0, 0.0), (50.0, 0.0), (80.0, 0.0)])
    out = ends.extend_tail(poly, 100.0, [(90.0, 2.0)], 30.0)
    np.testing.assert_allclose(out, [(0, 0), (50, 0), (80, 0), (100, 0)])
    bent = np.array([(0.0, 0.0), (60.0, 0.0), (60.0, 40.0)])  # the last tenth points down
    np.testing.assert_allclose(ends.extend_tail(bent, 110.0, [(60.0, 50.0)], 30.0)[-1], (60.0, 50.0))


def test_extend_tail_leaves_a_curve_by_the_head_or_long_enough_alone():
    poly = np.array([(0.0, 0.0), (80.0, 0.0)])
    for length, cut in ((100.0, [(-10.0, 0.0)]), (70.0, [(90.0, 0.0)]), (100.0, [(200.0, 0.0)]), (100.0, np.zeros((0, 2)))):
        np.testing.assert_array_equal(ends.extend_tail(poly, length, cut, 30.0), poly)


# ---------------------------------------------------------------------------------- bones


@pytest.mark.parametrize("angle", [0.0, 0.5, math.pi / 2, -math.pi / 2, 3.0])
def test_fit_bones_of_a_straight_midline_give_its_direction(angle):
    t = np.linspace(0, 100, 30)
    mid = np.stack([20 + t * math.cos(angle), 30 + t * math.sin(angle)], axis=-1)
    angles, joints = bonesm.fit_bones(mid, body.bone_fractions(4))
    np.testing.assert_allclose(body.wrap_angle(angles - angle), 0.0, atol=1e-9)
    np.testing.assert_allclose(joints[[0, -1]], mid[[0, -1]], atol=1e-9)


def test_fit_chain_recovers_the_angles_of_a_bone_chain():
    fr = body.bone_fractions(5, [1, 2, 2, 2, 1])
    angles = np.array([0.2, 0.1, -0.1, -0.3, -0.2])
    mid = body.midline_from_bone_angles((10, 10), angles, 160, fr, k=401)
    chain = bonesm.fit_chain(mid, fr)
    np.testing.assert_allclose(chain.bones, angles, atol=2e-3)
    np.testing.assert_allclose(chain.midline, body.resample_by_arc_length(mid, 21), atol=1e-9)
    np.testing.assert_allclose(chain.joints, body.joints(mid, fr), atol=1e-9)
    assert chain.length == pytest.approx(np.hypot(*np.diff(chain.midline, axis=0).T).sum())


def test_fit_chain_of_a_vertical_line_points_down():
    mid = np.stack([np.full(11, 5.0), np.linspace(0.0, 100.0, 11)], axis=1)
    chain = bonesm.fit_chain(mid, [0.25] * 4)
    np.testing.assert_allclose(chain.bones, math.pi / 2)
    assert chain.length == pytest.approx(100.0)


def test_fit_bones_checks_samples():
    with pytest.raises(ValueError, match="samples"):
        bonesm.fit_bones(np.array([[0, 0], [1, 0]], float), [1.0], samples=1)


# ---------------------------------------------------------------------------------- head / tail


def test_width_and_motion_evidence():
    u = np.linspace(0, 1, 11)
    w = 10 - 8 * u  # wide at the first end
    # front (u 0.1-0.4): 9.2, 8.4, 7.6, 6.8 -> 8; back (u 0.6-0.9): 5.2, 4.4, 3.6, 2.8 -> 4
    assert ht.width_evidence(u, w) == pytest.approx((8.0 - 4.0) / (8.0 + 4.0))
    assert ht.width_evidence(u, w[::-1]) < 0
    assert ht.width_evidence(np.array([0.5]), np.array([3.0])) == 0.0
    assert ht.motion_evidence((2, 0), (10, 0), (0, 0), 0.5) == pytest.approx(1.0)
    assert ht.motion_evidence((0, -2), (10, 0), (0, 0), 0.5) == pytest.approx(0.0)
    assert ht.motion_evidence((0.1, 0), (10, 0), (0, 0), 0.5) == 0.0


def test_widest_and_darkness_cues():
    u = np.linspace(0, 1, 21)
    w = np.interp(u, [0, 0.25, 0.5, 1], [2, 10, 2, 1])  # widest a quarter of the way from the first end
    assert ht.widest_evidence(u, w) == pytest.approx(0.5)
    assert ht.widest_evidence(u, w[::-1]) == pytest.approx(-0.5)
    diff = np.zeros((10, 40), np.uint8)
    diff[:, :20] = 80  # dark front half
    diff[:, 20:] = 20
    pts = np.stack([np.linspace(5, 34, 21), np.full(21, 5.0)], axis=1)
    prof = ht.darkness_profile(diff, (0, 0), pts)
    assert prof[0] == 80 and prof[-1] == 20
    np.testing.assert_allclose(ht.darkness_profile(diff, (-3, 0), pts - (3, 0)), prof)  # frame points, region origin
    cues = ht.HeadTail().cues((0, 0), (100, 0), u, w, prof)
    assert cues["width"] > 0.9 and cues["darkness"] > 0.9 and cues["motion"] == 0.0


def _fish_frames(h, n, first_wide=True, start=0.0, speed=0.0):
    """n frames of a straight fish along x; its wide end first or second; moving ``speed`` px a frame."""
    u = np.linspace(0, 1, 11)
    w = 10 - 8 * u if first_wide else 2 + 8 * u
    out = []
    for i in range(n):
        x = start + speed * i
        out.append(h.decide((x, 0.0), (x + 100.0, 0.0), u, w, (x + 50.0, 0.0), key=i))
    return out


def test_head_tail_needs_the_flip_cost_in_contrary_evidence_to_turn():
    h = ht.HeadTail(flip_frames=3, lost_frames=2, weights={"widest": 0.0, "darkness": 0.0, "motion": 0.0})
    got = _fish_frames(h, 10)
    assert got[0].first_is_head and got[0].by == "evidence"
    assert all(g.first_is_head and g.by == "continuity" for g in got[1:])
    # the width cue (about 1 a frame) turns: the cost difference, held at the flip cost plus a frame's
    # evidence (4), falls by 1 a frame; the orientation turns when it is below 0, at the 4th contrary frame
    u = np.linspace(0, 1, 11)
    got = [h.decide((0.0, 0.0), (100.0, 0.0), u, 2 + 8 * u, (50.0, 0.0), key=i) for i in range(10, 15)]
    assert [g.first_is_head for g in got] == [True, True, True, False, False]
    assert [g.by for g in got] == ["continuity", "continuity", "continuity", "flip", "continuity"]


def test_head_tail_without_cues_keeps_the_orientation_continuity_carries():
    # frames of a merge give no evidence: ten frames whose widths say the other end is the head turn nothing
    h = ht.HeadTail(flip_frames=3, lost_frames=2, weights={"widest": 0.0, "darkness": 0.0, "motion": 0.0})
    _fish_frames(h, 10)
    u = np.linspace(0, 1, 11)
    got = [h.decide((0.0, 0.0), (100.0, 0.0), u, 2 + 8 * u, (50.0, 0.0), key=i, cues=False) for i in range(10, 20)]
    assert all(g.first_is_head and g.by == "continuity" and g.evidence == 0.0 for g in got)


def test_head_tail_revisions_turn_a_wrong_start_backwards():
    # the first 5 frames look wide at the tail (a broad opaque caudal fin), then the fish swims toward its first end
    h = ht.HeadTail(flip_frames=4, lost_frames=2, weights={"widest": 0.0, "darkness": 0.0})
    u = np.linspace(0, 1, 11)
    live = []
    for i in range(30):
        x = -3.0 * i  # moving toward -x, the first end
        w = 2 + 8 * u if i < 5 else 10 - 8 * u
        live.append(h.decide((x, 0.0), (x + 100.0, 0.0), u, w, (x + 50.0, 0.0), key=i).first_is_head)
    assert live[0] is False and live[-1] is True  # the live decision starts wrong, then turns
    wrong = [i for i, v in enumerate(live) if not v]
    assert h.corrections() == len(wrong)  # the live count, nothing settled
    assert h.take_settled() == ([], 0)  # the segment is still open from its first frame
    assert h.revisions() == wrong  # the trace back turns exactly the wrong frames
    assert h.corrected == len(wrong)
    assert h.revisions() == []  # settled once


def test_head_tail_continuity_follows_swapped_vertices_and_forgets_when_lost():
    h = ht.HeadTail(flip_frames=5, lost_frames=2)
    u = np.linspace(0, 1, 11)
    w = 10 - 8 * u
    h.decide((0, 0), (100, 0), u, w, (50, 0))
    o = h.decide((101, 0), (1, 0), u, w[::-1], (51, 0))  # same fish, vertices listed the other way round
    assert not o.first_is_head and o.by == "continuity"
    h.lost()
    h.lost()
    o = h.decide((101, 0), (1, 0), u, w, (51, 0))
    assert o.by == "evidence" and o.first_is_head


def test_head_tail_checks_parameters():
    with pytest.raises(ValueError, match="flip_frames"):
        ht.HeadTail(flip_frames=0.5)
    with pytest.raises(ValueError, match="lost_frames"):
        ht.HeadTail(lost_frames=0)


# ---------------------------------------------------------------------------------- confidence


def test_ratio_factor_and_combine():
    assert conf.ratio_factor(100, 100) == 1.0
    assert conf.ratio_factor(100 * math.e**0.35, 100, 0.35) == pytest.approx(math.exp(-1))
    assert conf.ratio_factor(5, None) == 1.0
    assert conf.ratio_factor(0, 10) == 0.0
    with pytest.raises(ValueError, match="tolerance"):
        conf.ratio_factor(1, 1, 0)
    score, why = conf.combine([(0.9, "a"), (0.3, "b"), (1.0, "c")], low=0.5)
    assert score == pytest.approx(0.27) and why == "b"
    assert conf.combine([(0.9, "a")], low=0.5) == (0.9, "")


def test_combine_formats_a_callable_reason_only_when_it_is_reported():
    formatted = []

    def reason(text):
        def fmt():
            formatted.append(text)
            return text
        return fmt

    assert conf.combine([(0.9, reason("a")), (0.95, reason("b"))], low=0.5) == (pytest.approx(0.855), "")
    assert formatted == []
    score, why = conf.combine([(0.9, reason("a")), (0.2, reason("b")), (0.8, "c")], low=0.5)
    assert why == "b" and formatted == ["b"]


def test_running_median():
    m = conf.RunningMedian(3)
    assert m.value is None
    for v in (5, 1, 3, 100):
        m.add(v)
    assert m.value == 3.0 and len(m) == 3
    m.reset()
    assert m.value is None


def test_running_median_relative_spread():
    m = conf.RunningMedian(11)
    assert m.relative_spread() is None
    for v in (100, 101, 99, 100, 102, 98):
        m.add(v)
    # deviations from 100: 0, 0, 1, 1, 2, 2 -> median 1
    assert m.relative_spread() == pytest.approx(1.4826 * 1 / 100)


# ---------------------------------------------------------------------------------- fish-like blobs


def _blobs_frame():
    """A difference image: a round logo (r 12, diff 150), a fish-shaped ellipse (50 x 8, diff 120) and a
    fainter copy of the fish (its wall reflection, diff 50)."""
    diff = np.zeros((200, 300), np.uint8)
    cv2.circle(diff, (40, 40), 12, 150, -1)
    cv2.ellipse(diff, (150, 100), (25, 4), 0, 0, 360, 120, -1)
    cv2.ellipse(diff, (150, 170), (25, 4), 0, 0, 360, 50, -1)
    return diff


def test_elongation_of_a_disc_and_an_ellipse():
    disc = np.zeros((60, 60), np.uint8)
    cv2.circle(disc, (30, 30), 20, 255, -1)
    ell = np.zeros((60, 120), np.uint8)
    cv2.ellipse(ell, (60, 30), (48, 8), 0, 0, 360, 255, -1)
    e_disc = seg.elongation(cv2.moments(seg.find_contours(disc)[0]))
    e_ell = seg.elongation(cv2.moments(seg.find_contours(ell)[0]))
    assert e_disc == pytest.approx(1.0, abs=0.02)
    assert e_ell == pytest.approx(6.0, rel=0.05)  # sqrt of the ratio of the moments: the axes' ratio 48 / 8


def test_the_whole_frame_search_takes_the_most_fish_like_blob():
    diff = _blobs_frame()
    contours = seg.find_contours(cv2.threshold(diff, 20, 255, cv2.THRESH_BINARY)[1])
    largest = seg.select_blob(contours, 50, 10000, diff.shape)
    assert largest.centroid[1] < 60  # by area alone the logo (452 px^2) beats the fish (~330 px^2)
    blob = seg.select_blob(contours, 50, 10000, diff.shape, diff=diff)
    np.testing.assert_allclose(blob.centroid, (150, 100), atol=0.5)  # not the logo, not the faint reflection
    # the fish's last place (and length) weigh in: next to the reflection, with the fish far away, it wins
    near = seg.select_blob(contours, 50, 10000, diff.shape, near=(150, 172), diff=diff, length=50.0)
    np.testing.assert_allclose(near.centroid, (150, 170), atol=0.5)


def test_fish_likeness_terms():
    base = seg.fish_likeness(300.0, 6.0, 100.0, 100.0, False)
    assert base == pytest.approx(math.log(300.0))
    assert seg.fish_likeness(300.0, 1.0, 100.0, 100.0, False) == pytest.approx(base - 2 * math.log(4.0))
    assert seg.fish_likeness(300.0, 6.0, 50.0, 100.0, False) == pytest.approx(base - 2 * math.log(2.0))
    assert seg.fish_likeness(300.0, 6.0, 100.0, 100.0, True) == pytest.approx(base - 1.0)
    assert seg.fish_likeness(300.0, 6.0, 100.0, 100.0, False, distance=50.0, length=50.0) == pytest.approx(base - 2.0)
    assert seg.fish_likeness(300.0, 6.0, 100.0, 100.0, False, prefer_area=300.0 * math.exp(0.5)) == pytest.approx(base - 1.0)
