"""The synthetic fish's shape and truth (sim.fish)."""

import numpy as np
import pytest

from rig import body
from sim.config import SimConfig
from sim.fish import (
    K_RENDER,
    PEDUNCLE,
    FishModel,
    blob_shape,
    body_half_width,
    caudal_half_width,
    place,
    rasterise,
    roi_of,
    solid_area,
)
from sim.raster import polygon_area
from sim.swim import SwimState, make_wave


def model(**kw):
    sim = SimConfig(**{"fish_length_px": 200.0, **kw})
    return FishModel(sim, body.bone_fractions(8), make_wave(sim))


def state(x=200.0, y=150.0, heading=0.3, activity=1.0, bend=0.0):
    return SwimState(t=0.0, x=x, y=y, heading=heading, speed=0.0, activity=activity, bend=bend, mode=0)


def test_width_profile_head_wider_than_tail_and_closed_at_the_snout():
    s = np.linspace(0, 0.8, 81)
    hw = body_half_width(s, 0.13)
    assert hw[0] == 0.0
    assert hw.max() == pytest.approx(0.065)
    assert s[np.argmax(hw)] == pytest.approx(0.2)
    assert body_half_width(0.3, 0.13) > body_half_width(0.7, 0.13)
    # the caudal fin starts exactly as wide as the peduncle and fans out
    assert caudal_half_width(0.8, 0.13) == pytest.approx(body_half_width(0.8, 0.13)) == pytest.approx(0.065 * PEDUNCLE)
    assert caudal_half_width(1.0, 0.13) > 2 * caudal_half_width(0.8, 0.13)


def test_midline_is_one_body_length_and_faces_the_heading():
    m = model(fish_length_px=120.0)
    mid = m.midline(state(activity=0.0), 0.0)
    assert mid.shape == (K_RENDER, 2)
    assert body.cumulative_arc_length(mid)[-1] == pytest.approx(120.0, rel=1e-3)
    d = mid[0] - mid[-1]
    assert np.arctan2(d[1], d[0]) == pytest.approx(0.3, abs=1e-9)
    # the reference point is 0.35 body lengths behind the snout
    np.testing.assert_allclose(mid[0], [200 + 0.35 * 120 * np.cos(0.3), 150 + 0.35 * 120 * np.sin(0.3)], atol=1e-9)


