"""Poses built directly from rig.body wave models along straight or circling courses (test data for the animator)."""

from __future__ import annotations

import math

import numpy as np

from rig import body
from rig.poses import Pose, PosesWriter


def wave_midline(wave, t, snout, facing, length_px):
    """Image-pixel midline (21, 2) of a fish whose body-frame lateral is ``wave.lateral(s, t)``.

    The body frame's x axis points from snout to tail (opposite to ``facing``, rad); y is its
    rotation by +90 degrees in image axes (no reflection).
    """
    curve = body.body_curve(lambda s: wave.lateral(s, t))
    ex = -np.array([math.cos(facing), math.sin(facing)])
    ey = np.array([-ex[1], ex[0]])
    return np.asarray(snout, float) + length_px * (curve[:, :1] * ex + curve[:, 1:] * ey)


def wave_poses(wave, seconds=4.0, fps=100.0, length_px=100.0, speed_bl_s=1.0, facing=0.3, start=(300.0, 300.0),
               noise_px=0.0, seed=0, n_bones=8, lost=(), turn_rate=0.0):
    """(frame, t_s, Pose) for a fish swimming at ``speed_bl_s`` while its body follows ``wave``.

    ``facing`` (rad) changes at ``turn_rate`` (rad/s; 0: a straight line). ``lost``: frame indices
    reported as not found.
    """
    rng = np.random.default_rng(seed)
    fr = body.bone_fractions(n_bones)
    d = np.array([math.cos(facing), math.sin(facing)])
    out = []
    for i in range(int(round(seconds * fps))):
        t = i / fps
        if i in lost:
            out.append((i, t, Pose.lost("test gap")))
            continue
        v = speed_bl_s * length_px
        if turn_rate:
            th = facing + turn_rate * t
            snout = np.asarray(start, float) + v / turn_rate * np.array([math.sin(th) - math.sin(facing), math.cos(facing) - math.cos(th)])
        else:
            th = facing
            snout = np.asarray(start, float) + v * t * d
        mid = wave_midline(wave, t, snout, th, length_px)
        if noise_px:
            mid = mid + rng.normal(0, noise_px, mid.shape)
        bones = body.bone_angles_from_midline(mid, fr)
        out.append((i, t, Pose(found=True, confidence=1.0, head=mid[0].copy(), tail=mid[-1].copy(),
                               heading=body.heading_from_bones(bones), midline=mid, bones=bones,
                               length=float(length_px), area=float(0.1 * length_px**2))))
    return out


def write_wave_poses(path, wave, n_bones=8, **kw):
    """Write :func:`wave_poses` as a Poses CSV (with sidecar) and return the path."""
    with PosesWriter(path, n_bones, sidecar={"source": "tests.animator.helpers", "fps": kw.get("fps", 100.0)}) as w:
        for frame, t, pose in wave_poses(wave, n_bones=n_bones, **kw):
            w.write(frame, t, pose)
    return path


def table_from_poses(poses, n_bones=8, sidecar=None):
    """A PoseTable built in memory from (frame, t_s, Pose) rows (NaN where not found)."""
    from rig.poses import PoseTable

    n = len(poses)
    nan2 = np.full((n, 2), np.nan)
    head, tail, mid = nan2.copy(), nan2.copy(), np.full((n, body.K_MIDLINE, 2), np.nan)
    heading, length, area = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    bones = np.full((n, n_bones), np.nan)
    found = np.zeros(n, bool)
    conf = np.zeros(n)
    for i, (_, _, p) in enumerate(poses):
        found[i], conf[i] = p.found, p.confidence
        if p.found:
            head[i], tail[i], mid[i], bones[i] = p.head, p.tail, p.midline, p.bones
            heading[i], length[i], area[i] = p.heading, p.length, p.area
    return PoseTable(frame=np.array([f for f, _, _ in poses]), t_s=np.array([t for _, t, _ in poses]), found=found,
                     confidence=conf, head=head, tail=tail, heading=heading, length=length, area=area, midline=mid,
                     bones=bones, sidecar=dict(sidecar or {}))
