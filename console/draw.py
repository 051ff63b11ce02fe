"""The camera image of the page: the frame downscaled, the newest pose and the zones drawn on it, JPEG.

Points are image coordinates of the camera frame: pixels, x to the right, y down, (0, 0) the centre of
the top-left pixel; they are scaled with the image. Colours are BGR (OpenCV's order):

- contour: green; midline: yellow; bones (the chain laid out from the head with the pose's bone angles
  and length): magenta with a dot at each joint; head: a red ring; zones: cyan outlines with their name.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig import body

CONTOUR = (80, 220, 80)
MIDLINE = (0, 230, 255)
BONES = (255, 60, 230)
HEAD = (40, 40, 255)
ZONE = (255, 200, 0)


def to_grey8(pixels: np.ndarray, bits: int = 8) -> np.ndarray:
    """A camera frame as 8-bit grey: uint16 frames are shifted down by ``bits - 8``.

    Parameters
    ----------
    pixels : ndarray, shape (h, w) or (h, w, 1), uint8 or uint16
    bits : int
        Significant bits of a uint16 frame (10, 12 or 16).
    """
    a = np.asarray(pixels)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise ValueError(f"pixels: expected a grey frame (h, w), got shape {a.shape}")
    if a.dtype == np.uint8:
        return a
    if a.dtype == np.uint16:
        shift = max(0, int(bits) - 8)
        return (a >> shift).astype(np.uint8) if shift else np.minimum(a, 255).astype(np.uint8)
    raise ValueError(f"pixels: expected uint8 or uint16, got {a.dtype}")


def scale_for(shape, width_px: int) -> float:
    """The factor that brings a frame of ``shape`` (h, w) to ``width_px`` wide; never above 1."""
    if width_px <= 0:
        raise ValueError(f"width_px: expected a positive width, got {width_px}")
    return min(1.0, width_px / float(shape[1]))


def _pts(points, scale: float) -> np.ndarray:
    """Points (x, y) in frame pixels as rounded int32 pixel positions of the image scaled by ``scale``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2) * scale
    return np.round(p).astype(np.int32)


def bone_chain(pose: dict, fractions=None) -> np.ndarray | None:
    """The joints (N+1, 2) of a pose's bones laid out from its head, or None when there is no pose.

    ``fractions`` are the rig's ``[fish]`` bone fractions; when they do not fit the pose's N bones,
    the bones are taken as equal.
    """
    if not pose or not pose.get("found") or not pose.get("bones") or pose.get("head") is None:
        return None
    angles = np.asarray(pose["bones"], dtype=float)
    f = fractions if fractions is not None and len(fractions) == angles.size else None
    return body.chain_from_bone_angles(pose["head"], angles, float(pose["length"]), body.bone_fractions(angles.size, f))


def camera_view(pixels: np.ndarray, pose: dict | None = None, zones=(), width_px: int = 640, bits: int = 8,
                fractions=None) -> np.ndarray:
    """The camera image for the page, with the pose and the zones drawn on it.

    Parameters
    ----------
    pixels : ndarray, shape (h, w), uint8 or uint16
        The camera frame (not modified).
    pose : dict, optional
        A ``pose`` header (``found``, ``contour``, ``midline``, ``head``, ``bones``, ``length``), in frame
        pixels; nothing is drawn for a pose that was not found.
    zones : sequence of (name, points)
        Zone outlines, each a closed polygon of (x, y) frame pixels, drawn with the name at its first point.
    width_px : int
        Width of the result; the frame is downscaled (INTER_AREA) to it, never enlarged.
    bits : int
        Significant bits of a uint16 frame.
    fractions : array_like, optional
        The ``[fish]`` bone fractions, to lay out the bones (see :func:`bone_chain`).

    Returns
    -------
    ndarray, shape (round(h * s), round(w * s), 3), uint8
        BGR, where s = :func:`scale_for`.
    """
    grey = to_grey8(pixels, bits)
    s = scale_for(grey.shape, width_px)
    if s < 1.0:
        size = (max(1, round(grey.shape[1] * s)), max(1, round(grey.shape[0] * s)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    for name, points in zones:
        p = _pts(points, s)
        if len(p) >= 2:
            cv2.polylines(img, [p], True, ZONE, 1, cv2.LINE_8)
            cv2.putText(img, str(name), (int(p[0, 0]) + 3, int(p[0, 1]) + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, ZONE, 1,
                        cv2.LINE_AA)
    if pose and pose.get("found"):
        if pose.get("contour"):
            cv2.polylines(img, [_pts(pose["contour"], s)], True, CONTOUR, 1, cv2.LINE_8)
        chain = bone_chain(pose, fractions)
        if chain is not None:
            c = _pts(chain, s)
            cv2.polylines(img, [c], False, BONES, 1, cv2.LINE_8)
        if pose.get("midline"):  # over the bones, which run close to it
            cv2.polylines(img, [_pts(pose["midline"], s)], False, MIDLINE, 1, cv2.LINE_8)
        if chain is not None:
            for x, y in c[1:]:
                cv2.circle(img, (int(x), int(y)), 2, BONES, -1, cv2.LINE_AA)
        hx, hy = _pts(pose["head"], s)[0]
        cv2.circle(img, (int(hx), int(hy)), 5, HEAD, 2, cv2.LINE_AA)
    return img


def encode_jpeg(img: np.ndarray, quality: int = 70) -> bytes:
    """JPEG bytes of a BGR or grey image."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("image: JPEG encoding failed")
    return buf.tobytes()