def test_turn_bend_curves_the_body_toward_the_turn():
    m = model(fish_length_px=100.0)
    mid = m.midline(state(heading=0.0, activity=0.0, bend=0.4), 0.0)
    # heading 0 faces +x; a positive turn rate (bend > 0) turns toward +y: both ends bend to +y
    assert mid[0, 1] > mid[K_RENDER // 3, 1] and mid[-1, 1] > mid[K_RENDER // 3, 1]


def test_truth_is_consistent_with_rig_body():
    m = model(fish_length_px=150.0)
    mid = m.midline(state(), 0.1)
    pose = m.truth(mid, m.shapes(mid, 0.1))
    assert pose.found and pose.confidence == 1.0
    assert pose.midline.shape == (body.K_MIDLINE, 2)
    np.testing.assert_allclose(pose.bones, body.bone_angles_from_midline(pose.midline, body.bone_fractions(8)))
    assert pose.heading == pytest.approx(body.heading_from_bones(pose.bones))
    np.testing.assert_array_equal(pose.head, pose.midline[0])
    np.testing.assert_array_equal(pose.tail, pose.midline[-1])
    np.testing.assert_allclose(mid[[0, -1]], pose.midline[[0, -1]])
    steps = np.hypot(*np.diff(pose.midline, axis=0).T)
    np.testing.assert_allclose(steps, steps.mean(), rtol=2e-3)  # even by arc length: chords nearly so
    assert pose.length == pytest.approx(150.0, rel=2e-3)


def test_area_counts_body_and_caudal_fin_only_when_opaque_enough():
    m = model(fish_length_px=150.0, caudal_opacity=0.55, fin_opacity=0.3)
    mid = m.midline(state(), 0.0)
    sh = m.shapes(mid, 0.0)
    expected = polygon_area(sh.outline) + polygon_area(sh.caudal)  # they abut, never overlap
    assert solid_area(sh.solid) == pytest.approx(expected, rel=1e-6)
    faint = model(fish_length_px=150.0, caudal_opacity=0.3)
    sh2 = faint.shapes(mid, 0.0)
    assert solid_area(sh2.solid) == pytest.approx(polygon_area(sh2.outline), rel=1e-6)
    opaque_fins = model(fish_length_px=150.0, fin_opacity=0.8)
    assert solid_area(opaque_fins.shapes(mid, 0.0).solid) > solid_area(sh.solid)


def test_shapes_lie_in_their_bbox_and_density_peaks_at_black_at_most():
    m = model(fish_length_px=150.0, fish_contrast=1.0)
    mid = m.midline(state(), 0.0)
    sh = m.shapes(mid, 0.0)
    allp = np.concatenate([p for ps, _ in sh.layers for p in ps])
    assert allp[:, 0].min() >= sh.bbox[0] and allp[:, 0].max() <= sh.bbox[2]
    assert allp[:, 1].min() >= sh.bbox[1] and allp[:, 1].max() <= sh.bbox[3]
    d = rasterise(sh.layers, roi_of(sh.bbox, 3, 1000, 1000))
    assert d.dtype == np.uint8 and d.max() == 255


def test_shapes_need_the_render_midline():
    with pytest.raises(ValueError, match="midline"):
        model().shapes(np.zeros((21, 2)), 0.0)


def test_roi_is_clipped_to_the_frame():
    assert roi_of((10.2, 5.7, 20.1, 8.0), 2, 100, 100) == (8, 3, 24, 11)
    assert roi_of((-50.0, -50.0, -20.0, -20.0), 2, 100, 100) is None
    assert roi_of((90.0, 90.0, 120.0, 130.0), 2, 100, 100) == (88, 88, 100, 100)


def test_blob_is_placed_scaled_and_rotated():
    shape = blob_shape(np.zeros(3), n=4)  # an ellipse's 4 extreme points
    p = place(shape, 10.0, 20.0, 30.0, np.pi / 2)
    np.testing.assert_allclose(p, [[10, 35], [1, 20], [10, 5], [19, 20]], atol=1e-9)


@pytest.mark.parametrize("wave", ["standing", "travelling"])
@pytest.mark.parametrize("activity, bend, t", [(1.0, 0.0, 0.0), (0.7, 0.3, 0.137), (0.0, -0.5, 2.0), (1.0, 0.45, 11.3)])
def test_fast_body_curve_equals_rig_body_curve(wave, activity, bend, t):
    from sim.fish import BODY_SAMPLES

    m = model(wave=wave, travelling_r=0.6, wavelength=0.8)
    st = state(activity=activity, bend=bend)
    expected = body.body_curve(m.lateral(st, t), k=K_RENDER, samples=BODY_SAMPLES)
    np.testing.assert_allclose(m.body_frame_midline(st, t), expected, atol=1e-12)


# ---------------------------------------------------------------------- the compiled steps, bit for bit


def reference_body_frame_midline(m, st, t_s):
    """FishModel.body_frame_midline as numpy computed it before it was compiled."""
    wt = 2.0 * np.pi * m.wave.freq_hz * float(t_s)
    amp = float(st.activity)
    y = (amp * np.cos(wt)) * m._mode_cos + (amp * np.sin(wt)) * m._mode_sin - float(st.bend) * m._bend_shape
    h = m._ds
    dy = np.empty_like(y)
    dy[1:-1] = (y[2:] - y[:-2]) * (0.5 / h)
    dy[0] = (y[1] - y[0]) / h
    dy[-1] = (y[-1] - y[-2]) / h
    dx = np.sqrt(np.clip(1.0 - dy * dy, 0.05, 1.0))
    x = np.zeros_like(y)
    np.cumsum((dx[1:] + dx[:-1]) * (0.5 * h), out=x[1:])
    arc = np.zeros_like(y)
    np.cumsum(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1]), out=arc[1:])
    target = m._u_out * arc[-1]
    return np.stack([np.interp(target, arc, x), np.interp(target, arc, y)], axis=-1)


