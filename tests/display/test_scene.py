"""Headless renders of the fish (EGL, llvmpipe): goldens, GPU skinning against numpy, life-size, look."""

import dataclasses
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from display import camera, skinning
from display.config import DisplayConfig
from display.mesh import FishShape
from display.scene import FISH_ATTRIBUTES, FISH_FORMAT, FishScene, shader_source
from rig.config import FishConfig

pytestmark = pytest.mark.gl

GOLDEN = Path(__file__).parent / "golden"
UPDATE = os.environ.get("VFISH_UPDATE_GOLDEN") == "1"
#: also write the renders here to look at them (e.g. VFISH_RENDER_DIR=/tmp/renders)
RENDER_DIR = os.environ.get("VFISH_RENDER_DIR")

STRAIGHT = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * 7}
#: heading 0 (snout right, bone 0 pointing to -x): positive bends turn the tail's bones from -x toward
#: -depth, so the tail sweeps toward the viewer; negative bends sweep it away
BENT = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0, 0.0, 0.0, 0.3, 0.5, 0.6, 0.6]}
BENT_AWAY = dict(BENT, bends=[-b for b in BENT["bends"]])
BLUE = [0.0, 0.0, 1.0]


def render(surface, config, stimulus, fish=None):
    scene = FishScene(surface, config, fish or FishConfig())
    try:
        scene.draw(stimulus)
        surface.swap()
        return surface.read_rgb()
    finally:
        scene.release()


def fish_mask(img, config):
    bg = np.round(np.asarray(config.background_color) * 255.0)
    return np.abs(img.astype(float) - bg).max(axis=2) > 10


def save(img, name):
    if RENDER_DIR:
        Path(RENDER_DIR).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(Path(RENDER_DIR) / name), img[..., ::-1])


def extent(mask):
    cols = np.flatnonzero(mask.any(axis=0))
    rows = np.flatnonzero(mask.any(axis=1))
    return cols[0], cols[-1], rows[0], rows[-1]


# --------------------------------------------------------------------------------------------
# goldens: the straight and the bent fish, as looked at


@pytest.mark.parametrize("name, stimulus", [("fish_straight", STRAIGHT), ("fish_bent", BENT), ("fish_bent_away", BENT_AWAY)])
def test_render_matches_golden(gl_surface, small_config, name, stimulus, tmp_path):
    img = render(gl_surface, small_config, stimulus)
    cv2.imwrite(str(tmp_path / f"{name}.png"), img[..., ::-1])
    save(img, f"{name}.png")
    path = GOLDEN / f"{name}.png"
    if UPDATE or not path.exists():
        if not UPDATE:
            pytest.fail(f"no golden {path.name}; run with VFISH_UPDATE_GOLDEN=1 and look at it")
        cv2.imwrite(str(path), img[..., ::-1])
    golden = cv2.imread(str(path))[..., ::-1]
    assert golden.shape == img.shape
    diff = np.abs(golden.astype(int) - img.astype(int)).max(axis=2)
    # tolerance: rasterisers differ at edges and in filtering, not in what is drawn where
    assert diff.mean() < 1.5
    assert np.mean(diff > 40) < 0.005


@pytest.mark.parametrize("stimulus, toward", [(BENT, True), (BENT_AWAY, False)])
def test_bend_shows_as_the_tail_sweeping_toward_or_away_from_the_viewer(gl_surface, small_config, fish, stimulus, toward):
    config = dataclasses.replace(small_config, background_color=BLUE)
    straight = fish_mask(render(gl_surface, config, STRAIGHT), config)
    bent = fish_mask(render(gl_surface, config, stimulus), config)
    x0, x1, _, _ = extent(straight)
    b0, b1, _, _ = extent(bent)
    # the snout stays, the tail end is foreshortened: the tail turned out of the glass's plane
    assert abs(b1 - x1) <= 1
    assert (b1 - b0) < 0.9 * (x1 - x0)
    # seen from the side, the turned tail covers less, and the caudal fin, nearly edge-on, stands as a
    # tall narrow strip at the tail end (the straight fin's rounded edge is short there)
    assert bent.sum() < 0.85 * straight.sum()
    assert bent[:, b0 : b0 + 4].sum() > 1.5 * straight[:, x0 : x0 + 4].sum()
    # and the tail tip is nearer the viewer (world +Z) or farther
    scene = FishScene(gl_surface, config, fish)
    try:
        m = scene.mesh
        world = skinning.skin(m.positions, m.bone_ids, m.weights, scene.bone_matrices(stimulus))
    finally:
        scene.release()
    tip_z = world[np.argmax(m.positions[:, 0]), 2]
    assert (tip_z > 5.0) if toward else (tip_z < -5.0)


