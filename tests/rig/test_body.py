"""Body geometry on hand-built curves with exact answers."""

import math

import numpy as np
import pytest

from rig import body


def test_wrap_angle():
    np.testing.assert_allclose(body.wrap_angle(np.array([0, math.pi, -math.pi, 3 * math.pi, 2 * math.pi + 0.1])),
                               [0, math.pi, math.pi, math.pi, 0.1], atol=1e-12)


def test_resample_straight_line_is_evenly_spaced():
    pts = np.array([[0, 0], [1, 0], [10, 0]], float)
    out = body.resample_by_arc_length(pts, 11)
    np.testing.assert_allclose(out[:, 0], np.arange(11))
    np.testing.assert_allclose(out[:, 1], 0)


def test_resample_l_shape_keeps_corner_and_ends():
    pts = np.array([[0, 0], [4, 0], [4, 4]], float)
    out = body.resample_by_arc_length(pts, 3)
    np.testing.assert_allclose(out, [[0, 0], [4, 0], [4, 4]])


@pytest.mark.parametrize("pts,match", [(np.zeros((1, 2)), "at least 2"), (np.zeros((3, 3)), r"shape \(M, 2\)"),
                                       (np.array([[0, 0], [np.nan, 1]]), "non-finite")])
def test_bad_curves(pts, match):
    with pytest.raises(ValueError, match=match):
        body.resample_by_arc_length(pts)


def test_zero_length_curve():
    with pytest.raises(ValueError, match="zero arc length"):
        body.resample_by_arc_length(np.zeros((3, 2)))


def test_bone_fractions():
    np.testing.assert_allclose(body.bone_fractions(4), [0.25] * 4)
    np.testing.assert_allclose(body.bone_fractions(2, [1, 3]), [0.25, 0.75])
    with pytest.raises(ValueError, match="2 values"):
        body.bone_fractions(2, [1, 2, 3])
    with pytest.raises(ValueError, match="positive"):
        body.bone_fractions(2, [1, 0])


def test_joints_and_bone_angles_of_an_l_shaped_fish():
    # snout at (0,0), body goes +x for 4 px then +y (down the image) for 4 px
    mid = np.array([[0, 0], [4, 0], [4, 4]], float)
    np.testing.assert_allclose(body.joints(mid, [0.5, 0.5]), [[0, 0], [4, 0], [4, 4]])
    np.testing.assert_allclose(body.bone_angles_from_midline(mid, [0.5, 0.5]), [0, math.pi / 2])
    # unequal bones: the first joint is a quarter of the way along
    np.testing.assert_allclose(body.joints(mid, [1, 3]), [[0, 0], [2, 0], [4, 4]])


def test_heading_faces_away_from_the_first_bone():
    assert body.heading_from_bones([0.0, 0.1]) == pytest.approx(math.pi)
    assert body.heading_from_bones([math.pi / 2]) == pytest.approx(-math.pi / 2)


def test_bends_and_bones_are_inverse():
    bones = np.array([0.3, 0.5, 0.4, -3.0])
    bends = body.bends_from_bones(bones)
    np.testing.assert_allclose(bends, body.wrap_angle(np.diff(bones)))
    np.testing.assert_allclose(body.bones_from_bends(body.heading_from_bones(bones), bends), body.wrap_angle(bones), atol=1e-12)


@pytest.mark.parametrize("fractions", [None, [1, 1, 2, 2, 1, 1, 1, 3]])
def test_midline_from_bone_angles_inverts_bone_fit(fractions):
    rng = np.random.default_rng(3)
    angles = 0.4 + np.cumsum(rng.normal(0, 0.1, 8))  # fish-like bends, up to ~0.3 rad between bones
    f = body.bone_fractions(8, fractions)
    mid = body.midline_from_bone_angles([10, 20], angles, 100.0, f)
    assert mid.shape == (21, 2)
    np.testing.assert_allclose(mid[0], [10, 20])
    np.testing.assert_allclose(mid[-1], body.chain_from_bone_angles([10, 20], angles, 100.0, f)[-1], atol=1e-9)
    np.testing.assert_allclose(body.cumulative_arc_length(mid)[-1], 100.0, rtol=2e-3)
    np.testing.assert_allclose(body.bone_angles_from_midline(mid, f), body.wrap_angle(angles), atol=np.radians(3.0))


def test_straight_chain_round_trip_is_exact():
    f = body.bone_fractions(5)
    mid = body.midline_from_bone_angles([0, 0], np.full(5, 0.7), 50.0, f)
    np.testing.assert_allclose(body.bone_angles_from_midline(mid, f), np.full(5, 0.7), atol=1e-12)
    np.testing.assert_allclose(body.cumulative_arc_length(mid)[-1], 50.0)


def test_body_curve_is_one_body_length():
    curve = body.body_curve(lambda s: 0.1 * np.sin(2 * np.pi * s))
    np.testing.assert_allclose(body.cumulative_arc_length(curve)[-1], 1.0, rtol=1e-3)
    straight = body.body_curve(lambda s: np.zeros_like(s))
    np.testing.assert_allclose(straight[:, 0], np.linspace(0, 1, 21), atol=1e-9)


def test_standing_wave_is_in_phase_and_periodic():
    w = body.StandingWave(coeffs=(0, 0, 0.2), freq_hz=2.0)
    x = np.linspace(0, 1, 5)
    np.testing.assert_allclose(w.lateral(x, 0.125), 0.2 * x**2)  # sin(pi/2) = 1
    np.testing.assert_allclose(w.lateral(x, 0.5), 0, atol=1e-12)
    np.testing.assert_allclose(w.lateral(x, 0.1), w.lateral(x, 0.6))


def test_travelling_wave_moves_toward_the_tail():
    w = body.TravellingWave(amp_coeffs=(0.1,), wavelength=1.0, freq_hz=1.0, r=1.0)
    x = np.linspace(0, 1, 201)
    # a crest at x0 at t moves to x0 + wavelength * dt * f after dt
    y0, y1 = w.lateral(x, 0.0), w.lateral(x, 0.1)
    crest0 = x[np.argmax(y0[:100])]
    crest1 = x[np.argmax(y1[:150])]
    assert crest1 - crest0 == pytest.approx(0.1, abs=0.01)


def test_travelling_index_standing_vs_travelling():
    t = np.arange(0, 4, 1 / 100)
    x = np.linspace(0, 1, 21)
    k = 2 * np.pi
    standing = np.array([np.sin(k * x) * np.cos(2 * np.pi * tt) for tt in t])
    travelling = np.array([np.sin(k * x - 2 * np.pi * tt) for tt in t])
    assert body.travelling_index(standing) < 0.02
    assert body.travelling_index(travelling) > 0.9
    mixed = np.array([np.sin(k * x) * np.cos(2 * np.pi * tt) - 0.5 * np.cos(k * x) * np.sin(2 * np.pi * tt) for tt in t])
    assert body.travelling_index(mixed) == pytest.approx(0.5, abs=0.03)
