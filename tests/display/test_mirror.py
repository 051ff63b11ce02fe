"""Pins how a tracked pose's bends map onto the virtual fish (ARCHITECTURE.md, Conventions).

Tracked poses live in image coordinates (top view, x right, y down: angles clockwise seen from above);
the display's horizontal angles run from +x toward +depth, counter-clockwise seen from above. A mirror
in the glass flips the handedness once more, so:

- the live fish's **mirror image** has, in display coordinates, exactly the tracked bends (copied,
  not negated), whichever wall the monitor is on; its heading is the tracked one reflected;
- a same-handed twin behind the glass (a translated copy, not a mirror image) needs them negated.

Here the monitor stands on the tank's image-bottom wall (y = WALL px), facing into the tank: the live
fish looking at it has display +x toward image -x, and depth behind the glass grows with image y
(the virtual tank continues the real one beyond the wall). 0.1 mm per pixel.
"""

import math

import numpy as np
import pytest

from display import skinning
from rig import body

WALL = 1000.0  # px, the image row of the glass
CX = 640.0  # px, the image column of the screen's centre
MM_PER_PX = 0.1
FRACTIONS = body.bone_fractions(8)
LENGTH_PX = 400.0


def tracked_pose(bone_angles, snout=(500.0, 700.0)):
    """A tracked pose (image px): the joint chain (N+1 points, snout first), heading and bends."""
    midline = body.chain_from_bone_angles(snout, bone_angles, LENGTH_PX, FRACTIONS)
    bones = body.bone_angles_from_midline(midline, FRACTIONS)
    return midline, body.heading_from_bones(bones), body.bends_from_bones(bones)


def mirror_to_display(points_px):
    """Image points of the live fish -> display (x_mm, depth_mm) of its mirror image in the glass."""
    p = np.asarray(points_px, dtype=float)
    return np.stack([(CX - p[:, 0]) * MM_PER_PX, (WALL - p[:, 1]) * MM_PER_PX], axis=-1)


def virtual_joints(stimulus):
    _, joints = skinning.chain_world(
        stimulus["x_mm"], 0.0, stimulus["depth_mm"], stimulus["heading"], stimulus["bends"], LENGTH_PX * MM_PER_PX, FRACTIONS
    )
    return np.stack([joints[:, 0], -joints[:, 2]], axis=-1)  # (x_mm, depth_mm)


BENT = [
    np.array([0.1, 0.15, 0.3, 0.45, 0.6, 0.7, 0.8, 0.9]),  # a C-bend
    np.array([2.0, 1.9, 1.7, 1.8, 2.1, 2.4, 2.5, 2.3]),  # an S-ish bend, another heading
    np.full(8, -0.4),  # straight
]


@pytest.mark.parametrize("bones", BENT)
def test_the_mirror_image_bends_with_the_tracked_bends_unchanged(bones):
    midline, heading_img, bends_img = tracked_pose(bones)
    mirrored = mirror_to_display(midline)
    target_joints = body.joints(mirrored, FRACTIONS)
    mid = body.points_at_arc_fractions(mirrored, [0.5])[0]
    # the reflection (x, y) -> (-x, -y) of directions turns every angle by pi: heading + pi
    stimulus = {
        "x_mm": mid[0],
        "depth_mm": mid[1],
        "heading": body.wrap_angle(heading_img + math.pi),
        "bends": list(bends_img),  # copied, not negated
    }
    np.testing.assert_allclose(virtual_joints(stimulus), target_joints, atol=1e-6)


@pytest.mark.parametrize("bones", BENT[:2])
def test_a_same_handed_twin_needs_the_bends_negated(bones):
    midline, heading_img, bends_img = tracked_pose(bones)
    # translate the live fish behind the glass, keeping its handedness as seen from above
    twin = np.stack([(CX - midline[:, 0]) * MM_PER_PX, (midline[:, 1] - WALL) * MM_PER_PX + 150.0], axis=-1)
    mid = body.points_at_arc_fractions(twin, [0.5])[0]
    stimulus = {"x_mm": mid[0], "depth_mm": mid[1], "heading": body.wrap_angle(math.pi - heading_img), "bends": list(-bends_img)}
    np.testing.assert_allclose(virtual_joints(stimulus), body.joints(twin, FRACTIONS), atol=1e-6)


def test_a_tail_curled_toward_the_glass_curls_toward_the_glass_in_the_mirror():
    # live fish parallel to the wall, facing image +x, tail curling toward the wall (image +y)
    bones = np.pi - np.linspace(0.0, 0.8, 8)  # head->tail chords point to -x, turning toward +y
    midline, heading_img, bends_img = tracked_pose(bones)
    assert midline[-1, 1] > midline[0, 1] + 10  # the live tail is nearer the glass than the snout
    mid = body.points_at_arc_fractions(mirror_to_display(midline), [0.5])[0]
    stimulus = {"x_mm": mid[0], "depth_mm": mid[1], "heading": body.wrap_angle(heading_img + math.pi), "bends": list(bends_img)}
    joints = virtual_joints(stimulus)
    # the virtual tail is nearer the glass than the virtual snout: it sweeps toward the viewer
    assert joints[-1, 1] < joints[0, 1] - 1.0


def test_heading_conventions():
    straight = [0.0] * 7
    j = virtual_joints({"x_mm": 0.0, "depth_mm": 50.0, "heading": 0.0, "bends": straight})
    assert j[0, 0] > j[-1, 0]  # heading 0 swims toward +x: snout on the right
    j = virtual_joints({"x_mm": 0.0, "depth_mm": 50.0, "heading": math.pi / 2, "bends": straight})
    assert j[0, 1] > j[-1, 1]  # +pi/2 swims away from the viewer: snout deeper
