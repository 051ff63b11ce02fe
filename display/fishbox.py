"""The screen box of the skinned fish, from its bone matrices: what a refresh must repaint.

Boxes are in GL window pixels, ``(x0, y0, x1, y1)``: columns from the left, rows from the bottom, the
ends exclusive (its scissor box is ``(x0, y0, x1 - x0, y1 - y0)``); None is an empty box.
"""

from __future__ import annotations

import math

import numpy as np

from display.mesh import FishMesh

#: pixels added on each side of the fish's projected box (rounding, float32 skinning on the GPU)
BOX_PAD_PX = 2


class FishBox:
    """The screen box that holds every pixel of the skinned fish, from its bone matrices, without skinning it.

    A vertex's skinned position is a convex combination (weights >= 0, summing to 1) of its bones'
    affine transforms (a turn, a shift, a look's scale) of its rest position, so it lies in the convex
    hull of the bones' transforms of their rest boxes (each bone's box: the vertices it moves). In front of the camera, a convex set
    projects into the hull of its corners' projections: the corners' pixel box, plus
    :data:`BOX_PAD_PX`, bounds what the GPU draws.
    """

    def __init__(self, mesh: FishMesh, view_proj: np.ndarray, near: float):
        bones, corners = [], []
        for bone in range(int(mesh.bone_ids.max()) + 1):
            moved = ((mesh.bone_ids == bone) & (mesh.weights > 0)).any(axis=1)
            if moved.any():  # a bone that moves no vertex adds nothing
                lo, hi = mesh.positions[moved].min(axis=0), mesh.positions[moved].max(axis=0)
                corners.append([[*(hi[k] if (i >> k) & 1 else lo[k] for k in range(3)), 1.0] for i in range(8)])
                bones.append(bone)
        self.bones = np.asarray(bones, dtype=int)
        self.corners = np.asarray(corners, dtype=float)  # (bones, 8, 4): each bone's rest box, homogeneous
        self.corners_t = np.ascontiguousarray(self.corners.transpose(0, 2, 1))  # (bones, 4, 8), column vectors
        self.view_proj = np.asarray(view_proj, dtype=float)
        self.near = float(near)

    def pixels(self, matrices: np.ndarray, size) -> tuple | None:
        """The fish's box in GL window pixels, ``(x0, y0, x1, y1)`` (rows from the bottom, ends
        exclusive), clipped to ``size``; None where nothing of it is on the screen; the whole screen
        where part of the fish is at or before the near plane (no box bounds it there)."""
        w, h = size
        # clip-space corners, (bones, 4, 8): the view-projection times each bone's matrix, then its corners
        clip = (self.view_proj @ np.asarray(matrices, dtype=float)[self.bones]) @ self.corners_t
        cw = clip[:, 3]
        if cw.min() <= self.near:
            return (0, 0, w, h)
        x = clip[:, 0] / cw
        y = clip[:, 1] / cw
        x0 = max(0, math.floor((x.min() + 1.0) * 0.5 * w) - BOX_PAD_PX)
        y0 = max(0, math.floor((y.min() + 1.0) * 0.5 * h) - BOX_PAD_PX)
        x1 = min(w, math.ceil((x.max() + 1.0) * 0.5 * w) + BOX_PAD_PX)
        y1 = min(h, math.ceil((y.max() + 1.0) * 0.5 * h) + BOX_PAD_PX)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def union_box(a: tuple | None, b: tuple | None) -> tuple | None:
    """The smallest box holding boxes ``a`` and ``b`` (``(x0, y0, x1, y1)``, None: empty)."""
    if a is None or b is None:
        return a if b is None else b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
