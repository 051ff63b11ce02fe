"""The virtual fish as data: its body over time as poses, seen from above as the camera sees a live fish.

The animator (:class:`animator.behaviour.Animator`) runs a behaviour with no live fish, and its stimulus
at each frame (display coordinates: ``x_mm`` along the glass, ``depth_mm`` behind it, ``heading``,
``bends``) is laid out as the display lays out its bone chain (:func:`display.skinning.chain_world`'s
rule, the stimulus position at the middle of the body axis), then drawn in image pixels at the motion's
source scale: image x = ``x_mm`` * s, image y = -``depth_mm`` * s (plus a margin), s = the source's body
length in pixels over ``[fish] length_mm``. That mirror turns the display's bends back into the image
handedness the motion was learned in, so the virtual fish's poses and its source's read alike.

The virtual fish swims at the speed its tail beat gives it (``speed = stride * f``, the stride learned
with the motion, taken at the model's tail amplitude where the motion learned how the stride follows
it: :meth:`animator.generator.Generator.speed_bl_s`), so at the motion's own speed it beats at the
motion's frequency. ``seed`` sets where it starts along the glass, which way it faces and the phase of
its first beat.

Points are image pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from animator.behaviour import Animator
from rig import body
from rig.poses import Pose

#: frame rate when neither the command nor the motion says one (Hz)
DEFAULT_FPS = 100.0
#: area of a virtual fish whose motion does not say its source's, a fraction of the body length squared
DEFAULT_AREA_BL2 = 0.1


def source_scale(motion, length_mm):
    """Pixels per millimetre at the motion's source scale: its source body length (px) over
    ``length_mm``; 5 px/mm (the sim's 200 px for a 40 mm fish) for a motion that does not say it."""
    length_px = (motion.raw.get("fit") or {}).get("length_px")
    if isinstance(length_px, (int, float)) and length_px > 0:
        return float(length_px) / float(length_mm)
    return 5.0


def motion_speed_bl_s(motion, generator):
    """The speed (body lengths/s) at which the generator beats at the motion's own frequency."""
    return generator.speed_bl_s(motion.freq_hz, 1.0)


def animate(motion, animator_cfg, fish, seconds, fps, behaviour="cruise", seed=1):
    """The virtual fish's poses, one per frame.

    Parameters
    ----------
    motion : rig.motion.MotionFile
    animator_cfg : animator.config.AnimatorConfig
        Limits, the generator's settings; ``cruise_speed_bl_s`` is set to the motion's own speed (and
        ``max_speed_bl_s`` raised to it where it is lower).
    fish : rig.config.FishConfig
        Body length (mm) and the bone chain.
    seconds, fps : float
        Length and frame rate of the result.
    behaviour : str
        A behaviour that needs no live fish to make sense: cruise (default), hover, static; the others
        aim at where a live fish would be (the screen centre).
    seed : int

    Returns
    -------
    list of (frame, t_s, Pose)
        Image pixels at the source scale.
    """
    if not (seconds > 0 and fps > 0):
        raise ValueError(f"seconds and fps must be positive, got {seconds} and {fps}")
    cfg = dataclasses.replace(animator_cfg, behaviour=behaviour, rules=False, motion_file="")
    probe = Animator(cfg, fish, motion)
    # the motion's own speed, even above the rig's limit (a larva's bout is faster than a cruise)
    speed = motion_speed_bl_s(motion, probe.generator)
    cfg = dataclasses.replace(cfg, cruise_speed_bl_s=speed, max_speed_bl_s=max(cfg.max_speed_bl_s, speed))
    anim = Animator(cfg, fish, motion)
    rng = np.random.default_rng([int(seed), 0xA41])
    lim = anim.x_limit_mm
    anim.place(rng.uniform(-lim, lim), 0.0 if rng.uniform() < 0.5 else math.pi, speed)
    anim.generator.reset(phase=float(rng.uniform()))
    scale = source_scale(motion, fish.length_mm)
    length_px = float(fish.length_mm) * scale
    fractions = body.bone_fractions(fish.n_bones, fish.fractions)
    area = (motion.raw.get("fit") or {}).get("area_px")
    area = float(area) if isinstance(area, (int, float)) and area > 0 else DEFAULT_AREA_BL2 * length_px**2
    offset = np.array([lim + float(fish.length_mm), cfg.max_depth_mm + float(fish.length_mm)]) * scale
    rows = []
    t0_ns = 10**12  # any monotonic origin: the animator's clock is relative
    for i in range(max(1, int(round(seconds * fps)))):
        t_s = i / fps
        stim = anim.stimulus(t0_ns + int(round(t_s * 1e9)))
        rows.append((i, t_s, pose_of(stim, length_px, scale, fractions, area, offset)))
    return rows


def pose_of(stim, length_px, scale, fractions, area, offset):
    """The top-view Pose (image pixels) of a stimulus: the display's chain, mirrored (see the module
    docstring), its middle at ``(x_mm, -depth_mm) * scale + offset``."""
    angles = body.bones_from_bends(stim["heading"], np.asarray(stim["bends"], dtype=float))
    plane = body.chain_from_bone_angles((0.0, 0.0), angles, length_px, fractions)
    plane = plane - body.points_at_arc_fractions(plane, [0.5])[0]
    joints = np.stack([plane[:, 0], -plane[:, 1]], axis=1) + np.array([stim["x_mm"], -stim["depth_mm"]]) * scale + offset
    mid = body.resample_by_arc_length(joints, body.K_MIDLINE)
    bones = body.wrap_angle(-np.asarray(angles, dtype=float))
    return Pose(found=True, confidence=1.0, head=mid[0].copy(), tail=mid[-1].copy(), heading=body.heading_from_bones(bones),
                midline=mid, bones=np.atleast_1d(bones), length=float(length_px), area=float(area))


def sidecar(motion, path, fish, seconds, fps, behaviour, seed, scale):
    """The JSON sidecar of a virtual fish's Poses CSV."""
    from rig import version

    fit = motion.raw.get("fit") or {}
    return {
        "source": "vfish animate",
        "motion": str(path),
        "model": motion.model,
        "freq_hz": float(motion.freq_hz),
        "travelling_index": fit.get("travelling_index"),
        "behaviour": behaviour,
        "seed": int(seed),
        "seconds": float(seconds),
        "fps": float(fps),
        "n_bones": int(fish.n_bones),
        "bone_fractions": [float(f) for f in body.bone_fractions(fish.n_bones, fish.fractions)],
        "fish_length_mm": float(fish.length_mm),
        "length_px": float(fish.length_mm) * scale,
        "px_per_mm": float(scale),
        "version": version.describe(),
    }
