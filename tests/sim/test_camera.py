"""The synthetic camera (sim.camera): determinism, truth that lines up with the pixels, realism."""

import json
import math

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from rig import body
from rig.config import FishConfig
from sim.camera import SimCamera, _mix64, check_settings
from sim.config import SimConfig
from sim.swim import REST, TURN

CLEAN = dict(noise_sigma=0.0, distractor=False, reflections=False, illumination_gradient=0.0, fish_length_px=120.0)


@pytest.fixture(scope="module")
def clean():
    return SimCamera(480, 384, 200.0, seed=3, sim=SimConfig(**CLEAN))


@pytest.fixture(scope="module")
def real():
    return SimCamera(480, 384, 200.0, seed=2, sim=SimConfig(fish_length_px=120.0))


def density(cam, img):
    """Absorption recovered from a noise-free frame: 1 - grey / light."""
    return 1.0 - img.astype(float) / cam.background.astype(float)


def sample(img, pts):
    return map_coordinates(img, [pts[:, 1], pts[:, 0]], order=1)


def crossing(d, end, outward):
    """Distance (px) along ``outward`` from ``end`` where the density falls to half its value 2 px inside."""
    u = np.linspace(-2.0, 4.0, 601)
    prof = sample(d, end[None] + u[:, None] * outward[None])
    below = np.flatnonzero(prof < 0.5 * prof[0])
    return u[below[0]]


def times(cam, n=8):
    """Frame times that include turns and the long rest."""
    modes = cam.path.modes(0.0, 10.0)
    t_turn = np.flatnonzero(modes == TURN)[::37][:3] * 0.01
    t_rest = np.flatnonzero(modes == REST)[::97][:2] * 0.01
    return list(np.linspace(0.1, 4.9, n - 5)) + list(t_turn) + list(t_rest)


def test_truth_midline_lies_inside_the_rendered_body(clean):
    sim = clean.sim
    body_d = sim.fish_contrast
    fin_d = sim.caudal_opacity * sim.fish_contrast
    for t in times(clean):
        d = density(clean, clean.render_at(t))
        pose = clean.truth_at(t)
        vals = sample(d, pose.midline)
        assert np.all(vals[1:16] > 0.6 * body_d), t  # the body, snout to peduncle
        assert np.all(vals[16:-1] > 0.6 * fin_d), t  # through the caudal fin


def test_truth_midline_reaches_both_ends(clean):
    for t in times(clean):
        d = density(clean, clean.render_at(t))
        m = clean.truth_at(t).midline
        out_head = (m[0] - m[1]) / np.linalg.norm(m[0] - m[1])
        out_tail = (m[-1] - m[-2]) / np.linalg.norm(m[-1] - m[-2])
        # the rendered body ends (half density) within half a pixel of the truth's snout and tail tip
        assert abs(crossing(d, m[0], out_head)) < 0.5, t
        assert abs(crossing(d, m[-1], out_tail)) < 0.5, t
        # and nothing of the body lies beyond them
        assert sample(d, (m[0] + 2.5 * out_head)[None])[0] < 0.1 * clean.sim.fish_contrast
        assert sample(d, (m[-1] + 2.5 * out_tail)[None])[0] < 0.1 * clean.sim.fish_contrast


@pytest.mark.parametrize("shift", [(0.25, 0.0), (0.5, 0.0), (0.0, 0.75), (0.3, -0.6), (0.1, 0.1), (-0.45, 0.2)])
def test_fractional_shift_moves_centroid_and_truth_alike(clean, shift):
    t = 1.37
    st = clean.path.state_at(t)
    ys, xs = np.mgrid[0 : clean.height, 0 : clean.width]

    def centroid(img):
        dark = clean.background.astype(float) - img
        return np.array([(dark * xs).sum(), (dark * ys).sum()]) / dark.sum()

    moved = st.shifted(*shift)
    c0, c1 = centroid(clean.render_state(st, t)), centroid(clean.render_state(moved, t))
    np.testing.assert_allclose(c1 - c0, shift, atol=0.03)
    p0, p1 = clean.truth_state(st, t), clean.truth_state(moved, t)
    np.testing.assert_allclose(p1.midline - p0.midline, np.broadcast_to(shift, p0.midline.shape), atol=1e-9)
    np.testing.assert_allclose(p1.bones, p0.bones, atol=1e-9)


