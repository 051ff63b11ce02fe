"""Exact pixel coverage of polygons (sim.raster)."""

import cv2
import numpy as np
import pytest

from sim.raster import coverage, polygon_area


def reference_coverage(polys, weights, window):
    """The numpy implementation the compiled one replaced (argsort of the crossings, bincount,
    cv2.integral): the compiled coverage must give the same floats, bit for bit."""
    x0, y0, x1, y1 = (int(v) for v in window)
    w, h = x1 - x0, y1 - y0
    if w <= 0 or h <= 0:
        raise ValueError(f"window must be non-empty, got {window}")
    if len(polys) != len(weights):
        raise ValueError(f"weights must have one value per polygon ({len(polys)}), got {len(weights)}")
    if not polys:
        return np.zeros((h, w))
    sizes = np.fromiter((len(p) for p in polys), np.int64, len(polys))
    if sizes.min() < 3:
        raise ValueError("every polygon needs at least 3 vertices")
    # shift so that pixel (i, j) is the unit cell [j, j+1] x [i, i+1]
    p0 = np.concatenate(polys).astype(float) - (x0 - 0.5, y0 - 0.5)
    n_e = p0.shape[0]
    starts = np.cumsum(sizes) - sizes
    nxt = np.arange(1, n_e + 1)
    nxt[starts + sizes - 1] = starts
    p1 = p0[nxt]
    area2 = np.add.reduceat(p0[:, 0] * p1[:, 1] - p1[:, 0] * p0[:, 1], starts)
    wt = np.repeat(np.where(area2 > 0, -1.0, 1.0) * np.asarray(weights, float), sizes)
    d = p1 - p0
    # parameters t along each edge where it crosses x = integer or y = integer
    lo = np.floor(np.minimum(p0, p1)) + 1.0
    cnt = np.maximum(np.ceil(np.maximum(p0, p1)) - lo, 0.0).astype(np.int64).ravel()
    rep = np.repeat(np.arange(2 * n_e), cnt)
    first = np.cumsum(cnt) - cnt
    k = lo.ravel()[rep] + (np.arange(rep.size) - first[rep])
    t_cross = (k - p0.ravel()[rep]) / d.ravel()[rep]
    edges = np.arange(n_e)
    t = np.concatenate([np.zeros(n_e), np.ones(n_e), t_cross])
    e = np.concatenate([edges, edges, rep >> 1])
    order = np.argsort(e * 2.0 + t)
    t, e = t[order], e[order]
    same = e[1:] == e[:-1]
    ee = e[1:][same]
    tm = 0.5 * (t[1:] + t[:-1])[same]
    dt = (t[1:] - t[:-1])[same]
    # each piece lies in one cell: its signed height times the cell's share right of its middle
    px, py, dx, dy_e = p0[:, 0][ee], p0[:, 1][ee], d[:, 0][ee], d[:, 1][ee]
    mx = px + tm * dx
    my = py + tm * dy_e
    j = np.floor(mx).astype(np.int64)
    i = np.floor(my).astype(np.int64)
    dy = dt * dy_e * wt[ee]
    frac = mx - j
    # pieces left of the window cover all of its row to their right: they count in column 0
    left = j < 0
    j[left] = 0
    frac[left] = 0.0
    stride = w + 2
    keep = (i >= 0) & (i < h) & (j < w)
    idx = (i * stride + j)[keep]
    dy, frac = dy[keep], frac[keep]
    acc = np.bincount(np.concatenate([idx, idx + 1]), np.concatenate([dy * (1.0 - frac), dy * frac]),
                      minlength=h * stride).astype(np.float64, copy=False)
    # running sums along each row (cv2.integral is the fastest cumulative sum at hand)
    run = cv2.integral(acc[: h * stride].reshape(h, stride), sdepth=cv2.CV_64F)
    return run[1:, 1 : w + 1] - run[:-1, 1 : w + 1]


