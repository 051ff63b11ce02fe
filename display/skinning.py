"""Linear blend skinning of the fish on its N-bone chain: the numpy reference of ``fish.vert.glsl``.

Frames (ARCHITECTURE.md, Conventions):

- *Model frame* (the rest mesh, :mod:`display.mesh`): mm, ``x`` from the snout (0) to the tail tip (L)
  along the body axis, ``y`` up, ``z = x × y``. Bone k rests along ``+x`` from joint k at
  ``x = L * cumsum(fractions)[k-1]``.
- *World frame* (the virtual tank): mm, ``X`` along the glass to the right, ``Y`` up, both from the
  centre of the visible screen, ``Z`` toward the viewer, so ``depth_mm = -Z`` and the glass is ``Z = 0``.
- *Horizontal angles* (heading, bone angles, bends) are ``atan2(d depth, d x)`` in the horizontal plane:
  0 points to ``+x``, ``+pi/2`` away from the viewer (``+depth``). A direction ``a`` is the world
  vector ``(cos a, 0, -sin a)``, which is a rotation ``R_y(a)`` of ``+X`` about the world's up axis.

As on the wire, ``heading`` is where the fish faces, bone 0 points from the snout toward the tail
(``heading + pi``), and bone k+1's angle is bone k's plus ``bends[k]`` (:func:`rig.body.bones_from_bends`),
so positive bends turn the same way as positive heading. All bones bend in the horizontal plane; seen
from the side, the tail sweeps toward and away from the viewer.

The stimulus position (``x_mm``, ``y_mm``, ``depth_mm``) is where the middle of the body axis (half its
arc length) is, so a fish at (0, 0, 0) is centred on the screen whatever its bends.

Skinning: ``world = sum_i w_i M_i @ rest`` with ``M_k = T(J_k) R_y(a_k) T(-rest_k)``, where ``J_k`` is
joint k in the world, ``a_k`` bone k's angle and ``rest_k`` joint k's rest position. Normals use the
rotation part of the blended matrix.
"""

from __future__ import annotations

import math

import numpy as np

from rig import body

#: the most bones the shader's uniform block holds (rig.config.FishConfig allows up to 64)
MAX_BONES = 64
#: bones that move one vertex
INFLUENCES = 4

_STIMULUS_KEYS = ("x_mm", "y_mm", "depth_mm", "heading")


def skin_weights(axial, fractions, sigma: float = 0.6, influences: int = INFLUENCES):
    """Skin weights that fall off smoothly along the body axis.

    Each bone's weight is a Gaussian in *bone coordinates* (``b = k + (s - s_k) / f_k`` on bone k, so
    every bone spans one unit whatever its length) centred on the bone's middle, ``k + 0.5``. The
    ``influences`` largest are kept and normalised.

    Parameters
    ----------
    axial : array_like, shape (V,)
        Body positions of the vertices, in body lengths from the snout (0) to the tail tip (1).
    fractions : array_like, shape (N,)
        Bone-length fractions.
    sigma : float
        Width of the falloff in bone lengths (> 0).
    influences : int
        Bones kept per vertex (1 to 4, and at most N).

    Returns
    -------
    bone_ids : ndarray, shape (V, 4), int32
        Bone indices, strongest first; unused slots repeat bone 0 with weight 0.
    weights : ndarray, shape (V, 4), float32
        Weights summing to 1; with N >= 2 at least two are non-zero for every vertex.
    """
    s = np.asarray(axial, dtype=float).reshape(-1)
    if np.any(~np.isfinite(s)):
        raise ValueError("axial contains non-finite values")
    f = body.bone_fractions(len(fractions), fractions)
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    n = f.size
    k = int(min(influences, n, INFLUENCES))
    if k < 1:
        raise ValueError(f"influences must be 1 to {INFLUENCES}, got {influences}")
    jf = body.joint_fractions(f)
    s = np.clip(s, 0.0, 1.0)
    bone = np.clip(np.searchsorted(jf, s, side="right") - 1, 0, n - 1)
    b = bone + (s - jf[bone]) / f[bone]
    centres = np.arange(n) + 0.5
    w = np.exp(-0.5 * ((b[:, None] - centres[None, :]) / float(sigma)) ** 2)
    order = np.argsort(-w, axis=1, kind="stable")[:, :k]
    top = np.take_along_axis(w, order, axis=1)
    top /= top.sum(axis=1, keepdims=True)
    ids = np.zeros((s.size, INFLUENCES), dtype=np.int32)
    weights = np.zeros((s.size, INFLUENCES), dtype=np.float32)
    ids[:, :k] = order
    weights[:, :k] = top
    return ids, weights


