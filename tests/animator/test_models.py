"""animator.models: the standing model with its transitions and the complex-mode (travelling) model."""

import math

import numpy as np
import pytest

from animator import models


def test_poly_curve_and_design_agree():
    c = np.array([0.5, -1.0, 2.0])
    x = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(models.poly_curve(c, x), [0.5, 0.5, 1.5])
    np.testing.assert_allclose(models.poly_design(x, 2) @ c, models.poly_curve(c, x))
    assert models.poly_curve(c).shape == models.BODY_X.shape


def test_outgoing_weight_ramps_through_the_averaged_polynomial():
    w = 0.2
    phi = np.array([0.0, 0.1, w, 0.5 * math.pi - w, 0.5 * math.pi, 0.5 * math.pi + w, math.pi - w, math.pi - 1e-9])
    np.testing.assert_allclose(models.outgoing_weight(phi, w), [0.5, 0.75, 1.0, 1.0, 0.5, 0.0, 0.0, 0.5], atol=1e-8)
    np.testing.assert_array_equal(models.outgoing_weight(np.array([0.1, 1.6]), 0.0), [1.0, 0.0])


def test_standing_table_is_exact_for_a_standing_wave():
    coeffs = np.array([0.0, 0.01, 0.0, 0.08])
    sp = {"outgoing": coeffs, "returning": coeffs, "averaged": coeffs}
    tab = models.standing_table(sp, 16, 0.08, mode="averaged")
    phi = 2 * math.pi * np.arange(16) / 16
    np.testing.assert_allclose(tab, np.sin(phi)[:, None] * models.poly_curve(coeffs), atol=1e-12)
    with pytest.raises(ValueError, match="mode"):
        models.standing_table(sp, 16, 0.08, mode="other")
    with pytest.raises(ValueError, match="means and counts"):
        models.standing_table(sp, 16, 0.08, mode="mean")


def test_complex_mode_fit_is_exact_without_noise():
    a, b = np.array([0.01, 0.02, -0.03]), np.array([0.0, -0.01, 0.09])
    phase = np.linspace(0, 6 * math.pi, 200)
    lat = np.cos(phase)[:, None] * models.poly_curve(a) + np.sin(phase)[:, None] * models.poly_curve(b)
    p = models.fit_travelling(lat, phase, 2)
    np.testing.assert_allclose(p["a"], a, atol=1e-10)
    np.testing.assert_allclose(p["b"], b, atol=1e-10)
    assert models.r_squared(lat, models.predict(models.travelling_table(p, 64), phase)) > 1 - 1e-6


def test_phase_means_and_fill():
    phase = 2 * math.pi * np.array([0.0, 0.0, 0.5])
    lat = np.stack([np.full(21, 1.0), np.full(21, 3.0), np.full(21, -1.0)])
    means, counts = models.phase_means(lat, phase, 4, width=0.2)
    np.testing.assert_allclose(means[0], 2.0)
    np.testing.assert_allclose(means[2], -1.0)
    assert np.isnan(means[1]).all() and counts[1] == 0
    filled = models.fill_periodic(means)
    np.testing.assert_allclose(filled[1], 0.5)
    np.testing.assert_allclose(filled[3], 0.5)
