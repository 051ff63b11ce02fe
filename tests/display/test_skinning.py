"""The numpy reference of the skinning: weights, bone matrices, analytic cases."""

import math

import numpy as np
import pytest

from display import skinning
from display.config import DisplayConfig
from display.mesh import build_mesh
from rig import body
from rig.config import FishConfig


def stim(x=0.0, y=0.0, depth=0.0, heading=0.0, bends=None, n=8):
    return {"x_mm": x, "y_mm": y, "depth_mm": depth, "heading": heading, "bends": [0.0] * (n - 1) if bends is None else list(bends)}


@pytest.mark.parametrize("fractions", [[1, 1], [1, 1, 1], [1] * 8, [3, 2, 2, 1, 1, 1, 0.5, 0.5], [1] * 13])
def test_weights_sum_to_one_with_at_least_two_bones(fractions):
    s = np.linspace(0.0, 1.0, 2001)
    ids, w = skinning.skin_weights(s, fractions, sigma=0.6)
    assert ids.shape == w.shape == (s.size, 4)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert np.all((w > 1e-9).sum(axis=1) >= 2)
    assert ids.max() < len(fractions)


def test_weights_fall_off_smoothly_along_the_axis():
    s = np.linspace(0.0, 1.0, 4001)
    ids, w = skinning.skin_weights(s, [1] * 8, sigma=0.6)
    dense = np.zeros((s.size, 8))  # unused slots are bone 0 with weight 0: add, never overwrite
    for k in range(4):
        np.add.at(dense, (np.arange(s.size), ids[:, k]), w[:, k])
    # no jumps: a step of 1/4000 body length moves no weight by more than 1 %
    assert np.abs(np.diff(dense, axis=0)).max() < 0.01
    # each bone is strongest over its own middle
    centres = (np.arange(8) + 0.5) / 8
    strongest = dense[np.searchsorted(s, centres)].argmax(axis=1)
    np.testing.assert_array_equal(strongest, np.arange(8))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(axial=[0.0, np.nan], fractions=[1, 1]), "axial"),
        (dict(axial=[0.0], fractions=[1, 1], sigma=0.0), "sigma"),
        (dict(axial=[0.0], fractions=[1, 1], influences=0), "influences"),
        (dict(axial=[0.0], fractions=[1, -1]), "fractions"),
    ],
)
def test_weights_check_their_inputs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        skinning.skin_weights(**kwargs)


@pytest.mark.parametrize(
    "stimulus, match",
    [
        ({"y_mm": 0, "depth_mm": 0, "heading": 0, "bends": [0] * 7}, "x_mm"),
        (dict(stim(), heading="left"), "heading"),
        (dict(stim(), y_mm=math.nan), "y_mm"),
        (dict(stim(), depth_mm=-1.0), "depth_mm"),
        (dict(stim(), bends=[0.0] * 6), "bends"),
        (dict(stim(), bends=None), "bends"),
        (dict(stim(), bends=[0.0] * 6 + [math.inf]), "bends"),
        ([0, 0, 0], "dict"),
    ],
)
def test_stimulus_is_checked_naming_the_key(stimulus, match):
    with pytest.raises(ValueError, match=match):
        skinning.check_stimulus(stimulus, 8)


@pytest.fixture(scope="module")
def mesh():
    return build_mesh(DisplayConfig(), FishConfig())


def test_a_straight_chain_leaves_the_mesh_unchanged(mesh):
    # heading pi: bone 0 points along +x, as the rest pose; the middle of the axis (L/2) at the origin
    m = skinning.bone_matrices(stim(heading=math.pi), 40.0, body.bone_fractions(8))
    out = skinning.skin(mesh.positions, mesh.bone_ids, mesh.weights, m)
    np.testing.assert_allclose(out, mesh.positions - np.array([20.0, 0.0, 0.0]), atol=1e-4)
    normals = skinning.skin_normals(mesh.normals, mesh.bone_ids, mesh.weights, m)
    np.testing.assert_allclose(normals, mesh.normals, atol=1e-5)


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.0])
def test_heading_and_position_move_the_straight_fish_rigidly(mesh, heading):
    m = skinning.bone_matrices(stim(x=5.0, y=-3.0, depth=12.0, heading=heading), 40.0, body.bone_fractions(8))
    out = skinning.skin(mesh.positions, mesh.bone_ids, mesh.weights, m)
    r = skinning.rotation_y(heading + math.pi)
    expected = (mesh.positions - np.array([20.0, 0.0, 0.0])) @ r.T + np.array([5.0, -3.0, -12.0])
    np.testing.assert_allclose(out, expected, atol=1e-4)