def check_stimulus(stimulus: dict, n_bones: int):
    """Validate the fields of a stimulus that place the fish.

    Parameters
    ----------
    stimulus : dict
        ``x_mm``, ``y_mm``, ``depth_mm`` (>= 0), ``heading`` (rad), ``bends`` (N-1 rad).
    n_bones : int
        N of the ``[fish]`` chain.

    Returns
    -------
    tuple
        ``(x_mm, y_mm, depth_mm, heading, bends)`` as floats and an ndarray of shape (N-1,).

    Raises
    ------
    ValueError
        Naming the missing or bad key.
    """
    if not isinstance(stimulus, dict):
        raise ValueError(f"stimulus must be a dict, got {type(stimulus).__name__}")
    values = []
    for key in _STIMULUS_KEYS:
        if key not in stimulus or stimulus[key] is None:
            raise ValueError(f"stimulus: missing {key!r}")
        try:
            v = float(stimulus[key])
        except (TypeError, ValueError):
            raise ValueError(f"stimulus: {key!r} must be a number, got {stimulus[key]!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"stimulus: {key!r} must be finite, got {v}")
        values.append(v)
    if values[2] < 0:
        raise ValueError(f"stimulus: 'depth_mm' must be >= 0 (behind the glass), got {values[2]}")
    bends = stimulus.get("bends")
    if bends is None:
        raise ValueError("stimulus: missing 'bends'")
    bends = np.asarray(bends, dtype=float).reshape(-1)
    if bends.size != n_bones - 1:
        raise ValueError(f"stimulus: 'bends' must have N-1 = {n_bones - 1} values, got {bends.size}")
    if np.any(~np.isfinite(bends)):
        raise ValueError("stimulus: 'bends' must be finite")
    return (*values, bends)


def rotation_y(angle: float) -> np.ndarray:
    """The world rotation about +Y that turns +X to the horizontal direction ``angle``, shape (3, 3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def chain_world(x_mm, y_mm, depth_mm, heading, bends, length_mm, fractions):
    """Bone angles and world joint positions of a posed chain.

    Parameters
    ----------
    x_mm, y_mm, depth_mm : float
        Where the middle of the body axis is (display coordinates, mm).
    heading : float
        Where the fish faces (rad, horizontal angle).
    bends : array_like, shape (N-1,)
        Relative bone angles (rad).
    length_mm : float
        Body length.
    fractions : array_like, shape (N,)
        Bone-length fractions.

    Returns
    -------
    angles : ndarray, shape (N,)
        Bone angles (rad), head to tail.
    joints : ndarray, shape (N+1, 3)
        Joints in the world frame (mm), snout first.
    """
    f = body.bone_fractions(len(fractions), fractions)
    angles = np.asarray(body.bones_from_bends(heading, np.asarray(bends, dtype=float)), dtype=float).reshape(-1)
    if angles.size != f.size:
        raise ValueError(f"bends must have N-1 = {f.size - 1} values, got {angles.size - 1}")
    plane = body.chain_from_bone_angles((0.0, 0.0), angles, float(length_mm), f)  # (N+1, 2): (x, depth)
    mid = body.points_at_arc_fractions(plane, [0.5])[0]
    plane = plane - mid + np.array([float(x_mm), float(depth_mm)])
    joints = np.stack([plane[:, 0], np.full(len(plane), float(y_mm)), -plane[:, 1]], axis=-1)
    return angles, joints


def bone_matrices(stimulus: dict, length_mm: float, fractions) -> np.ndarray:
    """World-from-rest matrices of the N bones for one stimulus.

    Parameters
    ----------
    stimulus : dict
        ``x_mm``, ``y_mm``, ``depth_mm``, ``heading``, ``bends`` (see :func:`check_stimulus`).
    length_mm : float
        Body length.
    fractions : array_like, shape (N,)
        Bone-length fractions.

    Returns
    -------
    ndarray, shape (N, 4, 4), float64
        ``M_k = T(J_k) R_y(a_k) T(-rest_k)``, acting on column vectors.
    """
    f = body.bone_fractions(len(fractions), fractions)
    x, y, depth, heading, bends = check_stimulus(stimulus, f.size)
    # chain_world and rotation_y per bone, in one pass over arrays (the display does this every refresh)
    angles = heading + math.pi + np.concatenate(([0.0], np.cumsum(bends)))
    c, s = np.cos(angles), np.sin(angles)
    arc = body.joint_fractions(f) * float(length_mm)  # joints' arc length from the snout (straight bones)
    seg = np.diff(arc)
    plane_x = np.concatenate(([0.0], np.cumsum(seg * c)))
    plane_d = np.concatenate(([0.0], np.cumsum(seg * s)))
    half = 0.5 * arc[-1]  # the middle of the body axis goes to (x_mm, depth_mm)
    jx = plane_x[:-1] - np.interp(half, arc, plane_x) + x
    jz = -(plane_d[:-1] - np.interp(half, arc, plane_d) + depth)
    rest_x = arc[:-1]
    mats = np.zeros((f.size, 4, 4))
    mats[:, 0, 0] = c
    mats[:, 0, 2] = s
    mats[:, 1, 1] = 1.0
    mats[:, 2, 0] = -s
    mats[:, 2, 2] = c
    mats[:, 3, 3] = 1.0
    # translation: joint k less the rotated rest joint (rest_x, 0, 0)
    mats[:, 0, 3] = jx - rest_x * c
    mats[:, 1, 3] = y
    mats[:, 2, 3] = jz + rest_x * s
    return mats


def blend_matrices(bone_ids, weights, matrices) -> np.ndarray:
    """Per-vertex blended matrices ``sum_i w_i M_{id_i}``, shape (V, 4, 4)."""
    ids = np.asarray(bone_ids)
    w = np.asarray(weights, dtype=float)
    m = np.asarray(matrices, dtype=float)
    if ids.shape != w.shape or ids.ndim != 2:
        raise ValueError(f"bone_ids and weights must have the same shape (V, 4), got {ids.shape} and {w.shape}")
    if ids.size and (ids.min() < 0 or ids.max() >= m.shape[0]):
        raise ValueError(f"bone_ids must lie in [0, {m.shape[0] - 1}]")
    return np.einsum("vi,vijk->vjk", w, m[ids])


def skin(positions, bone_ids, weights, matrices) -> np.ndarray:
    """Linear blend skinning of rest positions.

    Parameters
    ----------
    positions : ndarray, shape (V, 3)
        Rest positions (model frame, mm).
    bone_ids : ndarray, shape (V, 4), int
    weights : ndarray, shape (V, 4)
    matrices : ndarray, shape (N, 4, 4)
        From :func:`bone_matrices`.

    Returns
    -------
    ndarray, shape (V, 3)
        World positions (mm).
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (V, 3), got {p.shape}")
    m = blend_matrices(bone_ids, weights, matrices)
    return np.einsum("vjk,vk->vj", m[:, :3, :3], p) + m[:, :3, 3]


def skin_normals(normals, bone_ids, weights, matrices) -> np.ndarray:
    """Normals under the blended rotations, renormalised, shape (V, 3)."""
    n = np.asarray(normals, dtype=float)
    m = blend_matrices(bone_ids, weights, matrices)
    out = np.einsum("vjk,vk->vj", m[:, :3, :3], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