def reference_polygons(m, mid, t_s):
    """FishModel.shapes' polygons (the shading's rings, caudal fin, fins, eyes) as numpy computed them."""
    import math

    from sim.fish import _CIRCLE12, _CIRCLE14, PECTORAL_HZ, PECTORAL_SWEEP

    tang = np.empty_like(mid)
    tang[1:-1] = mid[2:] - mid[:-2]
    tang[0] = mid[1] - mid[0]
    tang[-1] = mid[-1] - mid[-2]
    i, w = m._wi, m._ww
    p = mid[i] * (1.0 - w) + mid[i + 1] * w
    t = tang[i] * (1.0 - w) + tang[i + 1] * w
    t /= np.hypot(t[:, 0], t[:, 1])[:, None]
    n = t[:, ::-1] * (-1.0, 1.0)
    nb, nc = m._nb, m._nc
    off = n[:nb][None] * (m._hb[None, :, None] * m._scales[:, None, None])
    left, right = p[:nb][None] + off, p[:nb][None] - off
    rings = list(np.concatenate([left, right[:, ::-1][:, :-1]], axis=1))
    pc, ntc = p[nb : nb + nc], n[nb : nb + nc]
    caudal = np.concatenate([pc + ntc * m._hc[:, None], (pc - ntc * m._hc[:, None])[::-1]])
    pf, nf, tf = p[nb + nc], n[nb + nc], t[nb + nc]
    fa, fb = m._fin
    fins = []
    for side, ph in ((1.0, 0.0), (-1.0, 0.6)):
        sweep = 0.95 + PECTORAL_SWEEP * math.sin(2 * math.pi * PECTORAL_HZ * t_s + ph)
        d = math.cos(sweep) * tf + (math.sin(sweep) * side) * nf
        q = np.array([-d[1], d[0]])
        c = pf + side * m._hw_fin_base * nf + fa * d
        fins.append(c + np.outer(_CIRCLE12[:, 0] * fa, d) + np.outer(_CIRCLE12[:, 1] * fb, q))
    pe, ne, te = p[-1], n[-1], t[-1]
    ea, eb, eo = m._eye
    ell = np.outer(_CIRCLE14[:, 0] * ea, te) + np.outer(_CIRCLE14[:, 1] * eb, ne)
    return rings + [caudal] + fins + [pe + eo * ne + ell, pe - eo * ne + ell]


@pytest.mark.parametrize("kw", [{}, {"wave": "standing", "body_width": 0.16, "caudal_spread": 1.35},
                                {"body_width": 0.09, "freq_hz": 12.0, "amplitude": 0.14}])
def test_compiled_midline_and_polygons_are_the_numpy_ones_bit_for_bit(kw):
    m = model(**kw)
    rng = np.random.default_rng(18)
    for _ in range(60):
        st = state(x=rng.uniform(150, 250), y=rng.uniform(150, 250), heading=rng.uniform(-np.pi, np.pi),
                   activity=rng.uniform(0, 1.2), bend=rng.uniform(-0.6, 0.6))
        t_s = float(rng.uniform(0, 30))
        np.testing.assert_array_equal(m.body_frame_midline(st, t_s), reference_body_frame_midline(m, st, t_s))
        mid = m.midline(st, t_s)
        sh = m.shapes(mid, t_s)
        polys = [p for ps, _ in sh.layers for p in ps]
        ref = reference_polygons(m, mid, t_s)
        n_rings = m._scales.size
        # layers: fins, caudal, the rings, eyes
        expected = ref[n_rings + 1 : n_rings + 3] + [ref[n_rings]] + ref[:n_rings] + ref[n_rings + 3 :]
        assert len(polys) == len(expected)
        for got, want in zip(polys, expected):
            np.testing.assert_array_equal(got, want)
        allp = np.concatenate([ref[0]] + ref[n_rings:])
        assert sh.bbox == (allp[:, 0].min(), allp[:, 1].min(), allp[:, 0].max(), allp[:, 1].max())