@pytest.mark.parametrize("theta", [0.3, -0.5])
def test_one_joint_turned_moves_the_tail_tip_to_a_known_place(theta):
    # N = 8 equal bones of 5 mm; bend 3 turns bones 4..7 about joint 4, the middle of the axis, which
    # stays at the origin. The tail tip rests 20 mm behind joint 4; its weights are all on bones 4..7.
    fish = FishConfig()
    mesh_pts = np.array([[40.0, 0.0, 0.0], [40.0, 1.5, 0.0], [10.0, 0.0, 0.0]])
    ids, w = skinning.skin_weights(mesh_pts[:, 0] / 40.0, fish.fractions)
    assert set(ids[0][w[0] > 0]) <= {4, 5, 6, 7}
    bends = [0.0] * 7
    bends[3] = theta
    m = skinning.bone_matrices(stim(heading=math.pi, bends=bends), 40.0, fish.fractions)
    out = skinning.skin(mesh_pts, ids, w, m)
    # positive bends turn like positive heading: toward +depth, i.e. world -Z
    tip = np.array([20.0 * math.cos(theta), 0.0, -20.0 * math.sin(theta)])
    np.testing.assert_allclose(out[0], tip, atol=1e-6)
    np.testing.assert_allclose(out[1], tip + [0.0, 1.5, 0.0], atol=1e-6)
    # a vertex on bone 1, far from the joint, stays where it was
    np.testing.assert_allclose(out[2], [-10.0, 0.0, 0.0], atol=1e-9)


def test_bone_matrices_are_the_chain_worlds_joints_and_angles():
    """bone_matrices (arrays, every refresh) against chain_world and rotation_y, bone by bone."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 8, 24):
        fr = body.bone_fractions(n, rng.uniform(0.5, 2.0, n))
        for _ in range(20):
            s = stim(x=rng.uniform(-50, 50), y=rng.uniform(-30, 30), depth=rng.uniform(0, 80), heading=rng.uniform(-4, 4),
                     bends=list(rng.uniform(-0.6, 0.6, n - 1)))
            m = skinning.bone_matrices(s, 37.0, fr)
            angles, joints = skinning.chain_world(s["x_mm"], s["y_mm"], s["depth_mm"], s["heading"], s["bends"], 37.0, fr)
            rest = body.joint_fractions(fr)[:-1] * 37.0
            for k in range(n):
                r = skinning.rotation_y(angles[k])
                np.testing.assert_allclose(m[k, :3, :3], r, atol=1e-12)
                np.testing.assert_allclose(m[k, :3, 3], joints[k] - r @ [rest[k], 0.0, 0.0], atol=1e-9)
                np.testing.assert_array_equal(m[k, 3], [0.0, 0.0, 0.0, 1.0])


def test_chain_world_joints_follow_rig_body():
    fr = body.bone_fractions(4, [2, 1, 1, 1])
    bends = [0.2, -0.1, 0.4]
    angles, joints = skinning.chain_world(0.0, 7.0, 30.0, 0.5, bends, 50.0, fr)
    np.testing.assert_allclose(angles, body.bones_from_bends(0.5, bends))
    steps = np.diff(joints, axis=0)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 50.0 * fr)
    # horizontal plane: y constant; directions (cos a, 0, -sin a)
    np.testing.assert_allclose(joints[:, 1], 7.0)
    np.testing.assert_allclose(steps[:, 0] / (50.0 * fr), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(-steps[:, 2] / (50.0 * fr), np.sin(angles), atol=1e-12)
    # the middle of the axis sits at (x, depth)
    mid = body.points_at_arc_fractions(np.stack([joints[:, 0], -joints[:, 2]], -1), [0.5])[0]
    np.testing.assert_allclose(mid, [0.0, 30.0], atol=1e-9)


def test_blend_matrices_checks_bone_ids():
    with pytest.raises(ValueError, match="bone_ids"):
        skinning.blend_matrices(np.array([[0, 9, 0, 0]]), np.array([[1.0, 0, 0, 0]]), np.tile(np.eye(4), (8, 1, 1)))
    with pytest.raises(ValueError, match="same shape"):
        skinning.blend_matrices(np.array([[0, 1]]), np.array([[1.0, 0, 0, 0]]), np.tile(np.eye(4), (8, 1, 1)))
