"""The compiled per-contour geometry (tracker.geometry) on hand-built shapes, and the small helpers of the steps.

Each compiled function is checked on a shape with an exact answer, and against the brute-force formula
(numpy, written out here) on seeded random contours: pixel grids, where ties decide, included.
"""

import math

import cv2
import numpy as np
import pytest

from rig import body
from tracker import area
from tracker import confidence as conf
from tracker import fins as fn
from tracker import geometry as geo
from tracker import midcurve as mc
from tracker import refine as rf
from tracker import segment as seg
from tracker import vertices as vx
from tracker.background import difference
from tracker.contour import prepare_contour, smooth_closed
from tracker.pipeline import heading_of


def random_contour(rng, grid=False):
    """A closed, wavy, elongated contour of 20-300 points (x, y), optionally on a 1/3-pixel grid."""
    p = int(rng.integers(20, 300))
    th = np.linspace(0, 2 * np.pi, p, endpoint=False)
    r = 1 + 0.3 * np.sin(3 * th + rng.random()) + 0.05 * rng.standard_normal(p)
    pts = np.stack([60 * r * np.cos(th) * rng.uniform(1, 3), 20 * r * np.sin(th)], axis=1) + 400.0
    if grid:
        pts = np.round(pts * 3) / 3
    return pts[::-1].copy() if rng.random() < 0.5 else pts


def capsule(cap_points=31, side_points=41):
    """A capsule with round caps of radius 5: right cap from (50, 0) over its apex (55, 5) (index 15) to (50, 10)."""
    t = np.linspace(-np.pi / 2, np.pi / 2, cap_points)
    cap_r = np.stack([50 + 5 * np.cos(t), 5 + 5 * np.sin(t)], axis=-1)
    bottom = np.stack([np.linspace(50, 10, side_points)[1:-1], np.full(side_points - 2, 10.0)], axis=-1)
    cap_l = np.stack([10 - 5 * np.cos(t), 5 - 5 * np.sin(t)], axis=-1)
    top = np.stack([np.linspace(10, 50, side_points)[1:-1], np.zeros(side_points - 2)], axis=-1)
    return np.concatenate([cap_r, bottom, cap_l, top])


def test_sharpness_of_a_square():
    sq = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]], float)
    s = geo.sharpness(sq, 1, vx.signed_area(sq))
    np.testing.assert_allclose(s[::2], 0.0, atol=1e-12)  # corners: right angles
    np.testing.assert_allclose(s[1::2], -1.0)  # straight sides
    # the other orientation makes every corner concave: -2 - cos
    np.testing.assert_allclose(geo.sharpness(sq, 1, -1.0)[::2], -2.0, atol=1e-12)