# --------------------------------------------------------------------------------------------
# the GPU's skinning against the numpy reference


def gpu_world_positions(surface, scene, stimulus):
    """v_world of fish.vert.glsl for every vertex, by transform feedback, shape (V, 3)."""
    ctx = surface.ctx
    prog = ctx.program(vertex_shader=shader_source("fish.vert.glsl"), varyings=["v_world"])
    if "u_view_proj" in prog:
        prog["u_view_proj"].write(np.eye(4, dtype=np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(scene.geometry.vbo, FISH_FORMAT, *FISH_ATTRIBUTES)], skip_errors=True)
    out = ctx.buffer(reserve=scene.mesh.n_vertices * 12)
    scene.bones.write(scene.bone_matrices(stimulus))
    scene.bones.bind()
    vao.transform(out, mode=ctx.POINTS, vertices=scene.mesh.n_vertices)
    world = np.frombuffer(out.read(), dtype=np.float32).reshape(-1, 3).copy()
    for obj in (vao, out, prog):
        obj.release()
    return world


@pytest.mark.parametrize("stimulus", [STRAIGHT, BENT, dict(STRAIGHT, x_mm=-12.0, y_mm=6.0, depth_mm=80.0, heading=2.5, bends=[-0.3] * 7)])
def test_gpu_skinning_matches_numpy(gl_surface, small_config, fish, stimulus):
    scene = FishScene(gl_surface, small_config, fish)
    try:
        gpu = gpu_world_positions(gl_surface, scene, stimulus)
        m = scene.mesh
        ref = skinning.skin(m.positions, m.bone_ids, m.weights, scene.bone_matrices(stimulus))
        np.testing.assert_allclose(gpu, ref, atol=1e-3)  # mm
        px_gpu = camera.project(gpu, small_config, gl_surface.size)
        px_ref = camera.project(ref, small_config, gl_surface.size)
        assert np.abs(px_gpu - px_ref).max() < 0.01
    finally:
        scene.release()


def test_gpu_meets_the_analytic_case(gl_surface, small_config, fish):
    # one joint turned by theta: the tail tip (20 mm behind joint 4, the pivot at the origin) moves to
    # (20 cos theta, 0, -20 sin theta); a straight chain leaves the mesh as it rests, shifted by L/2
    theta = 0.4
    bends = [0.0] * 7
    bends[3] = theta
    scene = FishScene(gl_surface, small_config, fish)
    try:
        tip = int(np.argmin(np.linalg.norm(scene.mesh.positions - [40.0, 0.0, 0.0], axis=1)))
        gpu = gpu_world_positions(gl_surface, scene, dict(STRAIGHT, heading=math.pi, bends=bends))
        np.testing.assert_allclose(gpu[tip], [20.0 * math.cos(theta), 0.0, -20.0 * math.sin(theta)], atol=1e-4)
        rest = gpu_world_positions(gl_surface, scene, dict(STRAIGHT, heading=math.pi))
        np.testing.assert_allclose(rest, scene.mesh.positions - [20.0, 0.0, 0.0], atol=1e-4)
    finally:
        scene.release()