def square(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def centroid(img):
    ys, xs = np.mgrid[: img.shape[0], : img.shape[1]]
    return np.array([(img * xs).sum(), (img * ys).sum()]) / img.sum()


def test_square_covers_the_exact_fraction_of_each_pixel():
    # pixel j spans x in [j - 0.5, j + 0.5]: the edge at 10.25 covers a quarter of pixel 10
    c = coverage([square(10.25, 10.0, 20.25, 20.0)], [1.0], (0, 0, 30, 30))
    np.testing.assert_allclose(c[15, 9:22], [0, 0.25] + [1.0] * 9 + [0.75, 0], atol=1e-12)
    np.testing.assert_allclose(c[9:12, 15], [0.0, 0.5, 1.0], atol=1e-12)  # y from 10.0: half of row 10
    assert c.sum() == pytest.approx(100.0, abs=1e-9)


def test_half_pixel_rows_at_the_edges():
    c = coverage([square(2.0, 2.0, 4.0, 4.0)], [1.0], (0, 0, 8, 8))
    # x from 2.0 to 4.0 covers half of pixel 2, all of pixel 3, half of pixel 4
    np.testing.assert_allclose(c[3, 1:6], [0, 0.5, 1.0, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(c[2, 3], 0.5, atol=1e-12)


@pytest.mark.parametrize("reverse", [False, True])
def test_orientation_does_not_matter(reverse):
    p = square(1.3, 1.1, 5.7, 4.2)
    c = coverage([p[::-1] if reverse else p], [2.0], (0, 0, 8, 8))
    assert c.sum() == pytest.approx(2.0 * polygon_area(p), rel=1e-12)
    assert c.min() >= -1e-12 and c.max() <= 2.0 + 1e-12


def test_window_offset_is_image_coordinates():
    p = square(30.0, 40.0, 31.0, 41.0)  # pixel centres 30..31 half each
    c = coverage([p], [1.0], (28, 38, 34, 44))
    np.testing.assert_allclose(c[2:4, 2:4], 0.25, atol=1e-12)  # pixels (40, 30), (40, 31), (41, 30), (41, 31)


def test_weights_add_where_polygons_overlap():
    c = coverage([square(0.5, 0.5, 4.5, 4.5), square(1.5, 1.5, 2.5, 2.5)], [1.0, 3.0], (0, 0, 6, 6))
    assert c[2, 2] == pytest.approx(4.0)
    assert c[1, 1] == pytest.approx(1.0)


def test_fractional_shifts_move_the_centroid_exactly():
    rng = np.random.default_rng(4)
    a = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    for _ in range(10):
        ang = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        e = np.stack([60 * np.cos(a), 8 * np.sin(a)], axis=-1) @ rot.T + rng.uniform(70, 80, 2)
        shift = rng.uniform(-1, 1, 2)
        c0 = centroid(coverage([e], [1.0], (0, 0, 150, 150)))
        c1 = centroid(coverage([e + shift], [1.0], (0, 0, 150, 150)))
        np.testing.assert_allclose(c1 - c0, shift, atol=2e-3)
        assert coverage([e], [1.0], (0, 0, 150, 150)).sum() == pytest.approx(polygon_area(e), rel=1e-9)


@pytest.mark.parametrize(
    "polys, weights, window, match",
    [
        ([square(0, 0, 1, 1)], [1.0], (0, 0, 0, 5), "window"),
        ([square(0, 0, 1, 1)], [1.0, 2.0], (0, 0, 5, 5), "weights"),
        ([np.zeros((2, 2))], [1.0], (0, 0, 5, 5), "3 vertices"),
    ],
)
def test_bad_input(polys, weights, window, match):
    with pytest.raises(ValueError, match=match):
        coverage(polys, weights, window)


@pytest.mark.parametrize("window", [(12, 0, 30, 30), (0, 14, 30, 30), (0, 0, 15, 30), (14, 14, 16, 16), (40, 40, 50, 50)])
def test_polygons_reaching_beyond_the_window_give_the_window_of_the_full_coverage(window):
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    blob = np.stack([15 + 9 * np.cos(a), 13 + 6 * np.sin(a)], axis=-1)
    full = coverage([blob], [1.0], (0, 0, 60, 60))
    x0, y0, x1, y1 = window
    np.testing.assert_allclose(coverage([blob], [1.0], window), full[y0:y1, x0:x1], atol=1e-12)


def _random_polygons(rng):
    polys = []
    for _ in range(int(rng.integers(1, 6))):
        m = int(rng.integers(3, 40))
        kind = int(rng.integers(0, 3))
        if kind == 0:  # self-intersecting scribbles
            p = rng.uniform(-5.0, 45.0, (m, 2))
        elif kind == 1:  # ellipses, either orientation
            a = np.sort(rng.uniform(0.0, 2 * np.pi, m))[:: 1 if rng.integers(0, 2) else -1]
            p = np.stack([20 + rng.uniform(2, 25) * np.cos(a), 20 + rng.uniform(2, 25) * np.sin(a)], axis=-1)
        else:  # vertices on pixel edges and centres: crossings at pixel corners
            p = np.round(rng.uniform(-3.0, 43.0, (m, 2)) * 2.0) / 2.0
        polys.append(p)
    return polys


HAND_BUILT = [
    ([square(10.25, 10.0, 20.25, 20.0)], [1.0], (0, 0, 30, 30)),
    ([square(2.0, 2.0, 4.0, 4.0)[::-1]], [3.5], (0, 0, 8, 8)),
    ([np.array([[0.5, 0.5], [3.5, 3.5], [0.5, 3.5]])], [1.0], (0, 0, 5, 5)),  # a diagonal through corners
    ([square(-4.0, 1.3, 3.7, 2.9), square(1.5, 1.5, 2.5, 2.5)], [1.0, 200.0], (0, 0, 6, 6)),
    ([np.array([[0.0, 0.0], [9.0, 7.0], [9.0, 0.0], [0.0, 7.0]])], [2.0], (1, 1, 8, 6)),  # a bow tie
]


@pytest.mark.parametrize("polys, weights, window", HAND_BUILT)
def test_compiled_coverage_is_the_numpy_one_bit_for_bit_on_hand_built_polygons(polys, weights, window):
    np.testing.assert_array_equal(coverage(polys, weights, window), reference_coverage(polys, weights, window))


def test_compiled_coverage_is_the_numpy_one_bit_for_bit_on_random_polygons():
    rng = np.random.default_rng(18)
    for _ in range(300):
        polys = _random_polygons(rng)
        weights = list(rng.uniform(0.0, 255.0, len(polys)))
        window = (int(rng.integers(-2, 10)), int(rng.integers(-2, 10)), int(rng.integers(15, 50)), int(rng.integers(15, 50)))
        np.testing.assert_array_equal(coverage(polys, weights, window), reference_coverage(polys, weights, window))


def test_an_edge_crossing_many_pixels():
    # a sliver 1 px high and 3000 px long: thousands of crossings on one edge
    p = np.array([[-0.5, 0.0], [2999.5, 1.0], [2999.5, 2.0], [-0.5, 1.0]])
    c = coverage([p], [1.0], (0, 0, 3000, 3))
    np.testing.assert_array_equal(c, reference_coverage([p], [1.0], (0, 0, 3000, 3)))
    assert c.sum() == pytest.approx(3000.0, rel=1e-12)


def test_vertices_must_be_finite():
    with pytest.raises(ValueError, match="finite"):
        coverage([np.array([[0.0, 0.0], [np.nan, 1.0], [1.0, 1.0]])], [1.0], (0, 0, 3, 3))