def test_sharpness_is_the_k_cosine_of_every_point():
    rng = np.random.default_rng(1)
    for _ in range(100):
        pts = random_contour(rng, grid=rng.random() < 0.5)
        p, o = pts.shape[0], vx.signed_area(pts)
        k = int(rng.integers(1, (p - 1) // 2))
        a = np.roll(pts, k, axis=0) - pts
        b = np.roll(pts, -k, axis=0) - pts
        cos = (a * b).sum(axis=1) / np.maximum(np.hypot(*a.T) * np.hypot(*b.T), 1e-12)
        turn = a[:, 1] * b[:, 0] - a[:, 0] * b[:, 1]
        expected = np.where(np.sign(turn) == np.sign(o), cos, -2.0 - cos)
        np.testing.assert_allclose(geo.sharpness(pts, k, o), expected, atol=1e-12)


def test_refine_vertex_moves_to_the_apex_of_a_round_cap():
    c = capsule()
    arc = rf._arc(c)
    for start in (10, 19):
        ok, idx, fwd, bwd = geo.refine_vertex(c, arc, start, 40, 1, 3)
        assert ok and abs(idx - 15) <= 1 and fwd == bwd > 0


def _brute_cap_extents(pts, c, span, tol):
    p = pts.shape[0]
    fwd = pts[(c + np.arange(span + 1)) % p]
    bwd = pts[(c - np.arange(span + 1)) % p]
    d2 = (fwd[:, 0, None] - bwd[None, :, 0]) ** 2 + (fwd[:, 1, None] - bwd[None, :, 1]) ** 2
    hit_r = np.nonzero(np.argmin(d2[1:, :], axis=1) > tol)[0]
    hit_l = np.nonzero(np.argmin(d2[:, 1:], axis=0) > tol)[0]
    return (int(hit_r[0]) + 1 if hit_r.size else -1), (int(hit_l[0]) + 1 if hit_l.size else -1)


def test_cap_extents_are_the_brute_force_nearest_points():
    rng = np.random.default_rng(2)
    for _ in range(200):
        pts = random_contour(rng, grid=rng.random() < 0.5)
        p = pts.shape[0]
        span = max(4, min(p // 6, 30))
        for c in (0, p - 1, int(rng.integers(0, p))):
            assert geo._cap_extents(pts, c, span, 1) == _brute_cap_extents(pts, c, span, 1)


def test_refine_vertex_says_why_when_the_sides_never_go_parallel():
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    circle = np.stack([20 * np.cos(t), 20 * np.sin(t)], axis=1)
    r = rf.refine_vertex(circle, 0, span=10)
    assert not r and "did not refine" in r.reason and r.index == 0


def test_refine_vertices_splits_a_capsule_at_its_apexes():
    c = capsule()
    sides = rf.refine_vertices(c, 12, 89, thin=1)  # the left apex (5, 5) is index 31 + 39 + 15 = 85
    assert sides
    assert {sides.first.index, sides.second.index} <= {14, 15, 16, 84, 85, 86}
    np.testing.assert_array_equal(sides.a[0], sides.b[0])
    np.testing.assert_array_equal(sides.a[-1], sides.b[-1])
    assert sides.a.shape[0] + sides.b.shape[0] == c.shape[0] + 2
    np.testing.assert_allclose(sides.positions[0], np.arange(sides.a.shape[0]) / (sides.a.shape[0] - 1))
    thinned = rf.refine_vertices(c, 12, 89)
    assert thinned.a.shape[0] < sides.a.shape[0] and thinned.first.index == sides.first.index


def test_nearest_pairs_is_the_brute_force_nearest_point():
    a = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    b = np.array([[0.0, 5.0], [21.0, 5.0]])
    in_b, in_a = geo.nearest_pairs(a, b)
    np.testing.assert_array_equal(in_b, [0, 0, 1])  # (10, 0) is nearer (0, 5) than (21, 5)
    np.testing.assert_array_equal(in_a, [0, 2])
    rng = np.random.default_rng(4)
    for _ in range(50):
        a, b = rng.random((int(rng.integers(2, 80)), 2)) * 50, rng.random((int(rng.integers(2, 80)), 2)) * 50
        if rng.random() < 0.5:
            a, b = np.round(a), np.round(b)  # ties: the lowest index wins, as numpy's argmin
        d = (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2
        in_b, in_a = geo.nearest_pairs(a, b)
        np.testing.assert_array_equal(in_b, d.argmin(axis=1))
        np.testing.assert_array_equal(in_a, d.argmin(axis=0))


def test_prepare_contour_thins_and_smooths():
    full = np.array([[x, 0] for x in range(20)] + [[19, y] for y in range(1, 10)] + [[x, 9] for x in range(18, -1, -1)]
                    + [[0, y] for y in range(8, 0, -1)], np.int32)
    c = prepare_contour(full, -171.0, max_points=28, smooth=1)
    assert c.step == 2 and c.points.shape == (28, 2)
    np.testing.assert_array_equal(c.points, full[::2])
    assert c.orientation == -171.0
    with pytest.raises(ValueError, match="contour"):
        prepare_contour(full[:5], 1.0)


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
        assert heading_of(a) == body.heading_from_bones(np.array([a]))


@pytest.mark.parametrize("window", [1, 2, 3, 4, 5, 6, 7])
def test_smooth_closed_keeps_the_shape_for_every_window(window):
    rng = np.random.default_rng(window)
    pts = rng.integers(0, 50, (23, 2)).astype(float)
    out = smooth_closed(pts, window)
    half = window // 2
    expected = np.array([pts[[(i - half + j) % 23 for j in range(window)]].mean(axis=0) for i in range(23)])
    assert out.shape == pts.shape
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "m, k1, k2, step, expected",
    [
        (12, 3, 2, 3, [0, 1, 2, 3, 6, 9, 10, 11]),
        (10, 2, 2, 2, [0, 1, 2, 4, 6, 8, 9]),
        (7, 2, 2, 2, [0, 1, 2, 3, 4, 5, 6]),  # too short a middle to thin: every point
    ],
)
def test_thin_index_keeps_both_ends_and_thins_the_middle(m, k1, k2, step, expected):
    idx, pos = rf._thin_index(m, k1, k2, step)
    assert idx.tolist() == expected
    np.testing.assert_allclose(pos, np.array(expected) / (m - 1))


@pytest.mark.parametrize("shape", [(240, 98), (98, 240), (64, 64), (5, 40), (40, 5), (1, 9)])
@pytest.mark.parametrize("size", range(3, 32, 2))  # every odd size [tracker] blur_px allows
def test_blur_by_the_transpose_gives_opencvs_gaussian_pixels(shape, size):
    rng = np.random.default_rng(size * 1000 + shape[0])
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    img[: shape[0] // 2] //= 8  # a step as well as noise
    assert np.array_equal(area.blur(img, size), cv2.GaussianBlur(img, (size, size), 0))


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


def test_the_compiled_functions_are_cached_on_disk():
    import os
    from pathlib import Path

    geo.sharpness(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]), 1, 1.0)  # compiled (or loaded) by now
    folder = Path(os.environ["NUMBA_CACHE_DIR"])  # set by tracker.geometry at import
    assert folder == geo.cache_dir() or folder.name.startswith("vfish-numba-")
    assert any(folder.rglob("geometry.sharpness-*.nbi")) and any(folder.rglob("geometry.sharpness-*.nbc"))


def test_grid_samples_are_the_grid_turned_onto_the_direction():
    ramp = np.add.outer(3.0 * np.arange(30), 2.0 * np.arange(40))  # 2 x + 3 y: bilinear sampling is exact
    us, vs = np.array([-1.0, 0.0, 2.5]), np.array([-0.5, 0.25])
    got = geo.grid_samples(ramp, 10.0, 20.0, 0.6, 0.8, us, vs)  # across is (-0.8, 0.6)
    x = 10.0 + 0.6 * us[:, None] - 0.8 * vs[None, :]
    y = 20.0 + 0.8 * us[:, None] + 0.6 * vs[None, :]
    np.testing.assert_allclose(got, 2.0 * x + 3.0 * y, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(geo.grid_samples(ramp, 39.0, 29.0, 1.0, 0.0, np.zeros(1), np.zeros(1)), [[2 * 39 + 3 * 29]])


def test_grid_samples_are_opencvs_bilinear_remap():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (60, 50)).astype(np.uint8)
    us, vs = np.arange(-6.0, 4.25, 0.5), np.arange(-7.0, 7.25, 0.5)
    for _ in range(20):
        a = rng.uniform(0.0, 2.0 * np.pi)
        px, py, dx, dy = rng.uniform(20.0, 30.0), rng.uniform(20.0, 40.0), math.cos(a), math.sin(a)
        maps_x = (px + us[:, None] * dx - vs[None, :] * dy).astype(np.float32)
        maps_y = (py + us[:, None] * dy + vs[None, :] * dx).astype(np.float32)
        expected = cv2.remap(img.astype(np.float32), maps_x, maps_y, cv2.INTER_LINEAR)
        np.testing.assert_allclose(geo.grid_samples(img, px, py, dx, dy, us, vs), expected, rtol=0, atol=2e-3)


def bar_grid(centre_v=0.0, contrast=10.0):
    """A grid (u from -3 to 3.5 by 0.5, v from -3 to 3 by 0.5) of a flat-ended bar: columns within 1 px of
    ``centre_v`` at ``contrast`` for u <= 0, nothing beyond."""
    us, vs = np.arange(-3.0, 3.75, 0.5), np.arange(-3.0, 3.25, 0.5)
    d = np.where((us[:, None] <= 0.0) & (np.abs(vs[None, :] - centre_v) <= 1.0), contrast, 0.0).astype(np.float32)
    return d, us, vs


@pytest.mark.parametrize("centre_v", [0.0, 1.0])
def test_tip_from_mass_of_a_bar(centre_v):
    # rows -2.5 .. 0 hold the mass W each: A = 0.5 (W / 2 + 5 W), so the tip is 1.5 A / W = 4.125 px beyond the cut
    d, us, vs = bar_grid(centre_v)
    ok, u, v, slope = geo.tip_from_mass(d, us, vs, 3, 2.5, 0.5)
    assert ok and u == pytest.approx(1.625) and v == pytest.approx(centre_v) and slope == pytest.approx(0.0, abs=1e-12)
    assert not geo.tip_from_mass(np.zeros_like(d), us, vs, 3, 2.5, 0.5)[0]  # no mass, no tip


def tip_from_mass_numpy(d, us, vs, n_ahead, cut_px, step):
    """tracker.geometry.tip_from_mass written out with numpy and np.polyfit."""
    d = d[:-n_ahead].astype(float) - d[-n_ahead:].astype(float).mean()
    ur = us[: d.shape[0]]
    mass = d.sum(axis=1) * step
    i0 = int(np.searchsorted(ur, -cut_px - 1e-9))
    area = step * (0.5 * mass[i0] + mass[i0 + 1 :].sum())
    if mass[i0] <= 0.0 or area <= 0.0 or not 0.0 < 1.5 * area / mass[i0] < 2.0 * cut_px + 3.0:
        return None
    u = ur[i0] + 1.5 * area / mass[i0]
    peak = max(d.max(), 1e-9)
    width = np.clip(mass / peak, 0.0, None)
    line = np.zeros(ur.shape[0])
    for _ in range(2):
        sub = np.where(np.abs(vs[None, :] - line[:, None]) <= 0.5 * width[:, None] + 1.5, d, 0.0)
        total = sub.sum(axis=1)
        good = total > 0.2 * peak
        if np.count_nonzero(good) < 4:
            return None
        centroid = (sub * vs[None, :]).sum(axis=1)[good] / total[good]
        slope, offset = np.polyfit(ur[good], centroid, 1, w=np.sqrt(total[good]))
        line = offset + slope * ur
    v = offset + slope * u
    return None if abs(v) > cut_px or abs(slope) > 0.5 else (u, v, slope)


def test_tip_from_mass_is_the_weighted_fit_of_numpy_on_random_grids():
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(200):
        d, us, vs = bar_grid(rng.uniform(-1.5, 1.5), rng.uniform(5.0, 100.0))
        d = (d * (1.0 + 0.3 * rng.standard_normal(d.shape)) + rng.normal(0.0, 3.0, d.shape)).astype(np.float32)
        cut = float(rng.uniform(1.5, 2.9))
        expected = tip_from_mass_numpy(d, us, vs, 3, cut, 0.5)
        ok, u, v, slope = geo.tip_from_mass(d, us, vs, 3, cut, 0.5)
        assert ok == (expected is not None)
        if ok:
            found += 1
            np.testing.assert_allclose((u, v, slope), expected, rtol=0, atol=1e-9)
    assert found > 100


def test_closed_arc_of_a_square_and_of_random_contours():
    np.testing.assert_array_equal(geo.closed_arc(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])), [0, 2, 4, 6, 8])
    rng = np.random.default_rng(9)
    for _ in range(20):
        pts = random_contour(rng, grid=rng.random() < 0.5)
        expected = np.concatenate(([0.0], np.cumsum(np.hypot(*(np.roll(pts, -1, axis=0) - pts).T))))
        np.testing.assert_allclose(geo.closed_arc(pts), expected, rtol=1e-12, atol=1e-9)
