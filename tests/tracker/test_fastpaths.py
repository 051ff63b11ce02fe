"""The tracker's unchecked hot-path functions give what the public, checked step functions give.

Each fast path (tracker.pipeline calls it every frame) is compared with its reference on seeded random
inputs and on a small hand-built case with an exact answer.
"""

import math

import cv2
import numpy as np
import pytest

from rig import body
from tracker import bones as bonesm
from tracker import confidence as conf
from tracker import midcurve as mc
from tracker import segment as seg
from tracker import vertices as vx
from tracker.background import difference
from tracker.pipeline import _heading, _thin_middle_index, blur, smooth_closed


def random_contour(rng, grid=False):
    """A closed, wavy, elongated contour of 20-300 points (x, y), optionally on a 1/3-pixel grid."""
    p = int(rng.integers(20, 300))
    th = np.linspace(0, 2 * np.pi, p, endpoint=False)
    r = 1 + 0.3 * np.sin(3 * th + rng.random()) + 0.05 * rng.standard_normal(p)
    pts = np.stack([60 * r * np.cos(th) * rng.uniform(1, 3), 20 * r * np.sin(th)], axis=1) + 400.0
    if grid:
        pts = np.round(pts * 3) / 3
    return pts[::-1].copy() if rng.random() < 0.5 else pts


def random_sides(rng, grid=False):
    """Two noisy roughly parallel sides from a shared first point to a shared last point."""
    n, m = int(rng.integers(3, 150)), int(rng.integers(3, 150))
    x, xb = np.linspace(0, 100, n), np.linspace(0, 100, m)
    a = np.stack([x, 3 * np.sin(x / 20) + rng.normal(0, 0.5, n)], axis=1)
    b = np.stack([xb, 10 + 3 * np.sin(xb / 20) + rng.normal(0, 0.5, m)], axis=1)
    if grid:
        a, b = np.round(a), np.round(b)
    b[0], b[-1] = a[0], a[-1]
    return a, b