def numpy_silhouette(scene, config, stimulus, size):
    m = scene.mesh
    world = skinning.skin(m.positions, m.bone_ids, m.weights, scene.bone_matrices(stimulus))
    px = camera.project(world, config, size)
    mask = np.zeros((size[1], size[0]), np.uint8)
    shift = 4  # sub-pixel vertex positions; cv2's integer coordinates are pixel centres, as ours
    tris = np.round(px[m.indices] * (1 << shift)).astype(np.int32)
    for tri in tris:  # one by one: fillPoly of overlapping polygons leaves their overlaps empty
        cv2.fillConvexPoly(mask, tri, 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


@pytest.mark.parametrize("stimulus", [STRAIGHT, BENT])
def test_gpu_silhouette_matches_numpy_within_a_pixel(gl_surface, small_config, fish, stimulus):
    config = dataclasses.replace(small_config, background_color=BLUE, fin_alpha=False)
    scene = FishScene(gl_surface, config, fish)
    try:
        scene.draw(stimulus)
        gl_surface.swap()
        gpu = fish_mask(gl_surface.read_rgb(), config)
        ref = numpy_silhouette(scene, config, stimulus, gl_surface.size)
    finally:
        scene.release()
    k = np.ones((3, 3), np.uint8)
    ref_grown = cv2.dilate(ref.astype(np.uint8), k).astype(bool)
    gpu_grown = cv2.dilate(gpu.astype(np.uint8), k).astype(bool)
    assert gpu.sum() > 1000
    # every pixel of either silhouette lies within one pixel of the other
    assert not np.any(gpu & ~ref_grown), "GPU draws pixels more than a pixel outside the numpy silhouette"
    assert not np.any(ref & ~gpu_grown), "GPU leaves out pixels more than a pixel from its silhouette"
    assert (gpu & ref).sum() / (gpu | ref).sum() > 0.95


# --------------------------------------------------------------------------------------------
# life-size and placement


@pytest.mark.parametrize(
    "length_mm, depth_mm, monitor",
    [(40.0, 0.0, (100.0, 56.25)), (25.0, 0.0, (100.0, 56.25)), (40.0, 150.0, (100.0, 56.25)), (200.0, 0.0, (531.3, 298.9))],
)
def test_life_size(gl_surface, length_mm, depth_mm, monitor):
    """A fish of L mm spans L mm of the configured monitor at depth 0, and D/(D+d) of that deeper."""
    config = DisplayConfig(mode="headless", width_mm=monitor[0], height_mm=monitor[1], background_color=BLUE)
    img = render(gl_surface, config, dict(STRAIGHT, depth_mm=depth_mm), FishConfig(length_mm=length_mm))
    x0, x1, _, _ = extent(fish_mask(img, config))
    ppm = gl_surface.size[0] / monitor[0]
    d = config.viewing_distance_mm
    expected = length_mm * ppm * d / (d + depth_mm)
    assert abs((x1 - x0 + 1) - expected) <= 1.5


def test_position_moves_the_fish_right_and_up(gl_surface, small_config):
    config = dataclasses.replace(small_config, background_color=BLUE)
    x0, x1, y0, y1 = extent(fish_mask(render(gl_surface, config, STRAIGHT), config))
    m = extent(fish_mask(render(gl_surface, config, dict(STRAIGHT, x_mm=10.0, y_mm=5.0)), config))
    # 3.2 px/mm: 10 mm right is +32 px in x; 5 mm up is -16 px in image y (y down)
    assert abs((m[0] - x0) - 32) <= 1 and abs((m[1] - x1) - 32) <= 1
    assert abs((m[2] - y0) + 16) <= 1 and abs((m[3] - y1) + 16) <= 1
    # centred: the axis's middle at the screen's centre
    assert abs(0.5 * (x0 + x1) - (gl_surface.size[0] - 1) / 2) <= 1.0


# --------------------------------------------------------------------------------------------
# the look: fins visible, texture the right way round


@pytest.mark.parametrize("heading", [0.0, math.pi])
def test_fins_are_visible(gl_surface, small_config, heading):
    config = dataclasses.replace(small_config, background_color=BLUE)
    mask = fish_mask(render(gl_surface, config, dict(STRAIGHT, heading=heading)), config)
    shape = FishShape.from_config(config)
    ppm, L = 3.2, 40.0
    cy = (gl_surface.size[1] - 1) / 2
    cx = (gl_surface.size[0] - 1) / 2
    x0, x1, _, _ = extent(mask)
    # dorsal fin: above the back in the middle of the body
    s = 0.55
    col = int(round(cx + (0.5 - s) * L * ppm * (1 if heading == 0.0 else -1)))
    top_row = np.flatnonzero(mask[:, col])[0]
    back_row = cy - shape.body(s)[0] * L * ppm
    assert back_row - top_row > 0.6 * shape.dorsal_fin(s)[1] * L * ppm
    # caudal fin: taller than the peduncle near the tail tip
    tail_col = x0 + 6 if heading == 0.0 else x1 - 6
    rows = np.flatnonzero(mask[:, tail_col])
    assert rows[-1] - rows[0] > 2 * 0.7 * shape.caudal_height * L * ppm


@pytest.mark.parametrize("heading", [0.0, math.pi])
def test_texture_sits_right_eye_at_the_snout(gl_surface, heading):
    # a bigger fish so the eye spans several pixels; the darkest spot of the fish is the pupil
    config = DisplayConfig(mode="headless", width_mm=60.0, height_mm=33.75, background_color=[1.0, 1.0, 1.0])
    img = render(gl_surface, config, dict(STRAIGHT, heading=heading))
    mask = fish_mask(img, config)
    lum = np.where(mask, img.astype(float).sum(axis=2), np.inf)
    row, col = np.unravel_index(np.argmin(lum), lum.shape)
    x0, x1, _, _ = extent(mask)
    snout = x1 if heading == 0.0 else x0
    assert abs(col - snout) < 0.12 * (x1 - x0)  # the eye is at the snout end
    assert row < (gl_surface.size[1] - 1) / 2  # and above the body axis


def test_background_image_fills_the_screen_the_right_way_up(gl_surface, small_config, tmp_path):
    wall = np.zeros((90, 160, 3), np.uint8)
    wall[:45] = (0, 0, 255)  # BGR: red on top
    wall[45:] = (255, 0, 0)  # blue below
    cv2.imwrite(str(tmp_path / "wall.png"), wall)
    config = dataclasses.replace(small_config, background_image=str(tmp_path / "wall.png"))
    img = render(gl_surface, config, dict(STRAIGHT, x_mm=500.0))
    np.testing.assert_array_equal(img[2, 2], [255, 0, 0])
    np.testing.assert_array_equal(img[-3, -3], [0, 0, 255])


def test_a_bad_stimulus_raises_naming_the_key(gl_surface, small_config, fish):
    scene = FishScene(gl_surface, small_config, fish)
    try:
        with pytest.raises(ValueError, match="bends"):
            scene.draw(dict(STRAIGHT, bends=[0.0] * 3))
        assert scene.info()["bones"] == 8 and scene.info()["texture"] == "1024x395"
    finally:
        scene.release()


def test_many_bones_render(gl_surface, small_config):
    fish = FishConfig(n_bones=24)
    img = render(gl_surface, small_config, dict(STRAIGHT, bends=[0.03] * 23), fish)
    assert fish_mask(img, small_config).sum() > 1000


# --------------------------------------------------------------------------------------------
# looks: a stimulus's own texture, tint and size, loaded once and switched between draws


def draw_look(surface, scene, look, stimulus=STRAIGHT):
    scene.set_look(look)
    scene.draw(stimulus)
    surface.swap()
    return surface.read_rgb()


def test_a_look_changes_the_render_and_is_loaded_once(gl_surface, small_config, fish, tmp_path):
    config = dataclasses.replace(small_config, background_color=BLUE)
    red = np.zeros((40, 200, 4), np.uint8)
    red[..., 0], red[..., 3] = 255, 255  # a plain red fish: RGBA on disk as BGRA
    cv2.imwrite(str(tmp_path / "red.png"), cv2.cvtColor(red, cv2.COLOR_RGBA2BGRA))
    scene = FishScene(gl_surface, config, fish)
    try:
        own = draw_look(gl_surface, scene, "")
        assert scene.load_look("red", {"texture": str(tmp_path / "red.png")}) is True
        assert scene.load_look("red", {"texture": str(tmp_path / "red.png")}) is False  # once: the same look again is kept
        assert scene.load_look("dim", {"tint": [0.5, 0.5, 0.5]}) and scene.load_look("big", {"length_mm": 60.0})
        red_img = draw_look(gl_surface, scene, "red")
        dim_img = draw_look(gl_surface, scene, "dim")
        big_img = draw_look(gl_surface, scene, "big")
        again = draw_look(gl_surface, scene, "")
        save(red_img, "look_red.png")
    finally:
        scene.release()
    mask = fish_mask(own, config)
    np.testing.assert_array_equal(again, own)  # back to the display's own, exactly
    np.testing.assert_array_equal(fish_mask(red_img, config), mask)  # the same fish, another texture
    body = mask & (own.astype(int).sum(axis=2) > 200)  # lit body pixels (not its darkest spots)
    r, g, b = (red_img[body][:, k].astype(float) for k in range(3))
    assert np.median(r) > 3 * max(np.median(g), np.median(b), 1.0)
    dim_ratio = dim_img[body].astype(float).sum(axis=1) / own[body].astype(float).sum(axis=1)
    assert 0.4 < np.median(dim_ratio) < 0.6  # the texture's colours halved
    x0, x1, _, _ = extent(mask)
    b0, b1, _, _ = extent(fish_mask(big_img, config))
    assert abs((b1 - b0 + 1) - 60.0 / 40.0 * (x1 - x0 + 1)) <= 2.0  # 60 mm long where the fish is 40 mm


def test_a_looks_length_scales_the_chain_about_the_snout(gl_surface, small_config):
    """A look 60 mm long on a 40 mm rig fish skins the mesh as a 60 mm fish's scene does."""
    stim = dict(BENT, x_mm=3.0, depth_mm=20.0, heading=0.4)
    rig_fish, long_fish = FishConfig(), FishConfig(length_mm=60.0)
    scene = FishScene(gl_surface, small_config, rig_fish)
    long_scene = FishScene(gl_surface, small_config, long_fish)
    try:
        scene.load_look("long", {"length_mm": 60.0})
        scene.set_look("long")
        world = skinning.skin(scene.mesh.positions, scene.mesh.bone_ids, scene.mesh.weights, scene.bone_matrices(stim))
        ref = skinning.skin(long_scene.mesh.positions, long_scene.mesh.bone_ids, long_scene.mesh.weights, long_scene.bone_matrices(stim))
    finally:
        scene.release()
        long_scene.release()
    np.testing.assert_allclose(world, ref, atol=1e-4)  # mm; the meshes are float32


def test_a_bad_look_raises_naming_the_key_or_the_file(gl_surface, small_config, fish, tmp_path):
    scene = FishScene(gl_surface, small_config, fish)
    try:
        with pytest.raises(ValueError, match=r"tint: expected \[r, g, b\], each 0 to 4"):
            scene.load_look("x", {"tint": [1, 2]})
        with pytest.raises(ValueError, match=r"colour: unknown key \(known: texture, snout_side, tint, length_mm\)"):
            scene.load_look("x", {"colour": [1, 0, 0]})
        with pytest.raises(ValueError, match=r"length_mm: expected 1 to 1000"):
            scene.load_look("x", {"length_mm": -3})
        from display.texture import TextureError

        with pytest.raises(TextureError, match=r"nope.png: no such look's texture image file"):
            scene.load_look("x", {"texture": str(tmp_path / "nope.png")})
        with pytest.raises(ValueError, match=r"no look 'x' loaded \(loaded: none\)"):
            scene.set_look("x")
        assert scene.look == "" and set(scene.looks) == {""}
    finally:
        scene.release()