def test_truth_area_matches_the_rendered_body(clean):
    sim = clean.sim
    for t in times(clean, 6):
        d = density(clean, clean.render_at(t))
        pose = clean.truth_at(t)
        # between the pectoral fins' density and the caudal fin's: body and caudal fin, not pectorals
        thr = 0.5 * (sim.fin_opacity + sim.caudal_opacity) * sim.fish_contrast
        assert (d > thr).sum() == pytest.approx(pose.area, rel=0.06), t


def test_frames_are_deterministic_in_any_order(real):
    other = SimCamera(480, 384, 200.0, seed=2, sim=SimConfig(fish_length_px=120.0))
    idx = [0, 5, 400, 3, 1999, 6]
    a = {i: real.render(i).copy() for i in idx}
    b = {i: other.render(i).copy() for i in reversed(idx)}
    for i in idx:
        np.testing.assert_array_equal(a[i], b[i])
    np.testing.assert_array_equal(real.render(400), real.render_at(400 / 200.0))
    assert not np.array_equal(a[0], a[5])
    assert real.truth(400).midline.tolist() == other.truth_at(2.0).midline.tolist()


def test_different_seeds_differ():
    a = SimCamera(320, 256, 100.0, seed=1, sim=SimConfig(fish_length_px=60.0)).render(10)
    b = SimCamera(320, 256, 100.0, seed=2, sim=SimConfig(fish_length_px=60.0)).render(10)
    assert not np.array_equal(a, b)


def test_render_into_out(real):
    out = np.zeros(real.shape, np.uint8)
    assert real.render(7, out) is out
    np.testing.assert_array_equal(out, real.render(7))
    with pytest.raises(ValueError, match="out"):
        real.render(7, np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="out"):
        real.render(7, np.zeros(real.shape, np.uint16))


def test_realistic_defaults_noise_fish_contrast_and_distractor(real):
    sim = real.sim
    frames = [real.render(i).astype(float) for i in (0, 1)]
    tank = real.tank
    inner = (slice(int(tank.y0) + 5, int(tank.y1) - 5), slice(int(tank.x0) + 5, int(tank.x1) - 5))
    diff = frames[0] - real.background
    # noise: the configured sigma where neither fish nor distractor is
    quiet = np.abs(diff) < 5 * sim.noise_sigma
    assert np.std(diff[inner][quiet[inner]]) == pytest.approx(sim.noise_sigma, rel=0.1)
    assert not np.array_equal(frames[0][inner], frames[1][inner])  # fresh noise every frame
    # the backlit tank is bright, the fish dark, like real top-view data
    assert np.median(real.background[inner]) == pytest.approx(sim.background_level, rel=0.1)
    pose = real.truth(0)
    core = sample(frames[0] / real.background, pose.midline[3:12]).mean()
    assert core == pytest.approx(1 - sim.fish_contrast, abs=0.1)
    # a second dark blob away from the fish: the distractor
    dark = diff < -0.25 * sim.background_level
    grid = np.mgrid[0 : real.height, 0 : real.width][::-1].reshape(2, -1).T
    near_fish = np.min(np.hypot(*(grid[:, None, :] - pose.midline[None]).transpose(2, 0, 1)), axis=1)
    assert (dark.ravel() & (near_fish > 0.3 * sim.fish_length_px)).sum() > 20


@pytest.mark.parametrize("margin, gap", [(0.05, 8.0), (0.012, 1.0)])  # 0.012: the mirror runs off the frame
def test_reflection_shows_beyond_the_wall_only(margin, gap):
    sim = SimConfig(**{**CLEAN, "reflections": True, "tank_margin": margin})
    cam = SimCamera(480, 384, 200.0, seed=3, sim=sim)
    st = cam.path.state_at(0.5)
    # swimming along the left wall, ``gap`` px of water between the body's side and the glass
    hw = 0.5 * sim.body_width * sim.fish_length_px
    near = type(st)(st.t, cam.tank.x0 + hw + gap, 190.0, math.pi / 2, 0.0, 0.0, 0.0, st.mode)
    with_r = cam.render_state(near, 0.5).astype(int)
    cam.sim.reflections = False
    try:
        without = cam.render_state(near, 0.5).astype(int)
    finally:
        cam.sim.reflections = True
    changed = np.argwhere(with_r != without)
    assert changed.size > 0
    assert changed[:, 1].max() < cam.tank.x0  # only beyond the wall
    assert (without - with_r).max() > 5