def test_sharpness_and_vertex_pair_match_the_public_estimate():
    rng = np.random.default_rng(1)
    for _ in range(200):
        pts = random_contour(rng, grid=rng.random() < 0.5)
        o = vx.signed_area(pts)
        k = max(2, pts.shape[0] // 10)
        np.testing.assert_allclose(vx._sharpness_all(pts, k, o), vx.tip_sharpness(pts, k, orientation=o), atol=1e-12)
        est = vx.estimate_curvature(pts, orientation=o)
        centred = vx.centre_between_corners(pts, (est.i, est.j), orientation=o)
        pair = vx._vertex_pair(pts, o, True)
        assert (pair.i, pair.j) == tuple(centred)
        plain = vx._vertex_pair(pts, o, False)
        assert (plain.i, plain.j) == (est.i, est.j)


def test_vertex_pair_of_an_ellipse_is_its_two_ends():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    ell = np.stack([50 * np.cos(t), 10 * np.sin(t)], axis=1)
    pair = vx._vertex_pair(ell, vx.signed_area(ell))
    assert sorted((pair.i, pair.j)) == [0, 100]


def test_refine_on_the_extended_contour_matches_refine_vertex():
    rng = np.random.default_rng(2)
    for _ in range(200):
        pts = random_contour(rng, grid=rng.random() < 0.5)
        p = pts.shape[0]
        span = max(4, min(p // 6, 30))
        ring = vx._Contour(pts, span)
        for idx in (0, p - 1, int(rng.integers(0, p))):
            ref = vx.refine_vertex(pts, idx, span)
            got = vx._refine(ring, idx, span)
            assert (got.ok, got.index, got.forward, got.backward) == (ref.ok, ref.index, ref.forward, ref.backward)


@pytest.mark.parametrize("h, t", [(2, 6), (6, 2), (0, 11), (11, 0)])
def test_split_by_slicing_matches_split_sides(h, t):
    c = np.arange(24, dtype=float).reshape(12, 2)
    for got, ref in zip(vx._split_sides(c, h, t), vx.split_sides(c, h, t)):
        np.testing.assert_array_equal(got, ref)


def test_extreme_point_fast_path_wraps_round_the_contour():
    rng = np.random.default_rng(3)
    c = rng.integers(0, 100, (300, 2)).astype(np.int32)
    for _ in range(200):
        i, a, w = int(rng.integers(0, 300)), rng.uniform(0, 2 * np.pi), int(rng.integers(0, 200))
        np.testing.assert_allclose(vx._extreme_point(c, i, math.cos(a), math.sin(a), w), vx.extreme_point(c, i, (math.cos(a), math.sin(a)), w))


def test_nearest_pairs_is_the_brute_force_nearest_point():
    a = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    b = np.array([[0.0, 5.0], [21.0, 5.0]])
    in_b, in_a = mc.nearest_pairs(a, b)
    np.testing.assert_array_equal(in_b, [0, 0, 1])  # (10, 0) is nearer (0, 5) than (21, 5)
    np.testing.assert_array_equal(in_a, [0, 2])
    rng = np.random.default_rng(4)
    for _ in range(50):
        a, b = rng.random((int(rng.integers(2, 80)), 2)) * 50, rng.random((int(rng.integers(2, 80)), 2)) * 50
        d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
        in_b, in_a = mc.nearest_pairs(a, b)
        np.testing.assert_array_equal(in_b, d.argmin(axis=1))
        np.testing.assert_array_equal(in_a, d.argmin(axis=0))


def test_middle_curve_on_complex_points_matches_the_float_formulas():
    """Reference: the pair selection written out per coordinate (normalised vectors, as the paper's step)."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        a, b = random_sides(rng, grid=rng.random() < 0.3)
        if rng.random() < 0.3:
            b = np.ascontiguousarray(b[::-1])[::-1]  # a reversed view, as split_sides gives
        fins = mc.fin_filter(a, b)
        caps = tuple(int(v) for v in rng.integers(0, 5, 4))
        curve = mc.middle_curve(a, b, fins, caps, 5)
        na, nb = a.shape[0], b.shape[0]
        ia = np.concatenate([fins.keep_a, fins.nearest_in_a[fins.keep_b]])
        ib = np.concatenate([fins.nearest_in_b[fins.keep_a], fins.keep_b])
        ok = (ia >= caps[0]) & (ib >= caps[1]) & (ia <= na - 1 - caps[2]) & (ib <= nb - 1 - caps[3])
        ia, ib = ia[ok], ib[ok]
        v = a[ia] - b[ib]
        v = v / np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-12)[:, None]
        ok = (np.abs((v * mc._tangents(a)[ia]).sum(axis=1)) <= 0.5) & (np.abs((v * mc._tangents(b)[ib]).sum(axis=1)) <= 0.5)
        ia, ib = ia[ok], ib[ok]
        assert bool(curve) == (ia.size >= 2)
        if not curve:
            continue
        u = 0.5 * (ia / (na - 1) + ib / (nb - 1))
        order = np.argsort(u, kind="stable")
        ia, ib = ia[order], ib[order]
        np.testing.assert_array_equal(curve.u, u[order])
        np.testing.assert_allclose(curve.widths, np.hypot(*(a[ia] - b[ib]).T), atol=1e-12)
        ref = np.concatenate([a[:1], mc.moving_average(0.5 * (a[ia] + b[ib]), 5), a[-1:]])
        np.testing.assert_allclose(curve.points, ref, atol=1e-12)


def test_half_level_crossing_fast_path_gives_the_same_edge():
    rng = np.random.default_rng(6)
    img = (rng.random((40, 50)) * 50).astype(np.uint8)
    img[10:30, 10:40] += 120
    img = cv2.GaussianBlur(img, (5, 5), 0)
    found = 0
    for _ in range(2000):
        p, a, bg = rng.uniform(-2, 52, 2), rng.uniform(0, 2 * np.pi), float(rng.uniform(0, 10))
        d = np.array([math.cos(a), math.sin(a)])
        ref = mc.half_level_crossing(img, p, d, background=bg)
        got = mc._half_level_crossing(img, float(p[0]), float(p[1]), float(d[0]), float(d[1]), bg)
        assert (got is None) == (ref is None)
        if ref is not None:
            np.testing.assert_array_equal(got, ref)
            found += 1
    assert found > 100


def test_fit_chain_fast_path_matches_the_svd_fit():
    rng = np.random.default_rng(7)
    fr = body.bone_fractions(8)
    query = bonesm._chain_query(fr, 9, body.K_MIDLINE)
    for _ in range(300):
        m = int(rng.integers(5, 80))
        t = np.linspace(0, 1, m)
        a = rng.uniform(-np.pi, np.pi)
        mid = np.stack([200 * t, rng.uniform(0, 40) * np.sin(rng.uniform(1, 6) * t)], axis=1)
        mid = mid @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]]) + rng.normal(0, 0.3, (m, 2))
        resampled, angles = bonesm.fit_chain(mid, fr)
        got, got_angles, length = bonesm._fit_chain(mid, query)
        np.testing.assert_allclose(got, resampled, atol=1e-9)
        np.testing.assert_allclose(body.wrap_angle(got_angles - angles), 0.0, atol=1e-12)
        assert length == pytest.approx(np.hypot(*np.diff(resampled, axis=0).T).sum())


def test_fit_chain_fast_path_of_a_vertical_line():
    mid = np.stack([np.full(11, 5.0), np.linspace(0.0, 100.0, 11)], axis=1)
    _, angles, length = bonesm._fit_chain(mid, bonesm._chain_query([0.25] * 4, 9, 21))
    np.testing.assert_allclose(angles, math.pi / 2)
    assert length == pytest.approx(100.0)


def test_robust_level_from_the_histogram_equals_the_medians():
    assert seg.robust_level_u8(np.array([1, 2, 3, 4, 100], np.uint8)) == (3.0, seg.MAD_TO_SIGMA * 1.0)
    rng = np.random.default_rng(8)
    for _ in range(500):
        b = rng.integers(0, int(rng.integers(1, 256)), int(rng.integers(1, 2000))).astype(np.uint8)
        assert seg.robust_level_u8(b) == seg.robust_level(b)
    with pytest.raises(ValueError, match="samples"):
        seg.robust_level_u8(np.zeros((2, 2), np.uint8))


def test_relative_spread_equals_the_sorted_deviations():
    rng = np.random.default_rng(9)
    for _ in range(300):
        r = conf.RunningMedian(int(rng.integers(1, 120)))
        for v in rng.normal(100, 5, int(rng.integers(1, 200))).round(int(rng.integers(0, 3))):
            r.add(v)
        n, med = len(r), r.value
        expected = None if n < 5 or not med else 1.4826 * sorted(abs(v - med) for v in r._sorted)[n // 2] / abs(med)
        assert r.relative_spread() == expected


def test_smooth_closed_and_heading():
    p = np.array([[0, 0], [3, 0], [3, 3], [0, 3]], float)
    np.testing.assert_allclose(smooth_closed(p, 3), [[1, 1], [2, 1], [2, 2], [1, 2]])
    for a in (0.0, 1.0, -1.0, math.pi, -math.pi, 3.0):
        assert _heading(a) == body.heading_from_bones(np.array([a]))


@pytest.mark.parametrize("window", [1, 2, 3, 4, 5, 6, 7])
def test_smooth_closed_keeps_the_shape_for_every_window(window):
    rng = np.random.default_rng(window)
    pts = rng.integers(0, 50, (23, 2)).astype(float)
    out = smooth_closed(pts, window)
    half = window // 2
    expected = np.array([pts[[(i - half + j) % 23 for j in range(window)]].mean(axis=0) for i in range(23)])
    assert out.shape == pts.shape
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


def test_width_evidence_of_a_sorted_profile_equals_the_masked_one():
    from tracker import headtail as ht

    u = np.array([0.0, 0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9, 1.0])
    w = np.array([9.0, 10.0, 10.0, 10.0, 8.0, 5.0, 5.0, 5.0, 1.0])
    assert ht._width_evidence_sorted(u, w) == pytest.approx((10 - 5) / (10 + 5))
    assert ht._width_evidence_sorted(u[:3], w[:3]) == 0.0  # nothing behind the middle
    rng = np.random.default_rng(10)
    for _ in range(300):
        u = np.sort(np.round(rng.random(int(rng.integers(1, 200))), int(rng.integers(1, 4))))
        w = rng.random(u.size) * 20
        assert ht._width_evidence_sorted(u, w) == ht.width_evidence(u, w)


@pytest.mark.parametrize(
    "m, k1, k2, step, expected",
    [
        (12, 3, 2, 3, [0, 1, 2, 3, 6, 9, 10, 11]),
        (10, 2, 2, 2, [0, 1, 2, 4, 6, 8, 9]),
        (7, 2, 2, 2, [0, 1, 2, 3, 4, 5, 6]),  # too short a middle to thin: every point
    ],
)
def test_thin_middle_index_keeps_both_ends_and_thins_the_middle(m, k1, k2, step, expected):
    idx, pos = _thin_middle_index(m, k1, k2, step)
    assert idx.tolist() == expected
    np.testing.assert_allclose(pos, np.array(expected) / (m - 1))


@pytest.mark.parametrize("shape", [(240, 98), (98, 240), (64, 64), (5, 40), (40, 5), (1, 9)])
@pytest.mark.parametrize("size", range(3, 32, 2))  # every odd size [tracker] blur_px allows
def test_blur_by_the_transpose_gives_opencvs_gaussian_pixels(shape, size):
    rng = np.random.default_rng(size * 1000 + shape[0])
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    img[: shape[0] // 2] //= 8  # a step as well as noise
    assert np.array_equal(blur(img, size), cv2.GaussianBlur(img, (size, size), 0))


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_difference_of_a_region_of_interest_is_the_saturated_difference(polarity):
    rng = np.random.default_rng(4)
    model = rng.integers(0, 256, (300, 400), dtype=np.uint8)
    frame = rng.integers(0, 256, (300, 400), dtype=np.uint8)
    signed = model.astype(int) - frame.astype(int)
    if polarity == "bright":
        signed = -signed
    for box in ((0, 0, 400, 300), (17, 33, 115, 273), (399, 0, 400, 300), (0, 299, 400, 300)):
        x0, y0, x1, y1 = box
        got = difference(model, frame, box, polarity)
        assert got.dtype == np.uint8 and got.shape == (y1 - y0, x1 - x0)
        assert np.array_equal(got, np.clip(signed[y0:y1, x0:x1], 0, 255))
