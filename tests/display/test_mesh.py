"""The fish model: mesh from profiles or silhouettes, fins, normals, UVs; the texture; the config."""

import cv2
import numpy as np
import pytest

from display import mesh as mesh_mod
from display.config import DisplayConfig
from display.mesh import FishShape, ProfileError, build_mesh, silhouette_extents
from display.texture import TextureError, asset_path, make_molly_texture, read_image, texture_for
from rig.config import ConfigError, FishConfig, load_config


@pytest.fixture(scope="module")
def default_mesh():
    return build_mesh(DisplayConfig(), FishConfig(length_mm=40.0))


def test_mesh_spans_snout_to_tail_tip(default_mesh):
    m = default_mesh
    assert m.positions.dtype == np.float32 and m.indices.dtype == np.uint32
    np.testing.assert_allclose(m.positions[:, 0].min(), 0.0, atol=1e-6)
    np.testing.assert_allclose(m.positions[:, 0].max(), 40.0, atol=1e-5)
    # the snout tip and the tail tip lie on the body axis
    assert np.any(np.all(np.abs(m.positions - [0.0, 0.0, 0.0]) < 1e-6, axis=1))
    assert np.any(np.all(np.abs(m.positions - [40.0, 0.0, 0.0]) < 1e-5, axis=1))
    assert m.indices.max() < m.n_vertices


def test_mesh_has_every_fin_and_unit_normals(default_mesh):
    m = default_mesh
    fin = m.fin
    assert {0.0, 1.0, 2.0} <= set(np.unique(fin))
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-5)
    # dorsal fin above the back, anal fin below the belly, caudal behind the peduncle
    shape = FishShape.from_config(DisplayConfig())
    median = m.positions[fin == 1.0] / 40.0
    top, bottom, _ = shape.body(median[:, 0])
    assert np.max(median[:, 1] - top) > 0.8 * shape.dorsal[2]
    assert np.max(-median[:, 1] - bottom) > 0.8 * shape.anal[2]
    assert median[:, 0].max() == pytest.approx(1.0) and np.abs(median[median[:, 0] > 0.9, 1]).max() > 0.1
    # pectorals stick out of the flanks on both sides
    pect = m.positions[fin == 2.0] / 40.0
    assert pect[:, 2].max() > 0.05 and pect[:, 2].min() < -0.05
    # fins are thin surfaces in the model's midplane (all but the pectorals)
    np.testing.assert_allclose(median[:, 2], 0.0, atol=1e-9)


def test_body_normals_point_outward(default_mesh):
    m = default_mesh
    body_v = m.fin == 0.0
    p, n = m.positions[body_v].astype(float), m.normals[body_v].astype(float)
    inner = (p[:, 0] > 4.0) & (p[:, 0] < 28.0)
    radial = p[inner] * [0.0, 1.0, 1.0]
    assert np.mean(np.sum(radial * n[inner], axis=1) > 0) > 0.99


def test_uvs_are_a_side_projection(default_mesh):
    m = default_mesh
    assert m.uvs.min() >= 0.0 and m.uvs.max() <= 1.0
    np.testing.assert_allclose(m.uvs[:, 0], m.positions[:, 0] / 40.0, atol=1e-6)
    lo, hi = FishShape.from_config(DisplayConfig()).texture_box()
    np.testing.assert_allclose(m.uvs[:, 1], (m.positions[:, 1] / 40.0 - lo) / (hi - lo), atol=1e-5)


@pytest.mark.parametrize("n_bones", [1, 3, 8, 20])
def test_bone_count_changes_without_code_changes(n_bones):
    m = build_mesh(DisplayConfig(rings=16, around=8, fin_segments=4), FishConfig(n_bones=n_bones))
    assert m.bone_ids.max() == n_bones - 1
    np.testing.assert_allclose(m.weights.sum(axis=1), 1.0, atol=1e-6)


def test_profile_scales_with_length():
    a = build_mesh(DisplayConfig(), FishConfig(length_mm=40.0))
    b = build_mesh(DisplayConfig(), FishConfig(length_mm=100.0))
    np.testing.assert_allclose(b.positions, a.positions * 2.5, rtol=1e-5, atol=1e-4)


