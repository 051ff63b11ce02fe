"""The camera image of the page: the frame in grey, downscaled, JPEG; and what is drawn over it.

The server sends a grey JPEG and, with it, the overlay (:func:`overlay`): the newest pose's contour,
midline, bones (the chain laid out from the head with the pose's bone angles and length) and head, and
the zones, as points of the scaled image. The page strokes them over the image (``console.js``:
contour green, midline yellow, bones magenta with a dot at each joint, head a red ring, zones cyan
with their names): a grey JPEG costs the rig's CPU half of a colour one.

Points are image coordinates: pixels, x to the right, y down, (0, 0) the centre of the top-left pixel;
the frame's, scaled with the image.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig import body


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


def camera_image(pixels: np.ndarray, width_px: int = 640, bits: int = 8) -> tuple[np.ndarray, float]:
    """The camera image for the page: the frame in 8-bit grey, downscaled (INTER_AREA) to ``width_px``
    wide, never enlarged.

    Parameters
    ----------
    pixels : ndarray, shape (h, w), uint8 or uint16
        The camera frame (not modified).
    width_px : int
        Width of the result.
    bits : int
        Significant bits of a uint16 frame.

    Returns
    -------
    image : ndarray, shape (round(h * s), round(w * s)), uint8
    s : float
        The scale, :func:`scale_for`.
    """
    grey = to_grey8(pixels, bits)
    s = scale_for(grey.shape, width_px)
    if s < 1.0:
        size = (max(1, round(grey.shape[1] * s)), max(1, round(grey.shape[0] * s)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    return grey, s


def _scaled(points, scale: float) -> list:
    """Points (x, y) in frame pixels as [x, y] lists in the scaled image, to 0.1 px."""
    p = np.asarray(points, dtype=float).reshape(-1, 2) * scale
    return np.round(p, 1).tolist()


def overlay(pose: dict | None, zones=(), scale: float = 1.0, fractions=None) -> dict:
    """What the page draws over the camera image, in the scaled image's pixels.

    Parameters
    ----------
    pose : dict, optional
        A ``pose`` header (``found``, ``contour``, ``midline``, ``head``, ``bones``, ``length``) in frame
        pixels; a pose that was not found gives no fish.
    zones : sequence of (name, points)
        Zone outlines, closed polygons of (x, y) frame pixels.
    scale : float
        The image's scale (:func:`camera_image`).
    fractions : array_like, optional
        The ``[fish]`` bone fractions (:func:`bone_chain`).

    Returns
    -------
    dict
        ``contour`` (closed), ``midline``, ``joints`` (the bone chain, N+1 points) and ``head`` ([x, y]),
        each None where the pose has none; ``zones``: ``[{"name", "points"}]``.
    """
    out = {"contour": None, "midline": None, "joints": None, "head": None,
           "zones": [{"name": str(name), "points": _scaled(points, scale)} for name, points in zones if len(points) >= 2]}
    if pose and pose.get("found"):
        if pose.get("contour"):
            out["contour"] = _scaled(pose["contour"], scale)
        if pose.get("midline"):
            out["midline"] = _scaled(pose["midline"], scale)
        chain = bone_chain(pose, fractions)
        if chain is not None:
            out["joints"] = _scaled(chain, scale)
        out["head"] = _scaled(pose["head"], scale)[0]
    return out


def encode_jpeg(img: np.ndarray, quality: int = 70) -> bytes:
    """JPEG bytes of a BGR or grey image."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("image: JPEG encoding failed")
    return buf.tobytes()
