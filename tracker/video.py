"""The overlay preview of ``vfish track`` and the frame ranges it reports.

Frames are read by the one reader, :mod:`rig.video` (videos, TIFF, image sequences, recordings); its
names are re-exported here for the tracker's callers.

Points are (x, y) in image coordinates: pixels, x right, y down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.video import VideoError, VideoFrame, VideoReader, to_grey

FrameReader = VideoReader
FrameRead = VideoFrame
__all__ = ["FrameRead", "FrameReader", "VideoError", "VideoReader", "draw_overlay", "ranges", "to_grey"]


def ranges(indices):
    """Compress sorted frame indices into "a-b" ranges: [1, 2, 3, 7] -> "1-3, 7"."""
    idx = sorted(int(i) for i in indices)
    if not idx:
        return ""
    parts = []
    start = prev = idx[0]
    for i in idx[1:]:
        if i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}-{prev}" if prev > start else f"{start}")
        start = prev = i
    parts.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(parts)


def draw_overlay(frame, pose, contour=None, joints=None):
    """A BGR preview of one frame: contour (green), middle curve (red), joints (yellow), head (blue).

    Parameters
    ----------
    frame : ndarray (h, w) uint8 or uint16
    pose : rig.poses.Pose
    contour : ndarray (P, 2), optional
        Blob contour (x, y).
    joints : ndarray (N + 1, 2), optional

    Returns
    -------
    ndarray (h, w, 3) uint8
    """
    f = frame if frame.dtype == np.uint8 else cv2.convertScaleAbs(frame, alpha=255.0 / max(1, int(frame.max())))
    out = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
    if contour is not None and len(contour) > 2:
        cv2.polylines(out, [np.round(contour).astype(np.int32).reshape(-1, 1, 2)], True, (0, 200, 0), 1, cv2.LINE_AA)
    if pose.found:
        mid = np.round(np.asarray(pose.midline) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [mid], False, (0, 0, 255), 1, cv2.LINE_AA, 4)
        if joints is not None:
            for q in np.round(np.asarray(joints) * 16).astype(np.int32):
                cv2.circle(out, (int(q[0]), int(q[1])), 2 * 16, (0, 220, 220), -1, cv2.LINE_AA, 4)
        h = np.round(np.asarray(pose.head) * 16).astype(np.int32)
        cv2.circle(out, (int(h[0]), int(h[1])), 4 * 16, (255, 0, 0), 1, cv2.LINE_AA, 4)
    else:
        cv2.putText(out, "lost", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
    return out
