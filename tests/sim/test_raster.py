"""Exact pixel coverage of polygons (sim.raster)."""

import numpy as np
import pytest

from sim.raster import coverage, polygon_area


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