def test_truth_follows_the_bone_chain():
    cam = SimCamera(320, 256, 100.0, seed=1, fish=FishConfig(n_bones=5, bone_fractions=[3, 2, 2, 2, 1]),
                    sim=SimConfig(fish_length_px=60.0))
    pose = cam.truth(12)
    fr = FishConfig(n_bones=5, bone_fractions=[3, 2, 2, 2, 1]).fractions
    assert pose.bones.shape == (5,)
    np.testing.assert_allclose(pose.bones, body.bone_angles_from_midline(pose.midline, fr))
    assert pose.heading == pytest.approx(body.wrap_angle(pose.bones[0] + math.pi))
    assert pose.length == pytest.approx(60.0, rel=3e-3)
    assert cam.sidecar()["bone_lengths_px"] == pytest.approx([18.0, 12.0, 12.0, 12.0, 6.0])


def test_sidecar_records_every_generator_parameter(real):
    sc = real.sidecar()
    json.dumps(sc)
    for key in ("source", "version", "fps", "width", "height", "n_bones", "bone_fractions", "seed", "noise_sigma",
                "fin_opacity", "wave", "freq_hz", "amplitude", "wavelength", "travelling_index", "distractor", "sim"):
        assert key in sc, key
    assert sc["sim"]["fish_length_px"] == 120.0 and sc["seed"] == 2 and sc["source"] == "sim"
    assert 0.0 < sc["travelling_index"] <= 1.0
    standing = SimCamera(320, 256, 100.0, sim=SimConfig(fish_length_px=60.0, wave="standing"))
    assert standing.sidecar()["travelling_index"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(width=8), "width"),
        (dict(height=10.5), "height"),
        (dict(fps=0.0), "fps"),
        (dict(seed=-1), "seed"),
        (dict(width=100, height=100, sim=SimConfig(fish_length_px=200.0)), "too long"),
        (dict(sim=SimConfig(fish_length_px=5.0)), "0 \\(auto\\) or at least 10 px"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimCamera(**kwargs)
    # the check that vfish config check and the launcher run, rendering nothing, says the same
    settings = {"width": 1280, "height": 1024, "fps": 200.0, "seed": 1, "sim": None, **kwargs}
    with pytest.raises(ValueError, match=match):
        check_settings(**settings)


def test_check_settings_passes_what_the_camera_can_film():
    check_settings(1280, 1024, 200.0, 1, SimConfig(fish_length_px=570.0))  # 1.6 L = 912 px fits 922 px
    SimCamera(1280, 1024, 200.0, sim=SimConfig(fish_length_px=570.0))
    with pytest.raises(ValueError, match="too long"):
        check_settings(1280, 1024, 200.0, 1, SimConfig(fish_length_px=580.0))


@pytest.mark.parametrize("size,length", [((1280, 1024), 200.0), ((640, 512), 100.0), ((640, 480), 93.75), ((2560, 2048), 400.0)])
def test_auto_fish_length_scales_with_the_frame(size, length):
    cam = SimCamera(*size, fps=100.0)
    assert cam.sim.fish_length_px == pytest.approx(length)
    assert sum(cam.sidecar()["bone_lengths_px"]) == pytest.approx(length)


def test_bad_times(real):
    with pytest.raises(ValueError, match="index"):
        real.render(-1)
    with pytest.raises(ValueError, match="index"):
        real.truth(1.5)
    with pytest.raises(ValueError, match="t_s"):
        real.render_at(float("inf"))
    with pytest.raises(ValueError, match="t_s"):
        real.truth_at(-0.1)


def test_noise_offsets_are_hashed_not_sequential():
    assert _mix64(1, 5) == _mix64(1, 5)
    assert len({_mix64(1, i) % 64 for i in range(200)}) > 50