def _ellipse_png(path, w, h, scale=1.0):
    img = np.full((h + 40, w + 40), 255, np.uint8)
    cv2.ellipse(img, (20 + w // 2, 20 + h // 2), (w // 2, int(h // 2 * scale)), 0, 0, 360, 0, -1)
    cv2.imwrite(str(path), img)


def test_silhouettes_give_the_profile(tmp_path):
    side, top = tmp_path / "side.png", tmp_path / "top.png"
    _ellipse_png(side, 400, 120)
    _ellipse_png(top, 400, 60)
    above, below = silhouette_extents(side, n=24)
    s = np.linspace(0.0, 1.0, 24)
    expected = 0.15 * np.sqrt(np.clip(1 - (2 * s - 1) ** 2, 0, 1))  # half-height 60 px / length 400 px
    np.testing.assert_allclose(above[1:-1], expected[1:-1], atol=4.0 / 400)
    np.testing.assert_allclose(below[1:-1], expected[1:-1], atol=4.0 / 400)
    config = DisplayConfig(side_silhouette=str(side), top_silhouette=str(top))
    shape = FishShape.from_config(config)
    np.testing.assert_allclose(shape.top[1:-1], expected[1:-1] * shape.peduncle, atol=0.01)
    np.testing.assert_allclose(shape.width[1:-1], 0.5 * expected[1:-1] * shape.peduncle, atol=0.01)
    assert build_mesh(config, FishConfig()).n_vertices > 0


def test_silhouette_facing_right_is_mirrored(tmp_path):
    img = np.full((100, 300), 255, np.uint8)
    cv2.fillConvexPoly(img, np.array([[20, 50], [280, 20], [280, 80]]), 0)  # snout (tip) at the left
    cv2.imwrite(str(tmp_path / "l.png"), img)
    cv2.imwrite(str(tmp_path / "r.png"), img[:, ::-1])
    left = silhouette_extents(tmp_path / "l.png", n=9)
    right = silhouette_extents(tmp_path / "r.png", n=9, mirror=True)
    np.testing.assert_allclose(right, left)
    assert left[0][-1] > 0.1 > left[0][1]  # deepest at the tail end, as drawn


def test_silhouette_with_alpha(tmp_path):
    rgba = np.zeros((100, 300, 4), np.uint8)
    cv2.ellipse(rgba, (150, 50), (140, 30), 0, 0, 360, (200, 100, 50, 255), -1)
    cv2.imwrite(str(tmp_path / "a.png"), rgba)
    above, below = silhouette_extents(tmp_path / "a.png", n=11)
    np.testing.assert_allclose(above[5], 30.5 / 280, atol=2.0 / 280)


def test_silhouette_errors_name_the_file(tmp_path):
    with pytest.raises(ProfileError, match="missing.png"):
        silhouette_extents(tmp_path / "missing.png")
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((50, 50), 255, np.uint8))
    with pytest.raises(ProfileError, match="blank.png: no fish"):
        silhouette_extents(tmp_path / "blank.png")


def test_shipped_texture_is_the_generated_molly():
    shipped = read_image(asset_path("molly.png"))
    made = make_molly_texture(FishShape.from_config(DisplayConfig()))
    np.testing.assert_array_equal(shipped, made)
    assert np.array_equal(texture_for(DisplayConfig()), shipped)


def test_texture_follows_a_changed_outline_and_user_images(tmp_path):
    taller = DisplayConfig(dorsal_height=0.2)
    img = texture_for(taller)
    lo, hi = FishShape.from_config(taller).texture_box()
    assert img.shape[0] == round(1024 * (hi - lo))
    photo = np.zeros((50, 120, 3), np.uint8)
    photo[:, :, 2] = 255  # BGR red
    cv2.imwrite(str(tmp_path / "photo.png"), photo)
    photo[:, 100:] = (0, 255, 0)  # green at the right edge
    cv2.imwrite(str(tmp_path / "photo.png"), photo)
    rgba = texture_for(DisplayConfig(texture=str(tmp_path / "photo.png")))
    assert rgba.shape == (50, 120, 4)
    np.testing.assert_array_equal(rgba[0, 0], [255, 0, 0, 255])
    np.testing.assert_array_equal(rgba[0, -1], [0, 255, 0, 255])
    # a fish photographed facing right is mirrored so its snout comes to the left edge
    mirrored = texture_for(DisplayConfig(texture=str(tmp_path / "photo.png"), snout_side="right"))
    np.testing.assert_array_equal(mirrored, rgba[:, ::-1])


def test_texture_errors_name_the_file(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(TextureError, match="bad.png"):
        texture_for(DisplayConfig(texture=str(tmp_path / "bad.png")))
    with pytest.raises(ValueError, match="width"):
        make_molly_texture(FishShape.from_config(DisplayConfig()), width=8)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(profile_top=[0.0, 0.1]), "profile_top"),
        (dict(stations=[0.0, 0.5, 0.4], profile_top=[0, 0, 0], profile_bottom=[0, 0, 0], profile_width=[0, 0, 0]), "increasing"),
        (dict(stations=[0.0, 0.5, 0.99], profile_top=[0, 0, 0], profile_bottom=[0, 0, 0], profile_width=[0, 0, 0]), "0.98"),
        (dict(background_color=[1.0, 1.0]), "background_color"),
        (dict(light_dir=[0.0, 0.0, 0.0]), "light_dir"),
        (dict(dorsal_start=0.6, dorsal_end=0.5), "dorsal_end"),
        (dict(anal_start=0.6, anal_end=0.5), "anal_end"),
    ],
)
def test_config_checks_its_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DisplayConfig(**kwargs)


def test_config_file_errors_name_file_and_key(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text("[display]\nrefresh_hz = 0.5\n")
    with pytest.raises(ConfigError, match=r"rig.toml: \[display\] refresh_hz: expected a value in"):
        load_config(f)
    f.write_text("[display]\nwidth_mm = 600\n")  # the monitor's mm are the calibration's
    with pytest.raises(ConfigError, match=r"rig.toml: \[display\] width_mm: removed: .* calibration.toml \[display.NAME\] width_mm"):
        load_config(f)
    f.write_text("[display]\nmode = \"projector\"\n")
    with pytest.raises(ConfigError, match="mode"):
        load_config(f)
    f.write_text("[display]\nprofile_top = [0.1]\n")
    with pytest.raises(ConfigError, match="profile_top"):
        load_config(f)
    f.write_text("[display]\nmonitor = 1\n")
    assert load_config(f).display.monitor == 1


def test_vertex_normals_of_a_flat_square():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    np.testing.assert_allclose(mesh_mod.vertex_normals(pts, tris), np.tile([0.0, 0.0, 1.0], (4, 1)))
